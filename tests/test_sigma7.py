"""The ``sigma7`` backend on a stand-in for the forcedimension-core bindings (CI has neither the SDK nor a device).

:class:`FakeSdk` has the bindings' function names and signatures (checked against the real package's
source when it is installed) and simulates one device: a handle pose the test sets, buttons it
presses, calls that fail when told; it records every force command.
"""

from __future__ import annotations

import ast
import importlib.util
import math
import sys
from ctypes import c_double
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from twinscope.app.devices.sigma7 import EXTRA_MISSING, Sigma7Device, load_bindings
from twinscope.app.operator.trainee import Observation
from twinscope.app.trials.trial import TrialLoop, TrialSpec
from twinscope.twin.device import DeviceParameters, load_device
from twinscope.twin.errors import DeviceError

FAILED = -1  # what an SDK call returns when it fails
TIMEGUARD = 1  # what a read returns when the SDK skipped the USB transfer as too soon (a success)
NO_OBSERVATION = Observation(t=0.0, T_world_tcp=np.eye(4), gripper_angle=0.0, T_world_rings={})


class FakeExpert:
    """``forcedimension_core.dhd.expert``: expert mode and the watchdog."""

    def __init__(self, sdk: FakeSdk) -> None:
        self.sdk = sdk
        self.expert_mode = False

    def enableExpertMode(self) -> int:
        self.expert_mode = True
        return 0

    def disableExpertMode(self) -> int:
        self.expert_mode = False
        return 0

    def setWatchdog(self, duration: int, ID: int = -1) -> int:
        if not self.expert_mode or not 0 <= duration <= 255:  # expert mode only; the SDK takes an unsigned char
            return FAILED
        self.sdk.watchdog = duration
        return 0

    def getWatchdog(self, ID: int = -1) -> int:
        return self.sdk.watchdog


class FakeSdk:
    """``forcedimension_core.dhd`` with one device connected (or none)."""

    def __init__(self, *, name: str = "sigma.7", connected: int = 1, active_wrist: bool = True, left_handed: bool = False) -> None:
        self.connected = connected
        self.name = name
        self.active_wrist = active_wrist
        self.left_handed = left_handed
        self.expert = FakeExpert(self)
        self.device_id = 0
        self.opened_by: tuple[str, int | None] | None = None
        self.closed = False
        self.forces_enabled = False
        self.gravity_compensation = False
        self.watchdog = 0  # [125 us]; 0: off
        self.position = [0.0, 0.0, 0.0]  # [m], device frame
        self.rotation = np.eye(3)  # R_device_handle
        self.gripper_angle = 0.3  # the SDK's opening angle [rad] (negative on a left-handed device)
        self.button_mask = 0
        self.failing: set[str] = set()  # names of calls that fail
        self.force_commands: list[tuple[tuple[float, ...], tuple[float, ...], float, bool]] = []  # f, t, fg, forces enabled

    def _result(self, call: str) -> int:
        return FAILED if call in self.failing else 0

    def errorGetLastStr(self) -> str:
        return "communication error between the host and the device"

    def getDeviceCount(self) -> int:
        return self.connected

    def open(self) -> int:
        self.opened_by = ("open", None)
        return FAILED if "open" in self.failing else self.device_id

    def openSerial(self, serial: int) -> int:
        self.opened_by = ("openSerial", serial)
        return self.device_id

    def openID(self, index: int) -> int:
        self.opened_by = ("openID", index)
        return self.device_id

    def close(self, ID: int = -1) -> int:
        self.closed = True
        return 0

    def getSystemName(self, ID: int = -1) -> str | None:
        return self.name

    def hasActiveWrist(self, ID: int = -1) -> bool:
        return self.active_wrist

    def hasActiveGripper(self, ID: int = -1) -> bool:
        return True

    def isLeftHanded(self, ID: int = -1) -> bool:
        return self.left_handed

    def enableForce(self, enable: bool, ID: int = -1) -> int:
        self.forces_enabled = enable
        return 0

    def setGravityCompensation(self, enable: bool, ID: int = -1) -> int:
        self.gravity_compensation = enable
        return 0

    def getPositionAndOrientationFrame(self, p_out: Any, matrix_out: Any, ID: int = -1) -> int:
        if "getPositionAndOrientationFrame" in self.failing:
            return FAILED
        for i in range(3):  # as the bindings fill the buffers
            p_out[i] = self.position[i]
            for j in range(3):
                matrix_out[i][j] = float(self.rotation[i, j])
        return TIMEGUARD

    def getGripperAngleRad(self, out: c_double, ID: int = -1) -> int:
        out.value = self.gripper_angle
        return self._result("getGripperAngleRad")

    def getButtonMask(self, ID: int = -1) -> int:
        return self.button_mask

    def setForceAndTorqueAndGripperForce(self, f: Any, t: Any, fg: float, ID: int = -1) -> int:
        self.force_commands.append(((f[0], f[1], f[2]), (t[0], t[1], t[2]), fg, self.forces_enabled))
        return self._result("setForceAndTorqueAndGripperForce")


def _device(sdk: FakeSdk, params: DeviceParameters | None = None, **options: Any) -> Sigma7Device:
    return Sigma7Device(params or load_device("sigma7"), bindings=SimpleNamespace(dhd=sdk), **options)


def _rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_start_sets_the_watchdog_from_the_device_file_in_125_us_units_and_zeroes_the_force() -> None:
    sdk = FakeSdk()
    params = load_device("sigma7")
    device = _device(sdk, params)
    assert sdk.opened_by == ("open", None)
    device.start(NO_OBSERVATION)
    assert params.safety.device_watchdog == 0.02
    assert sdk.watchdog == 160  # 20 ms / 125 us
    assert not sdk.expert.expert_mode  # left as it was
    assert sdk.gravity_compensation
    assert sdk.force_commands == [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, False)]
    assert not sdk.forces_enabled  # until the loop's first render: the watchdog would switch them off before


def test_the_pose_grip_and_buttons_arrive_in_our_frame_and_units() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    sdk.position = [0.01, -0.02, 0.03]
    sdk.rotation = _rotation_z(0.4)
    sdk.gripper_angle = 0.2
    first = device.start(NO_OBSERVATION)
    T = first.state.T_device_handle
    assert T.shape == (4, 4)
    assert T[:3, 3].tolist() == [0.01, -0.02, 0.03]
    np.testing.assert_allclose(T[:3, :3] @ [1.0, 0.0, 0.0], [math.cos(0.4), math.sin(0.4), 0.0])  # x turned 0.4 rad about z
    assert T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert first.state.grip_angle == 0.2
    assert (first.clutch, first.estop, first.input_age_s) == (False, False, 0.0)

    sdk.button_mask = 0b01  # button 0: the clutch in sigma7.toml [buttons]
    assert (device.read().clutch, device.read().estop) == (True, False)
    sdk.button_mask = 0b10  # button 1: the e-stop
    assert (device.read().clutch, device.read().estop) == (False, True)
    sdk.gripper_angle = 0.9  # past the device file's open end stop (0.5 rad)
    assert device.read().state.grip_angle == 0.5
    sdk.gripper_angle = -0.01  # squeezed a little past closed
    assert device.read().state.grip_angle == 0.0


def test_a_left_handed_device_reports_its_grip_negative_and_takes_its_grip_force_negative() -> None:
    sdk = FakeSdk(left_handed=True)
    device = _device(sdk)
    sdk.gripper_angle = -0.25
    assert device.start(NO_OBSERVATION).state.grip_angle == 0.25
    device.render(np.zeros(6), 2.0, "running")  # opening
    assert sdk.force_commands[-1][2] == -2.0


def test_the_buttons_table_picks_the_buttons() -> None:
    params = load_device("sigma7")
    swapped = DeviceParameters(**{**vars(params), "buttons": type(params.buttons)(clutch=3, estop=0)})
    sdk = FakeSdk()
    device = _device(sdk, swapped)
    sdk.button_mask = 1 << 3
    reading = device.start(NO_OBSERVATION)
    assert (reading.clutch, reading.estop) == (True, False)
    sdk.button_mask = 1
    reading = device.read()
    assert (reading.clutch, reading.estop) == (False, True)


def test_render_sends_exactly_the_guarded_wrench_in_one_command_and_switches_forces_on_first() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    device.start(NO_OBSERVATION)
    device.render(np.array([1.5, -2.0, 3.25, 0.01, -0.02, 0.03]), 4.5, "running")
    device.render(np.array([0.0, 0.5, 0.0, 0.0, 0.0, -0.1]), -1.0, "faded")
    assert sdk.force_commands[1:] == [
        ((1.5, -2.0, 3.25), (0.01, -0.02, 0.03), 4.5, True),
        ((0.0, 0.5, 0.0), (0.0, 0.0, -0.1), -1.0, True),
    ]
    state = device.read().state
    assert state.rendered_wrench.tolist() == [0.0, 0.5, 0.0, 0.0, 0.0, -0.1]
    assert state.rendered_grip_force == -1.0


def test_a_refused_force_command_is_counted() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    device.start(NO_OBSERVATION)
    sdk.failing.add("setForceAndTorqueAndGripperForce")
    device.render(np.ones(6), 1.0, "running")
    assert device.counts.render_failures == 1
    assert device.read().state.rendered_wrench.tolist() == [0.0] * 6  # the device did not take it


def test_close_zeroes_the_force_switches_forces_off_and_closes_once() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    device.start(NO_OBSERVATION)
    device.render(np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 2.0, "running")
    device.close()
    assert sdk.force_commands[-1] == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True)  # zero, then forces off
    assert not sdk.forces_enabled
    assert sdk.closed
    commands = len(sdk.force_commands)
    device.close()
    device.render(np.ones(6), 1.0, "running")  # a render after close (a trial ending after a stop signal) sends nothing
    assert len(sdk.force_commands) == commands


def test_a_failing_read_returns_the_last_reading_with_a_growing_age() -> None:
    now = [100.0]
    sdk = FakeSdk()
    device = _device(sdk, clock=lambda: now[0])
    sdk.position = [0.01, 0.0, 0.0]
    device.start(NO_OBSERVATION)
    sdk.failing.add("getPositionAndOrientationFrame")
    sdk.position = [0.05, 0.0, 0.0]  # the handle moved, but the reads fail
    ages = []
    for _ in range(3):
        now[0] += 0.002
        reading = device.read()
        assert reading.state.T_device_handle[0, 3] == 0.01
        ages.append(reading.input_age_s)
    np.testing.assert_allclose(ages, [0.002, 0.004, 0.006])
    assert device.counts.read_failures == 3
    sdk.failing.clear()
    now[0] += 0.001
    reading = device.read()
    assert (reading.input_age_s, reading.state.T_device_handle[0, 3]) == (0.0, 0.05)
    sdk.failing.add("getGripperAngleRad")
    now[0] += 0.003
    assert device.read().input_age_s == pytest.approx(0.003)  # since the last good read
    assert device.counts.read_failures == 4


def test_a_reading_that_is_not_finite_counts_as_a_failed_read() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    device.start(NO_OBSERVATION)
    sdk.position = [math.nan, 0.0, 0.0]
    assert math.isfinite(device.read().state.T_device_handle[0, 3])
    assert device.counts.read_failures == 1


def test_opening_by_serial_or_index_and_the_one_line_errors() -> None:
    sdk = FakeSdk(connected=2)
    _device(sdk, serial=12345)
    assert sdk.opened_by == ("openSerial", 12345)
    _device(sdk, index=1)
    assert sdk.opened_by == ("openID", 1)
    cases = [
        (FakeSdk(connected=0), {}, "no Force Dimension device is connected"),
        (FakeSdk(connected=2), {"index": 2}, "no Force Dimension device at index 2: 2 connected, indices 0 to 1"),
        (FakeSdk(), {"serial": 1, "index": 0}, "by serial number or by index, not both"),
        (FakeSdk(name="omega.7", active_wrist=False), {}, "the Force Dimension omega.7 has no actuated wrist"),
    ]
    for sdk, options, expected in cases:
        with pytest.raises(DeviceError) as error:
            _device(sdk, **options)
        assert expected in str(error.value)
        assert "\n" not in str(error.value)
    unopenable = FakeSdk()
    unopenable.failing.add("open")
    with pytest.raises(DeviceError, match=r"^cannot open the Force Dimension device \(the first one\): communication error"):
        _device(unopenable)


def test_an_omega_without_an_actuated_wrist_is_refused_by_name_and_closed() -> None:
    sdk = FakeSdk(name="omega.7", active_wrist=False)
    with pytest.raises(DeviceError, match=r"^the Force Dimension omega\.7 has no actuated wrist: .* \(a sigma\.7 or lambda\.7\)$"):
        _device(sdk)
    assert sdk.closed and not sdk.forces_enabled


def test_without_the_extra_the_backend_says_how_to_install_it_in_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "forcedimension_core", None)  # as if not installed, whether or not it is
    with pytest.raises(DeviceError) as error:
        Sigma7Device(load_device("sigma7"))
    assert str(error.value) == "the sigma7 backend needs the optional extra: pip install 'twinscope[sigma7]'" == EXTRA_MISSING


def _bindings_without_library(folder: Path) -> None:
    """A package named like the bindings that fails to import as they do without libdrd (forcedimension_core/runtime.py)."""
    package = folder / "forcedimension_core"
    package.mkdir()
    (package / "__init__.py").write_text(
        "import sys\n"
        "sys.stderr.write('Could not find libdrd. Is it installed?\\n')\n"
        "raise ImportError('There were problems loading libdrd. Check if you have it installed properly.')\n"
    )


def test_without_the_sdks_library_the_backend_names_it_and_where_it_looked_in_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _bindings_without_library(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "forcedimension_core", raising=False)
    monkeypatch.delenv("FDSDK", raising=False)
    with pytest.raises(DeviceError) as error:
        load_bindings()
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(
        "the sigma7 backend cannot load the Force Dimension SDK's library: Could not find libdrd. Is it installed? (looked for "
    )
    if sys.platform == "linux":
        assert "libdrd.so* in $FDSDK/lib/release/lin-" in message and "(FDSDK is not set), ~/.local/lib and /usr/local/lib" in message
    assert message.endswith("install the SDK and set FDSDK to its folder")
    assert capsys.readouterr().err == ""  # the bindings' own stderr line is in the message, not on the terminal


_REAL = importlib.util.find_spec("forcedimension_core")


@pytest.mark.skipif(_REAL is None, reason="forcedimension-core is not installed (pip install '.[sigma7]')")
def test_the_stand_in_has_the_real_bindings_names_and_signatures() -> None:
    assert _REAL is not None and _REAL.submodule_search_locations
    root = Path(next(iter(_REAL.submodule_search_locations)))
    for fake, source in ((FakeSdk, root / "dhd" / "__init__.py"), (FakeExpert, root / "dhd" / "expert" / "__init__.py")):
        real = {
            node.name: [a.arg for a in node.args.args] for node in ast.parse(source.read_text()).body if isinstance(node, ast.FunctionDef)
        }
        for name, member in vars(fake).items():
            if callable(member) and not name.startswith("_"):
                assert name in real, f"{name} is not a function of {source}"
                assert list(member.__code__.co_varnames[1 : member.__code__.co_argcount]) == real[name], name


@pytest.mark.skipif(_REAL is None, reason="forcedimension-core is not installed (pip install '.[sigma7]')")
def test_the_real_bindings_without_the_sdk_give_the_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FDSDK", raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/.local/lib/libdrd.so
    if any(Path("/usr/local/lib").glob("libdrd.*")):
        pytest.skip("the SDK is installed in /usr/local/lib")
    with pytest.raises(DeviceError, match=r"^the sigma7 backend cannot load the Force Dimension SDK's library: Could not find libdrd"):
        load_bindings()


def test_a_short_trial_runs_on_the_device_standing_still() -> None:
    sdk = FakeSdk()
    sdk.gripper_angle = 0.45  # the device file's rest angle: the jaws as the scene starts them
    device = _device(sdk)
    spec = TrialSpec(benchmark=2, assist=True, trainee="person", operator="person", seed=0, time_limit_s=0.2)
    loop = TrialLoop(spec, device)
    summary = loop.run()
    device.close()
    assert summary["device_backend"] == "sigma7"
    assert summary["synthetic"] is False
    assert summary["outcome"] == "timeout"
    assert summary["ticks"] == 200
    assert sdk.watchdog == 160
    commands = sdk.force_commands
    assert len(commands) == 1 + 200 + 1 + 1  # start's zero, one per tick, the release at the time limit, close
    assert all(enabled for *_, enabled in commands[1:-1])
    forces = np.array([f for f, *_ in commands])
    assert np.all(np.isfinite(forces))
    assert np.linalg.norm(forces, axis=1).max() <= load_device("sigma7").translation.force_limit
    last_tick = loop.guard.wrench.tolist()  # the guard's output of the last tick
    assert commands[-3][:3] == (tuple(last_tick[:3]), tuple(last_tick[3:]), loop.guard.grip_force)
    assert commands[-2][:3] == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)  # released: zero
    assert summary["safety"]["input_age_max_ms"] == 0.0


def test_each_start_switches_forces_on_again_at_its_first_render() -> None:
    sdk = FakeSdk()
    device = _device(sdk)
    device.start(NO_OBSERVATION)
    device.render(np.zeros(6), 0.0, "running")
    device.render(np.zeros(6), 0.0, "idle")  # the trial ends; the next waits
    sdk.forces_enabled = False  # the firmware watchdog switched them off meanwhile
    device.start(NO_OBSERVATION)
    device.render(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 0.0, "running")
    assert sdk.force_commands[-1] == ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True)
