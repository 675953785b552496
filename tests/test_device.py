"""The virtual haptic device: dynamics against closed forms, workspace and force limits, passivity."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinscope.app.operator.device import DeviceParameters, DeviceState, VirtualDevice, device_names, load_device
from twinscope.app.operator.hand import HandImpedance
from twinscope.twin.errors import AssetError, InvalidCommandError, ParameterError, UnknownNameError

DT = 0.001
SIGMA7_FILE = Path(__file__).resolve().parents[1] / "assets" / "devices" / "sigma7.toml"


@pytest.fixture(scope="module")
def params() -> DeviceParameters:
    return load_device("sigma7")


def wrench(f: tuple[float, float, float] = (0.0, 0.0, 0.0), m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    return np.array([*f, *m], dtype=float)


def test_the_sigma7_file_loads_with_the_fixture_limits(params: DeviceParameters) -> None:
    assert device_names() == ["sigma7"]
    assert (params.translation.force_limit, params.rotation.torque_limit, params.grip.force_limit) == (12.0, 0.2, 8.0)
    assert params.translation.workspace_radius == pytest.approx(0.075)
    assert 0.1 <= params.translation.mass <= 0.3


def first_order_response(load: float, inertia: float, damping: float, t: float) -> tuple[float, float]:
    """Position and velocity of inertia * a = load - damping * v from rest: the closed form."""
    tau = inertia / damping
    v = load / damping * (1.0 - math.exp(-t / tau))
    x = load / damping * (t - tau * (1.0 - math.exp(-t / tau)))
    return x, v


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_constant_hand_force_moves_the_handle_as_the_closed_form_says(params: DeviceParameters, axis: int) -> None:
    device = VirtualDevice(params, DT)
    force = 0.5  # [N]: 0.2 s of it stays well inside the workspace
    f = [0.0, 0.0, 0.0]
    f[axis] = force
    steps = 200
    for _ in range(steps):
        state = device.step(wrench(tuple(f)), 0.0)
    x, v = first_order_response(force, params.translation.mass, params.translation.damping, steps * DT)
    assert state.T_device_handle[axis, 3] == pytest.approx(x, rel=0.01)
    assert state.v_device_handle[axis] == pytest.approx(v, rel=0.01)
    others = [i for i in range(3) if i != axis]
    assert np.abs(state.T_device_handle[others, 3]).max() == 0.0
    assert not state.at_workspace_limit


def test_a_constant_torque_and_grip_force_follow_the_closed_form(params: DeviceParameters) -> None:
    device = VirtualDevice(params, DT)
    torque, grip_force, steps = 1e-3, -0.02, 200
    start_grip = params.grip.rest_angle
    for _ in range(steps):
        state = device.step(wrench(m=(0.0, 0.0, torque)), grip_force)
    angle, rate = first_order_response(torque, params.rotation.inertia, params.rotation.damping, steps * DT)
    assert pin.log3(state.T_device_handle[:3, :3])[2] == pytest.approx(angle, rel=0.01)
    assert state.w_device_handle[2] == pytest.approx(rate, rel=0.01)
    grip = params.grip
    closing, closing_rate = first_order_response(grip.lever_arm * grip_force, grip.inertia, grip.damping, steps * DT)
    assert state.grip_angle - start_grip == pytest.approx(closing, rel=0.01)
    assert state.grip_velocity == pytest.approx(closing_rate, rel=0.01)


def test_the_workspace_boundary_holds_a_hand_pushing_outward(params: DeviceParameters) -> None:
    device = VirtualDevice(params, DT)
    direction = np.array([1.0, 1.0, 0.5]) / 1.5
    radii = []
    for push in (1.0, 12.0):  # [N]: drift gently onto the wall, then push harder than the device could render
        for _ in range(3000):
            state = device.step(wrench(tuple(push * direction)), 0.0)
            radii.append(float(np.linalg.norm(state.T_device_handle[:3, 3])))
    tr = params.translation
    gentle_arrival = math.sqrt(2.0 * 1.0 * tr.workspace_radius / tr.mass) * math.sqrt(tr.mass / tr.wall_stiffness)
    assert max(radii[:3000]) <= tr.workspace_radius + gentle_arrival + 1.0 / tr.wall_stiffness
    zeta = tr.wall_damping / (2.0 * math.sqrt(tr.wall_stiffness * tr.mass))
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))  # of the step 1 N -> 12 N on the damped wall
    assert max(radii[3000:]) <= tr.workspace_radius + (1.0 + 11.0 * (1.0 + overshoot)) / tr.wall_stiffness + 1e-4
    assert radii[-1] == pytest.approx(tr.workspace_radius + 12.0 / tr.wall_stiffness, abs=1e-5)  # rests on the wall
    assert state.at_workspace_limit
    assert np.linalg.norm(state.v_device_handle) < 1e-5  # stable: the wall does not chatter
    assert state.T_device_handle[:3, 3] / np.linalg.norm(state.T_device_handle[:3, 3]) == pytest.approx(direction)


def test_the_rotation_limits_hold_a_twisting_hand(params: DeviceParameters) -> None:
    device = VirtualDevice(params, DT)
    twist = 0.2  # [N m]
    for _ in range(3000):
        state = device.step(wrench(m=(0.0, 0.0, twist)), 0.0)
    rot = params.rotation
    phi = pin.log3(state.T_device_handle[:3, :3])
    assert abs(phi[2]) == pytest.approx(rot.limits[2] + twist / rot.wall_stiffness, abs=0.01)
    assert abs(phi[2]) < rot.limits[2] + 0.25
    assert state.at_workspace_limit


def test_the_grip_stops_at_its_end_stops(params: DeviceParameters) -> None:
    device = VirtualDevice(params, DT)
    for _ in range(1000):
        state = device.step(wrench(), -5.0)
    grip = params.grip
    assert state.grip_angle == pytest.approx(grip.angle_min - 5.0 * grip.lever_arm / grip.wall_stiffness, abs=1e-3)
    for _ in range(1000):
        state = device.step(wrench(), 5.0)
    assert state.grip_angle == pytest.approx(grip.angle_max + 5.0 * grip.lever_arm / grip.wall_stiffness, abs=1e-3)


finite = st.floats(min_value=-200.0, max_value=200.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(finite, min_size=6, max_size=6), finite)
def test_the_rendered_wrench_never_exceeds_the_device_limits(components: list[float], grip_force: float) -> None:
    params = load_device("sigma7")
    device = VirtualDevice(params, DT)
    rendered = np.array(components)
    state = device.step(wrench(), 0.0, rendered, grip_force)
    f, m = state.rendered_wrench[:3], state.rendered_wrench[3:]
    assert np.linalg.norm(f) <= params.translation.force_limit * (1 + 1e-12)
    assert np.linalg.norm(m) <= params.rotation.torque_limit * (1 + 1e-12)
    assert abs(state.rendered_grip_force) <= params.grip.force_limit
    # Directions are kept, and the handle accelerates with the limited force.
    assert np.dot(f, rendered[:3]) >= 0.0 and np.allclose(np.cross(f, rendered[:3]), 0.0, atol=1e-9)
    assert state.v_device_handle == pytest.approx(f * DT / params.translation.mass, abs=1e-12)


def free_flight_energies(device: VirtualDevice, steps: int) -> list[float]:
    """Energy after each tick with zero input, at the ticks where no wall is touched."""
    energies = []
    for _ in range(steps):
        state = device.step(wrench(), 0.0)
        if not state.at_workspace_limit:
            energies.append(device.kinetic_and_wall_energy())
    return energies


def test_without_input_the_device_is_passive(params: DeviceParameters) -> None:
    """Thrown into its walls, the device with zero input never gains energy from a bounce."""
    device = VirtualDevice(params, DT)
    for _ in range(50):  # a throw: the handle, the wrist and the grip all get going toward their limits
        device.step(wrench((6.0, -3.0, 2.0), (0.0, 0.03, 0.0)), 1.0)
    start = device.kinetic_and_wall_energy()
    energies = [start]
    for _ in range(4000):
        device.step(wrench(), 0.0)
        energies.append(device.kinetic_and_wall_energy())
    energy = np.array(energies)
    assert start > 0.2  # [J]: the throw had something to lose
    # Inside a wall the stored energy of the discrete spring may exceed the energy on entry by
    # O(omega dt); passivity is about what comes out: never more than went in.
    assert energy.max() <= start * 1.15
    assert energy[-1] < 0.05 * start


def test_the_walls_never_return_more_energy_than_they_took(params: DeviceParameters) -> None:
    """With every damper removed, free flight between bounces never has more energy than before."""
    tr = dataclasses.replace(params.translation, damping=0.0, wall_damping=0.0)
    device = VirtualDevice(dataclasses.replace(params, translation=tr), DT)
    for _ in range(50):
        device.step(wrench((6.0, 0.0, 0.0)), 0.0)
    start = device.kinetic_and_wall_energy()
    energies = free_flight_energies(device, 5000)
    bounces = sum(1 for a, b in itertools.pairwise(energies) if abs(a - b) > 1e-9 * start)
    assert bounces >= 2
    assert energies[0] == pytest.approx(start)
    assert all(b <= a * (1.0 + 1e-12) for a, b in itertools.pairwise(energies))


def test_free_flight_energy_only_falls_from_bounce_to_bounce(params: DeviceParameters) -> None:
    device = VirtualDevice(params, DT)
    for _ in range(50):
        device.step(wrench((0.0, 6.0, 0.0)), 0.0)
    energies = free_flight_energies(device, 3000)
    assert len(energies) > 1000
    assert all(b <= a * (1.0 + 1e-12) for a, b in itertools.pairwise(energies))


@pytest.mark.parametrize(
    ("hand", "rendered", "grip"),
    [
        (np.array([math.nan, 0, 0, 0, 0, 0]), None, 0.0),
        (np.zeros(6), np.array([0, 0, math.inf, 0, 0, 0]), 0.0),
        (np.zeros(6), None, math.nan),
    ],
)
def test_non_finite_input_raises(params: DeviceParameters, hand: np.ndarray, rendered: np.ndarray | None, grip: float) -> None:
    with pytest.raises(InvalidCommandError, match="NaN or inf"):
        VirtualDevice(params, DT).step(hand, grip, rendered)


def test_a_wrench_of_the_wrong_size_raises(params: DeviceParameters) -> None:
    with pytest.raises(InvalidCommandError, match="6 entries"):
        VirtualDevice(params, DT).step(np.zeros(3), 0.0)


def test_an_unknown_device_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match="unknown device 'omega'; valid devices are: sigma7"):
        load_device("omega")


def broken_copy(tmp_path: Path, old: str, new: str) -> Path:
    text = SIGMA7_FILE.read_text()
    assert old in text
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new))
    return path


def test_a_missing_key_is_named(tmp_path: Path) -> None:
    path = broken_copy(tmp_path, "force_limit = 12.0", "")
    with pytest.raises(AssetError, match=r"broken.toml: \[translation.force_limit\] is missing; it must be a finite number > 0.0 N"):
        load_device(path)


def test_an_unknown_key_lists_the_valid_ones(tmp_path: Path) -> None:
    path = broken_copy(tmp_path, "mass = 0.2", "mass = 0.2\nmas = 0.2")
    with pytest.raises(
        AssetError, match=r"broken.toml: \[translation.mas\] is not a known key; valid keys are: mass, damping, workspace_radius"
    ):
        load_device(path)


def test_a_bad_value_names_the_key_and_unit(tmp_path: Path) -> None:
    path = broken_copy(tmp_path, "inertia = 2.0e-4", "inertia = -2.0e-4")
    with pytest.raises(AssetError, match=r"broken.toml: \[rotation.inertia\] must be a finite number > 0.0 kg m\^2, got -0.0002"):
        load_device(path)


def test_a_wall_too_stiff_for_the_time_step_is_rejected(params: DeviceParameters) -> None:
    stiff = dataclasses.replace(params.translation, wall_stiffness=1e6)
    with pytest.raises(ParameterError, match=r"translation wall is too stiff or too damped for dt = 0\.001 s"):
        VirtualDevice(dataclasses.replace(params, translation=stiff), DT)


def random_rotations(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Rotations at every scale of angle, exact half turns and slightly non-orthonormal matrices."""
    rotations = []
    for scale in (1e-9, 1e-6, 1e-4, 1e-2, 0.3, 1.0, 3.0):
        rotations += [pin.exp3(rng.normal(size=3) * scale) for _ in range(n)]
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rotations.append(pin.exp3(axis * (math.pi - abs(rng.normal()) * 1e-3)))
        rotations.append(pin.exp3(axis * math.pi))
        rotations.append(pin.exp3(axis * rng.uniform(0.0, math.pi)) + rng.normal(size=(3, 3)) * 1e-12)
    return rotations


def test_the_kernel_record_carries_every_parameter_by_name(params: DeviceParameters) -> None:
    """Each field of the kernel's parameter sub-records holds the parameter of that name; only free_trace is derived."""
    device = VirtualDevice(params, DT)
    record = device._device[0]
    derived = set()
    for name, section in (("translation", params.translation), ("rotation", params.rotation), ("grip", params.grip)):
        for field in record[name].dtype.names:
            if hasattr(section, field):
                np.testing.assert_array_equal(record[name][field], getattr(section, field))
            else:
                derived.add(f"{name}.{field}")
    assert derived == {"rotation.free_trace"}
    limit = min(params.rotation.limits) - 100.0 * DT  # the smallest rotation a tick could carry to a wall
    assert record["rotation"]["free_trace"] == pytest.approx(1.0 + 2.0 * math.cos(limit))


def test_the_hand_law_is_a_spring_damper_toward_the_intent() -> None:
    """HandImpedance.push against the law written with NumPy and Pinocchio, on random poses."""
    hand = HandImpedance(
        stiffness=150.0, damping=3.0, rotational_stiffness=0.4, rotational_damping=0.004, grip_stiffness=2.0, grip_damping=0.05
    )
    rng = np.random.default_rng(5)
    for R_intent in random_rotations(rng, 20):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.05
        R_intent = R_intent @ T[:3, :3]
        state = DeviceState(T, rng.normal(size=3) * 0.1, rng.normal(size=3), 0.4, 0.2, np.zeros(6), 0.0, False)
        p_intent, v_intent = rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.1
        wrench, grip_force = hand.push(p_intent, tuple(v_intent.tolist()), R_intent, 0.5, -0.1, state)
        force = 150.0 * (p_intent - T[:3, 3]) + 3.0 * (v_intent - state.v_device_handle)
        np.testing.assert_allclose(wrench[:3], force, rtol=0.0, atol=1e-12)
        turn = (wrench[3:] + 0.004 * state.w_device_handle) / 0.4  # the rotation vector the spring pulls along
        R_turn = R_intent @ T[:3, :3].T
        if np.linalg.norm(pin.log3(R_turn)) < math.pi - 1e-6:
            np.testing.assert_allclose(turn, pin.log3(R_turn), rtol=0.0, atol=1e-9)
        else:  # a half turn: +-pi about the axis are the same rotation
            np.testing.assert_allclose(pin.exp3(turn), R_turn, rtol=0.0, atol=1e-9)
        assert grip_force == pytest.approx(2.0 * (0.5 - 0.4) + 0.05 * (-0.1 - 0.2), abs=1e-15)
