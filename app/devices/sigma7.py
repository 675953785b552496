"""The ``sigma7`` backend: a Force Dimension device (a sigma.7) in the hand of a person, through its SDK.

It needs the optional extra (``pip install 'twinscope[sigma7]'``: the forcedimension-core bindings)
and the Force Dimension SDK's native library (libdrd), which the bindings look for under ``$FDSDK``,
``~/.local/lib`` and ``/usr/local/lib``; without either, :func:`load_bindings` says which in one
:class:`~twinscope.twin.errors.DeviceError` line, as does a device that is not connected. The device
must have been calibrated since it was switched on (the SDK's ``autoinit``): this backend never moves
the handle on its own.

:class:`Sigma7Device` opens the device when it is made; :meth:`Sigma7Device.start` sets the device's
firmware watchdog from the device file's ``[safety] device_watchdog`` (the device drops its forces
when no force command comes for that long) and zeroes the force; forces are switched on by the first
:meth:`Sigma7Device.render`, so the watchdog's clock starts with the loop that feeds it. A read that
fails returns the last reading with its age growing (the safety guard fades the force out) and is
counted (:class:`Sigma7Counts`).

Frames and units: the SDK's device frame is ours (x toward the operator, y to the right, z up;
origin at the workspace centre); positions [m], the orientation a rotation matrix, the wrench
``[f; m]`` in device axes [N, N m]. The gripper's opening angle [rad] is the grip angle (0 closed),
clipped to the device file's ``[grip]`` range; a left-handed device reports it negative, so its
angle and grip force change sign. The clutch and e-stop are the buttons the device file's
``[buttons]`` table names (:class:`~twinscope.twin.device.ButtonParameters`). Velocities read as
zeros: nothing downstream of a real device reads them (the fixtures take only the pose and grip).
"""

from __future__ import annotations

import contextlib
import importlib
import io
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from ctypes import c_double
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from twinscope.app.devices.interface import Backend, DeviceInput, StationState
from twinscope.app.operator.device import DeviceState
from twinscope.app.operator.trainee import Observation
from twinscope.twin.device import DeviceParameters
from twinscope.twin.errors import DeviceError

EXTRA_MISSING = "the sigma7 backend needs the optional extra: pip install 'twinscope[sigma7]'"
WATCHDOG_UNIT_S = 125e-6  # the SDK's watchdog counts in multiples of this [s]
_ZERO3 = np.zeros(3)  # the velocities of every reading (shared: read-only)
_ZERO3.flags.writeable = False
_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


def _library_search() -> str:
    """Where forcedimension-core 1.x looks for the SDK's library (its ``runtime`` module), for the message."""
    if sys.platform in ("win32", "cygwin"):
        return r"drd64.dll in %FDSDK%\bin and the newest Force Dimension\sdk-*\bin under Program Files and AppData\Local"
    system, compiler, library = ("lin", "gcc", "libdrd.so") if sys.platform == "linux" else ("mac", "clang", "libdrd.dylib")
    sdk = os.environ.get("FDSDK")
    sdk_folder = f"$FDSDK/lib/release/{system}-{platform.machine()}-{compiler}" + (f" (FDSDK={sdk})" if sdk else " (FDSDK is not set)")
    return f"{library}* in {sdk_folder}, ~/.local/lib and /usr/local/lib"


def load_bindings() -> Any:
    """The forcedimension-core package (its ``dhd`` functions); a :class:`DeviceError` line if it or the SDK's library is missing."""
    said = io.StringIO()  # the bindings write why the library did not load to stderr, then raise ImportError
    try:
        with contextlib.redirect_stderr(said):
            return importlib.import_module("forcedimension_core")
    except ModuleNotFoundError as exc:
        if exc.name == "forcedimension_core":
            raise DeviceError(EXTRA_MISSING) from None
        raise DeviceError(
            f"the sigma7 backend's bindings are installed without what they import ({exc}): pip install 'twinscope[sigma7]'"
        ) from None
    except ImportError as exc:
        reason = " ".join(said.getvalue().split()) or str(exc)
        raise DeviceError(
            f"the sigma7 backend cannot load the Force Dimension SDK's library: {reason} (looked for {_library_search()}); "
            "install the SDK and set FDSDK to its folder"
        ) from None


@dataclass
class Sigma7Counts:
    """What went wrong talking to the device, since it was opened."""

    read_failures: int = 0  # reads that returned the last reading instead (its age growing)
    render_failures: int = 0  # force commands the SDK refused


class Sigma7Device:
    """A Force Dimension device with an actuated wrist and grip (an :class:`~twinscope.app.devices.interface.OperatorDevice`).

    Opens the first device, or the one with this `serial` number, or at this enumeration `index`.
    `bindings` is the forcedimension-core package (default: imported now) or a stand-in with its
    ``dhd`` and ``dhd.expert`` functions; `clock` [s] times the input's age.
    """

    backend: Backend = "sigma7"
    synthetic = False  # a person moves the handle
    haptic = True  # the force reaches the person's hand

    def __init__(
        self,
        params: DeviceParameters,
        *,
        serial: int | None = None,
        index: int | None = None,
        bindings: Any = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if serial is not None and index is not None:
            raise DeviceError(
                f"open the Force Dimension device by serial number or by index, not both (got serial {serial}, index {index})"
            )
        self.params = params
        self._dhd = (load_bindings() if bindings is None else bindings).dhd
        self._clock = clock
        self.counts = Sigma7Counts()
        self.device_id = self._open(serial, index)
        self._closed = False
        dhd, device_id = self._dhd, self.device_id
        self.name: str = dhd.getSystemName(device_id) or "device of unknown type"
        missing = [
            what for what, has in (("actuated wrist", dhd.hasActiveWrist), ("actuated grip", dhd.hasActiveGripper)) if not has(device_id)
        ]
        if missing:
            self.close()
            raise DeviceError(
                f"the Force Dimension {self.name} has no {' and no '.join(missing)}: the sigma7 backend renders force, torque and grip force "
                "and needs a 6-DoF device with a grip (a sigma.7 or lambda.7)"
            )
        self._grip_sign = -1.0 if dhd.isLeftHanded(device_id) else 1.0
        self._watchdog_units = round(params.safety.device_watchdog / WATCHDOG_UNIT_S)
        self._forces_on = False
        self._p = np.zeros(3)  # the SDK writes the handle's position [m] into this, device frame
        self._R = np.eye(3)  # and its orientation R_device_handle
        self._grip = c_double()  # and the gripper's opening angle [rad]
        self._rendered = np.zeros(6)  # the last wrench the device took [N, N m], device axes
        self._rendered_grip = 0.0  # [N]
        self._reading = DeviceInput(self._state(np.eye(4), params.grip.rest_angle), False, False, 0.0, np.zeros(6))
        self._last_read = clock()

    def _open(self, serial: int | None, index: int | None) -> int:
        """Open the device; its ID."""
        dhd = self._dhd
        count = dhd.getDeviceCount()
        if count < 0:
            raise DeviceError(f"the Force Dimension SDK cannot list its devices: {dhd.errorGetLastStr()}")
        if count == 0:
            raise DeviceError("no Force Dimension device is connected: plug it in, switch it on and calibrate it (the SDK's autoinit)")
        if serial is not None:
            which, device_id = f"with serial number {serial}", dhd.openSerial(serial)
        elif index is not None:
            if not 0 <= index < count:
                raise DeviceError(f"no Force Dimension device at index {index}: {count} connected, indices 0 to {count - 1}")
            which, device_id = f"at index {index}", dhd.openID(index)
        else:
            which, device_id = "(the first one)", dhd.open()
        if device_id < 0:
            raise DeviceError(f"cannot open the Force Dimension device {which}: {dhd.errorGetLastStr()}")
        return int(device_id)

    def _check(self, result: int, what: str) -> None:
        """Raise a DeviceError if an SDK call failed (it returns -1; 0 or a positive status on success)."""
        if result < 0:
            raise DeviceError(f"the Force Dimension {self.name} cannot {what}: {self._dhd.errorGetLastStr()}")

    def _state(self, T_device_handle: np.ndarray, grip_angle: float) -> DeviceState:
        return DeviceState(
            T_device_handle=T_device_handle,
            v_device_handle=_ZERO3,
            w_device_handle=_ZERO3,
            grip_angle=grip_angle,
            grip_velocity=0.0,
            rendered_wrench=self._rendered.copy(),
            rendered_grip_force=self._rendered_grip,
            at_workspace_limit=False,
        )

    def _poll(self) -> DeviceInput | None:
        """The handle now, or None if the SDK could not read it."""
        dhd, device_id = self._dhd, self.device_id
        if dhd.getPositionAndOrientationFrame(self._p, self._R, device_id) < 0 or dhd.getGripperAngleRad(self._grip, device_id) < 0:
            return None
        angle = self._grip_sign * self._grip.value
        if not math.isfinite(angle + float(self._p.sum()) + float(self._R.sum())):
            return None
        T = np.eye(4)
        T[:3, :3] = self._R
        T[:3, 3] = self._p
        grip = self.params.grip
        buttons = self.params.buttons
        mask = dhd.getButtonMask(device_id)
        state = self._state(T, min(max(angle, grip.angle_min), grip.angle_max))
        return DeviceInput(state, bool(mask >> buttons.clutch & 1), bool(mask >> buttons.estop & 1), 0.0, np.zeros(6))

    def start(self, observation: Observation) -> DeviceInput:
        """Set the firmware watchdog, zero the force; the handle now (a :class:`DeviceError` if it cannot be read)."""
        dhd, expert, device_id = self._dhd, self._dhd.expert, self.device_id
        units = self._watchdog_units
        self._check(expert.enableExpertMode(), "enter expert mode (to set its watchdog)")
        try:
            self._check(expert.setWatchdog(units, device_id), f"set its watchdog to {units} x 125 us")
            if expert.getWatchdog(device_id) != units:
                raise DeviceError(f"the Force Dimension {self.name} did not take its watchdog of {units} x 125 us: {dhd.errorGetLastStr()}")
        finally:
            expert.disableExpertMode()
        self._check(dhd.setGravityCompensation(True, device_id), "compensate gravity")
        self._check(dhd.setForceAndTorqueAndGripperForce((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, device_id), "take a zero force")
        self._rendered[:] = 0.0
        self._rendered_grip = 0.0
        self._forces_on = False  # switched on again by the first render (the watchdog may have switched them off since)
        reading = self._poll()
        if reading is None:
            raise DeviceError(f"the Force Dimension {self.name} cannot be read: {dhd.errorGetLastStr()}")
        self._last_read = self._clock()
        self._reading = reading
        return reading

    def read(self) -> DeviceInput:
        """The handle now; if it cannot be read, the last reading with its age (since the last good read) [s]."""
        reading = self._poll()
        now = self._clock()
        if reading is None:
            self.counts.read_failures += 1
            reading = self._reading._replace(input_age_s=now - self._last_read)
        else:
            self._last_read = now
        self._reading = reading
        return reading

    def render(self, wrench_device: np.ndarray, grip_force: float, state: StationState) -> None:
        """Send the wrench [N, N m] (device axes) and grip force [N] in one command; the first switches forces on."""
        if self._closed:
            return
        dhd, device_id = self._dhd, self.device_id
        if not self._forces_on:
            if dhd.enableForce(True, device_id) < 0:
                self.counts.render_failures += 1
                return
            self._forces_on = True
        fx, fy, fz, mx, my, mz = wrench_device.tolist()
        if dhd.setForceAndTorqueAndGripperForce((fx, fy, fz), (mx, my, mz), self._grip_sign * grip_force, device_id) < 0:
            self.counts.render_failures += 1
            return
        self._rendered[:] = wrench_device
        self._rendered_grip = grip_force

    def observe(self, observation: Observation) -> None:
        """Nothing: the person sees the scene on the screen."""

    def idle(self) -> None:
        self.read()
        self.render(_ZERO6, 0.0, "idle")

    def counters(self) -> dict[str, Any]:
        return asdict(self.counts)

    def close(self) -> None:
        """Zero the force, switch forces off, close the device (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        dhd, device_id = self._dhd, self.device_id
        dhd.setForceAndTorqueAndGripperForce((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, device_id)
        dhd.enableForce(False, device_id)
        dhd.close(device_id)
        self._forces_on = False


__all__ = ["EXTRA_MISSING", "WATCHDOG_UNIT_S", "Sigma7Counts", "Sigma7Device", "load_bindings"]
