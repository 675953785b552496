"""The scripted trainee: presets, determinism, tremor, and closed loops through device, teleop and robot twin.

The closed loops here use no physics: :class:`KinematicRingDouble` is a test double standing in for
the object twin, used only in this file. The trainee is the same one the trial runner drives.
"""

from __future__ import annotations

import ast
import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.operator import trainee_kernel as kernel
from twinscope.app.operator.device import DeviceParameters, VirtualDevice, load_device
from twinscope.app.operator.teleop import Teleoperation, TeleopParameters, load_teleop
from twinscope.app.operator.trainee import (
    Observation,
    OperatorAction,
    Phase,
    ScriptedTrainee,
    TraineeParameters,
    _Submovements,
    trainee_presets,
)
from twinscope.twin.errors import InvalidCommandError, ParameterError, UnknownNameError
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous

DT = 0.001


class KinematicRingDouble:
    """TEST DOUBLE, not physics: a ring that sticks to the jaws when they close across its tube.

    The ring lies flat at its scene pose. When the gripper closes below `closed_below` while the TCP
    is within `radial_tolerance` of the tube's centre circle (horizontally) and within
    `height_tolerance` of the tube's centre height plus `grasp_height`, the ring follows the TCP
    rigidly. When the gripper opens past `open_above` it falls straight down: onto the goal pin's
    base if the pin passes through its hole, else onto the pad. :meth:`drop` lets a test drop it, and
    `bounce` (set by a test) moves the next landing sideways.
    """

    closed_below = 0.1  # [rad]
    open_above = 0.12  # [rad]
    radial_tolerance = 0.0008  # [m]: jaws open 4.4 mm at the TCP around a 3 mm tube
    height_tolerance = 0.0015  # [m]

    def __init__(self, scene: Scene, grasp_height: float) -> None:
        self.ring = scene.ring("ring")
        self.pin = scene.pin("goal")
        self.grasp_height = grasp_height
        self.T_world_ring = homogeneous(np.eye(3), self.ring.center)
        self.T_tcp_ring: np.ndarray | None = None
        self.on_pin = False
        self.grasps = 0
        self.bounce: np.ndarray | None = None

    @property
    def held(self) -> bool:
        return self.T_tcp_ring is not None

    def update(self, T_world_tcp: np.ndarray, gripper_angle: float) -> None:
        if self.T_tcp_ring is None:
            if gripper_angle < self.closed_below and not self.on_pin:
                d = T_world_tcp[:3, 3] - self.T_world_ring[:3, 3]
                radial = math.hypot(d[0], d[1]) - self.ring.major_radius
                if abs(radial) < self.radial_tolerance and abs(d[2] - self.grasp_height) < self.height_tolerance:
                    self.T_tcp_ring = np.linalg.solve(T_world_tcp, self.T_world_ring)
                    self.grasps += 1
        elif gripper_angle > self.open_above:
            self.drop()
        else:
            self.T_world_ring = T_world_tcp @ self.T_tcp_ring

    def drop(self) -> None:
        center = self.T_world_ring[:3, 3].copy()
        if self.bounce is not None:
            center += self.bounce
            self.bounce = None
        clearance = self.ring.major_radius - self.ring.tube_radius - self.pin.radius
        through_hole = math.hypot(center[0] - self.pin.base[0], center[1] - self.pin.base[1]) < clearance
        self.on_pin = through_hole and center[2] < self.pin.base[2] + self.pin.height + self.ring.tube_radius
        center[2] = self.ring.center[2]
        self.T_world_ring = homogeneous(np.eye(3), center)
        self.T_tcp_ring = None


@dataclasses.dataclass
class ClosedLoop:
    """A trainee at a device driving the TCP; with `robot`, through the robot twin, else ideally."""

    trainee: ScriptedTrainee
    device: VirtualDevice
    teleop: Teleoperation
    ring: KinematicRingDouble
    robot: RobotTwin | None
    T_world_tcp: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    gripper_angle: float = 0.0
    action: OperatorAction | None = None
    t: float = 0.0
    phases: list[tuple[float, Phase]] = dataclasses.field(default_factory=list)
    tcp: list[np.ndarray] = dataclasses.field(default_factory=list)
    wrenches: list[np.ndarray] = dataclasses.field(default_factory=list)
    handle_radius_max: float = 0.0
    rcm_error_max: float = 0.0

    @classmethod
    def start(
        cls,
        scene: Scene,
        params: TraineeParameters,
        benchmark: int,
        seed: int,
        *,
        with_robot: bool,
        device: DeviceParameters,
        station: TeleopParameters,
    ) -> ClosedLoop:
        along_path = benchmark == 2  # benchmark two: carry the ring along the drawn path
        trainee = ScriptedTrainee(params, scene, along_path, np.random.default_rng(seed), mapping=station, device=device)
        loop = cls(
            trainee,
            VirtualDevice(device, DT),
            Teleoperation(station, scene.trocar),
            KinematicRingDouble(scene, params.grasp_height),
            RobotTwin(scene) if with_robot else None,
        )
        state = loop.device.reset()
        command = loop.teleop.reset(state.T_device_handle, scene.start.T_world_tcp, state.grip_angle)
        if loop.robot is None:
            loop.T_world_tcp, loop.gripper_angle = command.T_world_tcp, command.gripper_angle
        else:  # the robot twin's jaws: the command clamped to their range
            reached = loop.robot.reset(command.T_world_tcp, command.gripper_angle)
            loop.T_world_tcp, loop.gripper_angle = reached.T_world_tcp, reached.gripper_angle
        loop.action = trainee.reset(loop.observation(), state)
        loop.phases.append((0.0, trainee.phase))
        return loop

    def observation(self) -> Observation:
        return Observation(self.t, self.T_world_tcp, self.gripper_angle, {self.ring.ring.name: self.ring.T_world_ring})

    def run(self, seconds: float, rendered: Callable[[float], np.ndarray | None] = lambda t: None) -> None:
        """Up to `seconds` of ticks; stops early once the trainee is done. `rendered(t)`: wrench on the handle."""
        for _ in range(round(seconds / DT)):
            if self.trainee.done:
                return
            action = self.action
            assert action is not None, "start() the loop first"
            self.wrenches.append(action.hand_wrench)
            state = self.device.step(action.hand_wrench, action.hand_grip_force, rendered(self.t), 0.0)
            self.handle_radius_max = max(self.handle_radius_max, float(np.linalg.norm(state.T_device_handle[:3, 3])))
            command = self.teleop.step(state.T_device_handle, state.grip_angle, action.clutch_pressed)
            if self.robot is None:
                self.T_world_tcp, self.gripper_angle = command.T_world_tcp, command.gripper_angle
            else:
                reached = self.robot.step(command.T_world_tcp, command.gripper_angle)
                self.T_world_tcp, self.gripper_angle = reached.T_world_tcp, reached.gripper_angle
                self.rcm_error_max = max(self.rcm_error_max, reached.rcm_error)
            self.ring.update(self.T_world_tcp, self.gripper_angle)
            self.t = round(self.t + DT, 9)
            self.action = self.trainee.step(self.observation(), state)
            self.tcp.append(self.T_world_tcp[:3, 3].copy())
            if self.trainee.phase is not self.phases[-1][1]:
                self.phases.append((self.t, self.trainee.phase))

    def phase_names(self) -> list[str]:
        return [phase.value for _, phase in self.phases]


@pytest.fixture(scope="module")
def device() -> DeviceParameters:
    return load_device("sigma7")


@pytest.fixture(scope="module")
def station() -> TeleopParameters:
    return load_teleop("dlr")


# ---------------------------------------------------------------------------------------- presets
def test_the_presets_load_and_are_ordered_by_skill() -> None:
    assert trainee_presets() == ["expert", "intermediate", "novice"]
    novice, intermediate, expert = (TraineeParameters.from_preset(n) for n in ("novice", "intermediate", "expert"))
    assert novice.path_speed < intermediate.path_speed < expert.path_speed
    assert novice.start_delay > intermediate.start_delay > expert.start_delay
    assert novice.tremor_amplitude > intermediate.tremor_amplitude > expert.tremor_amplitude
    assert novice.misjudged_grasp_probability > intermediate.misjudged_grasp_probability > expert.misjudged_grasp_probability
    assert novice.correction_deadband > intermediate.correction_deadband > expert.correction_deadband
    for params in (novice, intermediate, expert):
        assert 8.0 <= params.tremor_frequency <= 12.0


def test_overrides_replace_only_the_named_parameters() -> None:
    base = TraineeParameters.from_preset("novice")
    changed = TraineeParameters.from_preset("novice", overrides={"peak_speed": 0.05, "tremor_frequency": 9.0})
    assert (changed.peak_speed, changed.tremor_frequency) == (0.05, 9.0)
    assert dataclasses.replace(changed, peak_speed=base.peak_speed, tremor_frequency=base.tremor_frequency) == base


def test_unknown_names_list_the_valid_ones() -> None:
    listing = "unknown trainee preset 'master'; valid trainee presets are: expert, intermediate, novice"
    with pytest.raises(UnknownNameError, match=listing):
        TraineeParameters.from_preset("master")
    listing = "unknown trainee parameter 'speed'; valid trainee parameters are: start_delay, .*peak_speed"
    with pytest.raises(UnknownNameError, match=listing):
        TraineeParameters.from_preset("expert", overrides={"speed": 0.1})


def test_an_out_of_range_override_names_the_parameter_and_unit() -> None:
    with pytest.raises(ParameterError, match=r"TraineeParameters.tremor_frequency must be a finite number in \[1.0, 30.0\] Hz, got 45.0"):
        TraineeParameters.from_preset("expert", overrides={"tremor_frequency": 45.0})
    with pytest.raises(ParameterError, match=r"TraineeParameters.peak_speed must be a finite number in \(0.0, 1.0\] m/s, got nan"):
        TraineeParameters.from_preset("expert", overrides={"peak_speed": math.nan})


# ------------------------------------------------------------------------------ randomness
def test_the_same_seed_gives_the_same_trajectory_and_other_seeds_differ(
    scene: Scene, device: DeviceParameters, station: TeleopParameters
) -> None:
    params = TraineeParameters.from_preset("intermediate", overrides={"start_delay": 0.5})

    def wrenches(seed: int) -> np.ndarray:
        loop = ClosedLoop.start(scene, params, 1, seed, with_robot=False, device=device, station=station)
        loop.run(4.0)
        return np.array(loop.wrenches)

    first, again, other = wrenches(11), wrenches(11), wrenches(12)
    assert np.array_equal(first, again)
    assert np.abs(first - other).max() > 0.02  # [N]; the first 4 s are the reach from the logs' start, 6 cm from the ring


@pytest.mark.parametrize("preset", ["novice", "intermediate", "expert"])
def test_the_tremor_peaks_in_the_physiological_band(scene: Scene, device: DeviceParameters, station: TeleopParameters, preset: str) -> None:
    for frequency in (TraineeParameters.from_preset(preset).tremor_frequency, 8.5):
        params = TraineeParameters.from_preset(preset, overrides={"start_delay": 10.0, "tremor_frequency": frequency})
        loop = ClosedLoop.start(scene, params, 1, 3, with_robot=False, device=device, station=station)
        intents = []
        for _ in range(4000):  # the trainee waits and holds the handle still: only tremor and slow drift move it
            loop.run(DT)
            intents.append(loop.trainee.p_device_intent)
        x = np.array(intents)
        x -= np.linspace(x[0], x[-1], len(x))
        freqs = np.fft.rfftfreq(len(x), DT)
        power = (np.abs(np.fft.rfft(x, axis=0)) ** 2).sum(axis=1)
        band = freqs > 4.0  # above voluntary movement and the visual servo's corrections (< 4 Hz)
        peak = freqs[band][np.argmax(power[band])]
        assert 8.0 <= peak <= 12.0
        assert peak == pytest.approx(frequency, abs=1.0)


def test_on_the_first_reach_the_jaws_tilt_to_the_trainees_posture(
    scene: Scene, device: DeviceParameters, station: TeleopParameters
) -> None:
    """People hold the jaws tilted from the vertical (logs: 14 deg pooled), which the pick / place fixtures feel."""
    params = TraineeParameters.from_preset(
        "intermediate",
        overrides={"start_delay": 0.5, "posture_spread": 0.0, "rotation_drift_amplitude": 0.0, "heading_drift_amplitude": 0.0},
    )
    loop = ClosedLoop.start(scene, params, 1, 3, with_robot=False, device=device, station=station)

    def jaws_tilt() -> tuple[float, float]:
        """Angle of the jaws (TCP z) from straight down [rad] and the azimuth they lean toward [rad]."""
        z = loop.T_world_tcp[:3, 2]
        return math.acos(-z[2]), math.atan2(z[1], z[0])

    loop.run(0.45)
    assert jaws_tilt()[0] < math.radians(0.2)  # waiting: the jaws as at the start, straight down
    loop.run(params.posture_turn_duration + 0.5)
    tilt, lean = jaws_tilt()
    assert tilt == pytest.approx(params.posture_tilt, abs=math.radians(0.5))
    assert lean == pytest.approx(params.posture_tilt_azimuth + 0.5 * math.pi, abs=math.radians(2.0))  # perpendicular to the tilt's axis


# --------------------------------------------------------------------- closed loops, no physics
def grasp_point(scene: Scene) -> np.ndarray:
    """Where the jaws go across the ring's tube at its start, as in the logs: the ring's centre one
    major radius along the jaws' +x axis."""
    ring = scene.ring("ring")
    x = scene.start.T_world_tcp[:3, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    return np.array(ring.center) - ring.major_radius * x


def distance_to_path(scene: Scene, points: np.ndarray) -> np.ndarray:
    dense = scene.path.point(np.linspace(0.0, 1.0, 3001))
    return np.min(np.linalg.norm(points[:, None, :2] - dense[None, :, :2], axis=2), axis=1)


@pytest.mark.parametrize("seed", [0, 1])
def test_through_the_robot_twin_the_trainee_reaches_the_ring_and_follows_the_path(
    scene: Scene, device: DeviceParameters, station: TeleopParameters, seed: int
) -> None:
    params = TraineeParameters.from_preset("intermediate")
    loop = ClosedLoop.start(scene, params, 2, seed, with_robot=True, device=device, station=station)
    budget = 60.0  # [s]: the study's intermediate-like participants took 28-57 s on benchmark two
    loop.run(budget)
    assert loop.trainee.done, loop.phase_names()
    names = loop.phase_names()
    order = [("reach", "align"), ("align", "descend"), ("close", "lift"), ("to_path", "follow_path"), ("follow_path", "transport")]
    for before, after in [*order, ("lower", "release")]:
        assert names.index(before) < names.index(after)
    tcp = np.array(loop.tcp)
    phases = np.empty(len(tcp), dtype=object)
    for (t0, phase), (t1, _) in zip(loop.phases, [*loop.phases[1:], (loop.t, None)], strict=True):
        phases[round(t0 / DT) : round(t1 / DT)] = phase
    # Reached above the ring, over the grasp point on the side the people grasped, and grasped it.
    above = tcp[:, 2] > scene.ring("ring").center[2] + 0.005
    over = np.linalg.norm(tcp[above, :2] - grasp_point(scene)[:2], axis=1)
    assert over.min() < 0.0008
    assert loop.ring.grasps >= 1
    # Then along the drawn path.
    on_path = (phases == Phase.FOLLOW_PATH) & (tcp[:, 0] > scene.path.x_start + 0.005) & (tcp[:, 0] < scene.path.x_end - 0.005)
    assert on_path.sum() > 5000  # [ticks]
    off = distance_to_path(scene, tcp[on_path][::20])
    assert off.max() < 0.012 and np.sqrt(np.mean(off**2)) < 0.006
    assert abs(tcp[on_path, 2] - scene.path.z).max() < 0.012
    # And onto the goal pin, within the study's working volume, re-centring the device on the way.
    assert loop.ring.on_pin
    extent = tcp.max(axis=0) - tcp.min(axis=0)
    assert (extent < [0.09, 0.07, 0.06]).all()
    assert loop.teleop.clutch_count >= 1
    assert loop.handle_radius_max < device.translation.workspace_radius + 0.002
    assert loop.rcm_error_max < 5e-5


def test_a_rendered_force_pushes_the_hand_and_deflects_the_tcp(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    params = TraineeParameters.from_preset("intermediate", overrides={"start_delay": 10.0, "guidance_yield": 0.0})
    force = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # [N] along device +y, from t = 1 s on
    push = ClosedLoop.start(scene, params, 1, 5, with_robot=True, device=device, station=station)
    calm = ClosedLoop.start(scene, params, 1, 5, with_robot=True, device=device, station=station)
    push.run(1.15, rendered=lambda t: force if t >= 1.0 else None)
    calm.run(1.15)
    deflection = push.tcp[-1] - calm.tcp[-1]  # same seed: the difference is the force's doing
    # Quasi-static: the hand's spring gives way by F / K; the mapping scales it and turns device +y to world -y.
    expected = station.motion_scaling * station.R_world_device @ force[:3] / params.hand_stiffness
    assert deflection == pytest.approx(expected, abs=0.15 * np.linalg.norm(expected))
    # Given time, the trainee sees the TCP off its plan and brings it back against the push, to within
    # what it does not notice (its deadband; perception noise can hide a little more).
    push.run(3.0, rendered=lambda t: force)
    calm.run(3.0)
    assert np.linalg.norm(push.tcp[-1] - calm.tcp[-1]) < 2.0 * params.fine_deadband < 0.5 * np.linalg.norm(expected)


def test_a_yielding_hand_lets_a_steady_push_lead_the_tcp(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    force = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.0])  # [N] along device +y
    spring = station.motion_scaling * station.R_world_device @ force[:3] / 110.0  # s F / K of the stiff hand
    deflections = {}
    for yield_rate in (0.0, 2.0):
        params = TraineeParameters.from_preset("intermediate", overrides={"start_delay": 10.0, "guidance_yield": yield_rate})
        push = ClosedLoop.start(scene, params, 1, 5, with_robot=False, device=device, station=station)
        calm = ClosedLoop.start(scene, params, 1, 5, with_robot=False, device=device, station=station)
        push.run(4.0, rendered=lambda t: force)
        calm.run(4.0)
        deflections[yield_rate] = (push.tcp[-1] - calm.tcp[-1]).dot(spring) / spring.dot(spring)
    assert abs(deflections[0.0]) < 0.1  # the stiff hand's servo brings the TCP back against the push
    assert deflections[2.0] > 0.5  # the yielding hand lets it lead, the servo holds it within a spring's give


def test_the_set_point_gives_way_sideways_but_not_back_against_the_planned_motion() -> None:
    rng = np.random.default_rng(11)
    trainee = _random_record(kernel.TRAINEE, rng)
    trainee[0]["clutch"]["pressed"] = False
    trainee[0]["dt"], trainee[0]["yield_per_tick"] = 0.001, 0.002
    plan = _Submovements(trainee["plan"], [0.3, -0.4, 0.2])
    plan.add(0.5, 2.0, [0.02, 0.0, 0.0])  # moving along world x at plan time 1 s
    probe = trainee.copy()
    kernel.hand_intent(probe, np.eye(4), 0, 1.25, 1.0)
    intent, ahead = probe[0]["p_intent"].copy(), probe[0]["R_device_world_scaled"] @ probe[0]["v_plan"]
    ahead /= np.linalg.norm(ahead)
    side = np.cross(ahead, [0.0, 0.0, 1.0] if abs(ahead[2]) < 0.9 else [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    moved = {}
    for name, lead in {"behind": -ahead, "beside": side, "ahead": ahead}.items():
        run = trainee.copy()
        kernel.hand_intent(run, homogeneous(np.eye(3), intent + 0.01 * lead), 0, 1.25, 1.0)
        still = trainee.copy()  # the handle at the intent: no push
        kernel.hand_intent(still, homogeneous(np.eye(3), intent), 0, 1.25, 1.0)
        moved[name] = run[0]["offset"] - still[0]["offset"]
    k = 0.002
    np.testing.assert_allclose(moved["behind"], 0.0, atol=1e-15)  # a push against the motion does not move the set point back
    np.testing.assert_allclose(moved["beside"], 0.01 * k * side, rtol=1e-9)
    np.testing.assert_allclose(moved["ahead"], 0.01 * k * ahead, rtol=1e-9)


def _run_until_carrying(loop: ClosedLoop) -> None:
    """Run until the trainee carries the ring (its transport phase), at most 40 s."""
    while loop.trainee.phase is not Phase.TRANSPORT and loop.t < 40.0:
        loop.run(0.01)
    assert loop.ring.held


def test_the_trainee_regrasps_a_ring_it_sees_drop(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    params = TraineeParameters.from_preset("intermediate", overrides={"misjudged_grasp_probability": 0.0})
    loop = ClosedLoop.start(scene, params, 1, 2, with_robot=False, device=device, station=station)
    _run_until_carrying(loop)
    loop.run(0.5)
    loop.ring.drop()  # the ring slips out of the jaws mid-transport
    loop.run(60.0)
    names = loop.phase_names()
    assert "regrasp" in names[names.index("transport") :]
    assert loop.trainee.regrasps >= 1 and loop.ring.grasps >= 2
    assert loop.trainee.done and loop.ring.on_pin


@pytest.mark.parametrize(("roll_deg", "regrasps"), [(70.0, True), (15.0, False)])
def test_a_ring_standing_up_in_the_jaws_is_put_down_and_grasped_again(
    scene: Scene, device: DeviceParameters, station: TeleopParameters, roll_deg: float, regrasps: bool
) -> None:
    """A ring that rolls up in the jaws as they close (70 deg) would not go over the pin: the trainee sees it on
    the lift and grasps again; a ring held at 15 deg is carried on."""
    params = TraineeParameters.from_preset("intermediate", overrides={"misjudged_grasp_probability": 0.0})
    loop = ClosedLoop.start(scene, params, 1, 2, with_robot=False, device=device, station=station)
    while not loop.ring.held and loop.t < 40.0:
        loop.run(0.01)
    assert loop.ring.held
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    roll_about_tube = homogeneous(np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]), np.zeros(3))  # about the TCP's y
    loop.ring.T_tcp_ring = roll_about_tube @ loop.ring.T_tcp_ring
    while loop.trainee.phase in (Phase.CLOSE, Phase.LIFT) and loop.t < 60.0:
        loop.run(0.01)
    assert (loop.trainee.phase is Phase.REGRASP) is regrasps


def test_a_ring_that_lands_beside_the_pin_is_picked_up_again(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    params = TraineeParameters.from_preset("intermediate", overrides={"misjudged_grasp_probability": 0.0})
    loop = ClosedLoop.start(scene, params, 1, 6, with_robot=False, device=device, station=station)
    loop.ring.bounce = np.array([0.012, 0.004, 0.0])  # the first release misses the pin
    loop.run(80.0)
    names = loop.phase_names()
    after_first_release = names[names.index("retreat") :]
    assert after_first_release[:2] == ["retreat", "regrasp"]  # it looked, saw the ring off the pin, went back
    assert "lift" in after_first_release and loop.ring.grasps >= 2
    assert loop.trainee.done and loop.ring.on_pin


def test_a_ring_that_falls_off_the_pad_is_not_chased(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    """The task is on the pad: a ring on the table beside it is left there (the trial runs into its time limit)."""
    params = TraineeParameters.from_preset("intermediate", overrides={"misjudged_grasp_probability": 0.0})
    loop = ClosedLoop.start(scene, params, 1, 2, with_robot=False, device=device, station=station)
    _run_until_carrying(loop)
    loop.ring.drop()
    beside_pad = np.array([scene.pad.center[0] - 0.5 * scene.pad.size[0] - 0.02, scene.pad.center[1], scene.pad.top_z - scene.pad.size[2]])
    loop.ring.T_world_ring = homogeneous(np.eye(3), beside_pad)  # it fell over the pad's edge onto the table
    dropped_at = len(loop.tcp)
    loop.run(20.0)
    assert loop.trainee.phase is Phase.REGRASP  # it saw the drop, opened the jaws, and waits
    assert "reach" not in loop.phase_names()[loop.phase_names().index("transport") :]
    assert np.min(np.array(loop.tcp[dropped_at:])[:, 0]) > scene.pad.center[0] - 0.5 * scene.pad.size[0]


def test_a_gross_move_starts_from_where_the_tcp_is_seen(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    """A push early in the lift (a fixture the hand gives way to) leaves the TCP off the plan within the deadband;
    the move to the path's start is planned from the seen TCP and homes in on it, so it does not carry that error
    past the start."""
    params = TraineeParameters.from_preset("novice", overrides={"misjudged_grasp_probability": 0.0, "drift_amplitude": 0.0})
    push = np.zeros(6)
    push[:3] = station.R_world_device.T @ np.array([-1.0, 0.0, 0.0])  # [N], toward world -x, the way to the path's start
    loop = ClosedLoop.start(scene, params, 2, 1, with_robot=False, device=device, station=station)
    while loop.trainee.phase is not Phase.TO_PATH and loop.t < 60.0:
        # The first second of the lift: then the spring of the hand has relaxed, what the hand gave way stays.
        loop.run(0.01, rendered=lambda t: push if loop.trainee.phase is Phase.LIFT and t < loop.phases[-1][0] + 1.0 else None)
    lifted = len(loop.tcp)
    while loop.trainee.phase is Phase.TO_PATH:
        loop.run(0.01)
    assert loop.trainee.phase is Phase.FOLLOW_PATH
    start = scene.path.point(np.array([0.0]))[0]
    grasped = round(next(t for t, phase in loop.phases if phase is Phase.LIFT) / DT)
    assert min(p[0] for p in loop.tcp[grasped:lifted]) - loop.tcp[grasped][0] < -0.004  # [m] the hand gave way in the lift
    assert abs(loop.tcp[-1][0] - start[0]) < 0.002  # [m] perception noise; planned from the plan: the error above


def test_a_hand_held_back_on_the_path_still_gets_along_it(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    """A steady 2 N push back along the path (world -x): the hand does not give way back against its
    planned motion, so the tool still gets along the path (a set point yielding every way stalls it)."""
    params = TraineeParameters.from_preset("intermediate", overrides={"misjudged_grasp_probability": 0.0})
    hold = np.zeros(6)
    hold[:3] = station.R_world_device.T @ np.array([-2.0, 0.0, 0.0])
    loop = ClosedLoop.start(scene, params, 2, 0, with_robot=False, device=device, station=station)
    while loop.trainee.phase is not Phase.FOLLOW_PATH and loop.t < 60.0:
        loop.run(0.01)
    x_start = loop.tcp[-1][0]
    loop.run(4.0, rendered=lambda t: hold)
    assert loop.trainee.phase is Phase.FOLLOW_PATH
    assert loop.tcp[-1][0] - x_start > 0.01  # [m] in 4 s


@pytest.mark.parametrize("seed", range(4))
def test_a_drifting_hand_homes_in_on_the_paths_start(scene: Scene, device: DeviceParameters, station: TeleopParameters, seed: int) -> None:
    """Twice the novice's drift on gross moves, a deadband of 12 mm: the last submovement of the move to the
    path's start is watched closely, so the TCP starts the path within 4 mm of its start, as people did."""
    params = TraineeParameters.from_preset("novice", overrides={"misjudged_grasp_probability": 0.0, "drift_amplitude": 0.032})
    loop = ClosedLoop.start(scene, params, 2, seed, with_robot=False, device=device, station=station)
    while loop.trainee.phase is not Phase.FOLLOW_PATH and loop.t < 60.0:
        loop.run(0.01)
    start = scene.path.point(np.array([0.0]))[0]
    assert np.linalg.norm(loop.tcp[-1][:2] - start[:2]) < 0.004  # [m]


def test_the_descent_judges_depth_again_on_the_way_down(
    scene: Scene, device: DeviceParameters, station: TeleopParameters, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A grasp point seen too deep by 30% of its distance (4.5 mm from the hover height): judged again each time
    the distance has halved, the jaws come down to within 1.5 mm of the grasp height, not 4.5 mm below it."""

    def seen_deeper(trainee: ScriptedTrainee, p: list[float], frame: object) -> list[float]:
        distance = math.dist(p, frame.p_tcp)  # type: ignore[attr-defined]
        return [p[0], p[1], p[2] - 0.3 * distance]

    monkeypatch.setattr(ScriptedTrainee, "_seen_target", seen_deeper)
    exact = {"misjudged_grasp_probability": 0.0, "perception_noise": 0.0, "perception_noise_ratio": 0.0}
    params = TraineeParameters.from_preset("novice", overrides=exact)
    loop = ClosedLoop.start(scene, params, 1, 0, with_robot=False, device=device, station=station)
    while loop.trainee.phase is not Phase.CLOSE and loop.t < 60.0:
        loop.run(0.01)
    descended = round(next(t for t, phase in loop.phases if phase is Phase.DESCEND) / DT)
    grasp_z = scene.ring("ring").center[2] + params.grasp_height
    assert min(p[2] for p in loop.tcp[descended:]) > grasp_z - 0.0015  # [m]


def test_a_misjudged_grasp_misses_and_is_retried(scene: Scene, device: DeviceParameters, station: TeleopParameters) -> None:
    params = TraineeParameters.from_preset("expert", overrides={"misjudged_grasp_probability": 1.0})
    loop = ClosedLoop.start(scene, params, 1, 4, with_robot=False, device=device, station=station)
    loop.run(40.0)  # the first reach, from the logs' start 6 cm from the ring, takes about 4 s
    assert loop.ring.grasps == 0  # every attempt aims misjudged_grasp_error off the tube
    assert loop.trainee.regrasps >= 2
    assert loop.phase_names().count("descend") >= 3


def test_the_trainee_reads_neither_scope_nor_fixtures() -> None:
    """Assistance reaches the trainee only as force on the handle: it and its hand import nothing that knows about it."""
    allowed = {
        "twinscope.twin.config", "twinscope.app.operator.device", "twinscope.app.operator.device_kernel", "twinscope.app.operator.hand",
        "twinscope.app.operator.teleop", "twinscope.app.operator.teleop_kernel", "twinscope.app.operator.trainee",
        "twinscope.app.operator.trainee_kernel", "twinscope.twin.assets", "twinscope.twin.device", "twinscope.twin.errors",
        "twinscope.twin.scene", "twinscope.twin.spatial",
    }  # fmt: skip
    for module in ("trainee", "trainee_kernel", "hand", "device", "device_kernel", "teleop", "teleop_kernel"):
        source = Path(__file__).resolve().parents[1] / "app" / "operator" / f"{module}.py"
        imported = set()
        for node in ast.walk(ast.parse(source.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module)
            elif isinstance(node, ast.Import):
                imported.update(alias.name for alias in node.names)
        twinscope = {name for name in imported if name.startswith("twinscope")}
        assert twinscope <= allowed, module


def test_the_trainee_grasps_the_tube_on_the_peoples_side_from_whichever_side_it_comes(
    scene: Scene, device: DeviceParameters, station: TeleopParameters
) -> None:
    ring = scene.ring("ring")
    x = scene.start.T_world_tcp[:3, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    # The TCP starts 20 mm along the jaws' +x from the ring's centre, nearer the tube point the people did not grasp.
    start = np.array(ring.center) + 0.020 * x + [0.0, 0.0, 0.03]
    elsewhere = dataclasses.replace(scene, start=dataclasses.replace(scene.start, tcp_position=tuple(start)))
    loop = ClosedLoop.start(
        elsewhere, TraineeParameters.from_preset("intermediate"), 1, 0, with_robot=False, device=device, station=station
    )
    while loop.trainee.phase is not Phase.CLOSE and loop.t < 30.0:
        loop.run(0.1)
    assert loop.trainee.phase is Phase.CLOSE
    people_side = np.array(ring.center) - ring.major_radius * x
    assert np.linalg.norm(loop.tcp[-1][:2] - people_side[:2]) < 0.003


# ---------------------------------------------------------------------------------------- the compiled tick
def _min_jerk_reference(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tau = np.clip(tau, 0.0, 1.0)
    return 10.0 * tau**3 - 15.0 * tau**4 + 6.0 * tau**5, 30.0 * tau**2 - 60.0 * tau**3 + 30.0 * tau**4


def test_the_plan_is_the_sum_of_its_minimum_jerk_submovements() -> None:
    """The compiled evaluation on 40 overlapping submovements, 20 at once at the start (more than the plan's first array holds)."""
    rng = np.random.default_rng(3)
    n = 40
    start = rng.uniform(-0.1, 0.1, 3)
    t0 = np.sort(np.concatenate([rng.uniform(0.0, 0.5, 20), rng.uniform(0.5, 10.0, 20)]))
    duration = rng.uniform(0.6, 3.0, n)
    delta = rng.uniform(-0.02, 0.02, (n, 3))
    plan = _Submovements(np.zeros(1, kernel.PLAN), start.tolist())
    added = 0
    for t in np.linspace(0.0, 14.0, 1401):
        while added < n and t0[added] <= t:  # each submovement is added when it starts, as the trainee adds them
            plan.add(float(t0[added]), float(duration[added]), delta[added].tolist())
            added += 1
        p, v = plan.evaluate(float(t))
        s, ds = _min_jerk_reference((t - t0[:added]) / duration[:added])
        np.testing.assert_allclose(p, start + s @ delta[:added], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(v, (ds / duration[:added]) @ delta[:added], rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(plan.end(), start + delta[:added].sum(axis=0), rtol=0.0, atol=1e-12)
    assert plan.idle()
    plan.add(14.0, 1.0, [0.01, 0.0, 0.0])
    plan.freeze(14.5)  # stops halfway
    assert plan.idle()
    np.testing.assert_allclose(plan.end(), start + delta.sum(axis=0) + [0.005, 0.0, 0.0], rtol=0.0, atol=1e-12)


def test_a_plan_refuses_more_overlapping_submovements_than_it_holds() -> None:
    plan = _Submovements(np.zeros(1, kernel.PLAN), [0.0, 0.0, 0.0])
    for _ in range(kernel.MAX_MOVES):
        plan.add(0.0, 1.0, [0.001, 0.0, 0.0])
    with pytest.raises(InvalidCommandError, match=f"at most {kernel.MAX_MOVES} overlapping submovements"):
        plan.add(0.0, 1.0, [0.001, 0.0, 0.0])
    plan.evaluate(2.0)  # all done: they fold into the base, and the plan has room again
    plan.add(2.0, 1.0, [0.001, 0.0, 0.0])
    np.testing.assert_allclose(plan.end(), [0.001 * (kernel.MAX_MOVES + 1), 0.0, 0.0], rtol=1e-12)


def _random_record(dtype: np.dtype, rng: np.random.Generator) -> np.ndarray:
    """An array of shape (1,) of the record dtype with every float field uniform in [-1, 1]."""
    record = np.zeros(1, dtype)

    def fill(view: np.ndarray) -> None:
        if view.dtype.names is None:
            if view.dtype.kind == "f":
                view[...] = rng.uniform(-1.0, 1.0, view.shape)
            return
        for name in view.dtype.names:
            fill(view[name])

    fill(record)
    return record


@pytest.mark.parametrize("clutching", [False, True])
def test_the_compiled_hand_intent_is_the_models_arithmetic(clutching: bool) -> None:
    """Tremor resonator, smoothed drift, plan through the internal model of the mapping, re-centring, yielding offset, grip."""
    rng = np.random.default_rng(5)
    trainee = _random_record(kernel.TRAINEE, rng)
    record = trainee[0]
    record["noise"]["tremor"] = rng.standard_normal((kernel.NOISE_ROWS, 3))
    record["noise"]["drift"] = rng.standard_normal((kernel.NOISE_ROWS, 3))
    record["clutch"]["pressed"] = clutching
    dt = 0.001
    record["dt"] = dt
    record["clutch"]["duration"], record["clutch"]["t0"] = 0.4, 1.1
    record["grip"]["t0"], record["grip"]["duration"] = 1.0, 0.5
    T_device_handle = homogeneous(np.eye(3), rng.uniform(-0.05, 0.05, 3))
    plan = _Submovements(trainee["plan"], [0.3, -0.4, 0.2])
    plan.add(0.5, 2.0, [0.01, -0.02, 0.005])
    t, plan_t = 1.25, 1.0
    before = trainee.copy()[0]
    g, g_rate = kernel.hand_intent(trainee, T_device_handle, 2, t, plan_t)

    draw = before["noise"][2]
    tremor_, drift_, clutch, grip = before["tremor"], before["drift"], before["clutch"], before["grip"]
    previous, older = tremor_["previous"], tremor_["older"]
    tremor = tremor_["a1"] * previous + tremor_["a2"] * older + tremor_["gain"] * draw["tremor"]
    a = drift_["decay"]
    drift = a * drift_["value"] + (1.0 - a) * drift_["source"]
    source = a * drift_["source"] + drift_["gain"] * draw["drift"]
    s, ds = _min_jerk_reference(np.array([(plan_t - 0.5) / 2.0]))
    p_plan = np.array([0.3, -0.4, 0.2]) + s[0] * np.array([0.01, -0.02, 0.005])
    v_plan = ds[0] / 2.0 * np.array([0.01, -0.02, 0.005])
    R = before["R_device_world_scaled"]
    offset = before["offset"]
    if clutching:
        sj, dsj = _min_jerk_reference(np.array([(t - 1.1) / 0.4]))
        base = R @ p_plan + offset + sj[0] * clutch["delta"]
        v_base = dsj[0] / 0.4 * clutch["delta"]
    else:
        offset = offset + dt * before["offset_rate"]
        base, v_base = R @ p_plan + offset, R @ v_plan
    intent = base + drift + tremor
    if not clutching:
        give = before["yield_per_tick"] * (T_device_handle[:3, 3] - intent)
        back = give @ v_base
        if back < 0.0:  # never back against the planned motion
            give = give - back / (v_base @ v_base) * v_base
        offset = offset + give
    sg, dsg = _min_jerk_reference(np.array([(t - 1.0) / 0.5]))
    span = grip["end_angle"] - grip["start_angle"]

    close = {"rtol": 1e-12, "atol": 1e-12}
    np.testing.assert_allclose(record["p_intent"], intent, **close)
    np.testing.assert_allclose(record["v_intent"], v_base + (tremor - previous) / dt, rtol=1e-9)
    np.testing.assert_allclose([g, g_rate], [grip["start_angle"] + sg[0] * span, dsg[0] * span / 0.5], **close)
    np.testing.assert_allclose(
        np.concatenate([record["tremor"]["previous"], record["tremor"]["older"]]), np.concatenate([tremor, previous]), **close
    )
    np.testing.assert_allclose(record["drift"]["value"], drift, **close)
    np.testing.assert_allclose(record["drift"]["source"], source, **close)
    np.testing.assert_allclose(record["offset"], offset, **close)
    np.testing.assert_allclose(np.concatenate([record["p_plan"], record["v_plan"]]), np.concatenate([p_plan, v_plan]), **close)
