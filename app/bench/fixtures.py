"""Fixture benchmark: switching step, passivity of a stiff virtual wall, and the cost of one tick.

- Switching: one AF replaced by another at a different pose, the TCP at rest; the largest change of
  the rendered force between consecutive 1 ms ticks, with the fade and (for contrast) without it.
- Passivity: a 1-DoF virtual wall of 20 kN/m hit at 0.1 m/s by a device of 0.1 kg and 0.2 N s/m,
  1 kHz zero-order hold, 10 um position quantisation. Rebound ratio = speed leaving / speed
  arriving, both where the device crosses 0.5 mm in front of the wall, over 50 contact phases (start
  positions spread over one tick of travel): the least for the uncontrolled and the naive-pairing
  cases, the largest with the controller (with and without the quantisation bound). A soft damped
  workspace fixture (500 N/m, 2 N s/m) hit the same way must never make the controller act.
- Cost: all fixtures of the busiest SCT state (an AF, an RF with 3 POIs -- TCP, wrist and the shaft
  as a python-fcl capsule --, the workspace limit and the gripper wall) on a real RobotTwin moving
  along a circle, every RF POI inside its box so the eq. (1) mapping runs every tick; the time of one
  pipeline tick (the RDT's step runs in between, as in the real loop, so caches are not warm). The
  poses are the RDT's output; reading them (`poses_us_p50`) is timed apart. For comparison the same
  state with the RF being the pad, below the instrument (nothing to map): `*_no_contact`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from twinscope.fixtures import (
    AttractiveParams,
    CapsulePoi,
    DeviceSample,
    FixtureParams,
    FixturePipeline,
    GripperWallParams,
    LorentzianScale,
    PassivityController,
    PassivitySettings,
    PipelineConfig,
    RepulsiveParams,
    WorkspaceLimitParams,
    workspace_force,
)
from twinscope.fixtures.passivity import Pairing
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous, load_scene


# ----------------------------------------------------------------------------- passivity
@dataclass(frozen=True, kw_only=True)
class WallContact:
    """A 1-DoF device (mass, viscous damping) moving at `speed` toward a virtual wall at x = 0."""

    mass: float = 0.1  # [kg]
    damping: float = 0.2  # the device's own [N s/m]
    speed: float = 0.1  # approach speed [m/s]
    dt: float = 0.001  # zero-order-hold period [s]
    quantum: float = 1e-5  # position quantisation of the encoder [m]
    start: float = -1e-3  # initial position [m]
    reference: float = -5e-4  # where the speeds in and out are measured [m]
    duration: float = 0.1  # [s]
    substeps: int = 10  # exact integration steps per tick (for locating the crossings)

    def __post_init__(self) -> None:
        for name in ("mass", "damping", "speed", "dt", "quantum", "duration"):
            if not getattr(self, name) > 0.0:
                raise TwinscopeError(f"WallContact.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.start < self.reference < 0.0 or self.substeps < 1:
            raise TwinscopeError("WallContact needs start < reference < 0 (the wall is at 0) and substeps >= 1")


Wall = Callable[[float, float], float]  # (quantised position [m], velocity [m/s]) -> force [N]


def hard_wall(stiffness: float) -> Wall:
    """f(x, v) = -stiffness * max(x, 0): a pure spring wall [N] at x = 0 (x, v quantised)."""

    def force(x: float, v: float) -> float:
        return -stiffness * x if x > 0.0 else 0.0

    return force


def soft_fixture(params: WorkspaceLimitParams) -> Wall:
    """The library's workspace-limit fixture restricted to the x axis (allowed side x <= 0)."""

    def force(x: float, v: float) -> float:
        return float(workspace_force(np.array([x, 0.0, 0.0]), np.array([v, 0.0, 0.0]), params)[0])

    return force


def wall_contact(contact: WallContact, wall: Wall, controller: PassivityController | None) -> tuple[float, int]:
    """Simulate one contact; (rebound ratio |v_out| / v_in at the reference position, ticks the controller acted).

    The device obeys m x'' = -b x' + f with f held constant over each tick (solved exactly); the
    wall and the controller see only the quantised position and the velocity over the last tick.
    A device the controller stops before it gets back to the reference position counts as ratio 0.
    """
    m, b, T = contact.mass, contact.damping, contact.dt
    h = T / contact.substeps
    decay = math.exp(-b / m * h)
    x, v = contact.start, contact.speed
    q = contact.quantum
    x_measured_prev = round(x / q) * q
    v_in = v_out = None
    acted = 0
    for _ in range(round(contact.duration / T)):
        x_measured = round(x / q) * q
        v_measured = (x_measured - x_measured_prev) / T
        x_measured_prev = x_measured
        f = wall(x_measured, v_measured)
        if controller is not None:
            f = controller.command([f], [v_measured])[0]
            acted += controller.beta > 0.0
            controller.hold([f])
        v_terminal = f / b
        for _ in range(contact.substeps):
            x_next = x + v_terminal * h + (v - v_terminal) * (1.0 - decay) * m / b
            v_next = v_terminal + (v - v_terminal) * decay
            crossing = (contact.reference - x) / (x_next - x) if x_next != x else -1.0
            if 0.0 <= crossing < 1.0:
                v_cross = v + (v_next - v) * crossing
                if v_in is None and v_next > 0.0:
                    v_in = v_cross
                elif v_in is not None and v_out is None and v_next < 0.0:
                    v_out = v_cross
            x, v = x_next, v_next
    if v_in is None:
        raise TwinscopeError("the device never reached the reference position; lengthen WallContact.duration")
    return (0.0 if v_out is None else abs(v_out) / v_in), acted


def contact_phases(contact: WallContact, count: int = 50) -> list[WallContact]:
    """The same contact started at `count` positions spread over one tick of travel."""
    step = contact.speed * contact.dt / count
    return [replace(contact, start=contact.start - k * step) for k in range(count)]


def wall_controller(contact: WallContact, pairing: Pairing, quantum_aware: bool = True) -> PassivityController:
    settings = PassivitySettings()
    return PassivityController(
        dt=contact.dt,
        alpha_max=(settings.alpha_max_linear,),
        resolution=(contact.quantum if quantum_aware else 0.0,),
        pairing=pairing,
    )


def passivity_figures(contact: WallContact | None = None) -> dict[str, float]:
    contact = contact or WallContact()
    wall = hard_wall(20_000.0)
    phases = contact_phases(contact)
    off = [wall_contact(c, wall, None)[0] for c in phases]
    on = [wall_contact(c, wall, wall_controller(c, "held"))[0] for c in phases]
    plain = [wall_contact(c, wall, wall_controller(c, "held", quantum_aware=False))[0] for c in phases]
    naive = [wall_contact(c, wall, wall_controller(c, "naive"))[0] for c in phases]
    soft = soft_fixture(WorkspaceLimitParams(normal=(-1.0, 0.0, 0.0), offset=0.0, stiffness=500.0, damping=2.0))
    soft_acted = sum(wall_contact(c, soft, wall_controller(c, "held"))[1] for c in phases)
    return {
        "wall_rebound_ratio_off": min(off),
        "wall_rebound_ratio_on": max(on),
        "wall_rebound_ratio_on_without_quantisation_bound": max(plain),
        "naive_pairing_rebound_ratio": min(naive),
        "soft_fixture_controller_ticks": int(soft_acted),
    }


# ------------------------------------------------------------------------------ switching
def _static_device(robot: RobotTwin) -> DeviceSample:
    T = robot.frame_pose("tcp")
    return DeviceSample(position=T[:3, 3].copy(), rotation=T[:3, :3].copy(), gripper_angle=robot.scene.start.gripper_angle)


def pad_workspace_limit(scene: Scene) -> WorkspaceLimitParams:
    """The system fixture of the paper: nothing below the training pad's bottom (world z)."""
    return WorkspaceLimitParams(normal=(0.0, 0.0, 1.0), offset=scene.pad.center[2] - 0.5 * scene.pad.size[2])


def switch_figures(scene: Scene) -> dict[str, float]:
    """Replace an AF 10 mm to the TCP's +x by one 10 mm to its -y (10 N each), TCP at rest."""
    robot = RobotTwin(scene)
    T_tcp = robot.frame_pose("tcp")
    poses = []
    for offset in ((0.010, 0.0, 0.0), (0.0, -0.010, 0.0)):
        T = T_tcp.copy()
        T[:3, 3] += offset
        poses.append(T)
    first, second = (
        AttractiveParams(T_world_af=T, td_af=0.0, rd_af=0.3, stiffness=2000.0, s_f=LorentzianScale(half_distance=0.01)) for T in poses
    )
    device = _static_device(robot)
    results = {}
    for label, tau in (("fade", 0.2), ("no_fade", 1e-9)):
        pipeline = FixturePipeline(robot, pad_workspace_limit(scene), PipelineConfig(fade_time_constant=tau))
        pipeline.set_fixtures([first])
        frames = {name: robot.frame_pose(name) for name in pipeline.required_frames}
        forces = []
        for k in range(1500):
            if k == 300:
                pipeline.set_fixtures([second])
            forces.append(pipeline.tick(frames, device.gripper_angle, device).wrench_device[:3])
        steps = np.linalg.norm(np.diff(np.array(forces), axis=0), axis=1)
        results[label] = (float(steps.max()), float(np.linalg.norm(np.array(forces), axis=1).max()))
    return {
        "switch_max_step_N": results["fade"][0],
        "switch_step_without_fade_N": results["no_fade"][0],
        "switch_max_force_N": results["fade"][1],
    }


# ---------------------------------------------------------------------------------- cost
def busiest_state(scene: Scene, robot: RobotTwin, contact: bool = True) -> tuple[list[FixtureParams], WorkspaceLimitParams]:
    """AF on the ring, an RF box with the TCP, wrist and shaft as POIs, the gripper wall.

    contact: the box reaches 3 mm above the wrist, so all three POIs are inside it (the worst case:
    two wrenches to map every tick); otherwise it is the pad itself, below the instrument.
    """
    ring = scene.rings[0]
    T_af = homogeneous(scene.start.T_world_tcp[:3, :3], ring.center)
    af = AttractiveParams(T_world_af=T_af, td_af=ring.major_radius, rd_af=0.35, stiffness=400.0, rotational_stiffness=0.3)
    wrist_z = robot.frame_pose("wrist")[2, 3]
    bottom = scene.pad.center[2] - 0.5 * scene.pad.size[2]
    top = wrist_z + 0.003 if contact else scene.pad.top_z
    center = (scene.pad.center[0], scene.pad.center[1], 0.5 * (bottom + top))
    T_shaft = robot.frame_pose("shaft_base")
    shaft_length = float(np.linalg.norm(robot.frame_pose("shaft_tip")[:3, 3] - T_shaft[:3, 3]))
    shaft = CapsulePoi(frame="shaft_base", length=shaft_length, radius=0.005)  # the URDF's shaft cylinder
    rf = RepulsiveParams(
        T_world_rf=homogeneous(np.eye(3), center),
        dim_rf=(scene.pad.size[0], scene.pad.size[1], top - bottom),
        pd_rf=0.004,
        pois=("tcp", "wrist", shaft),
    )
    wall = GripperWallParams(angle=0.17, force=1.0, width=0.02)
    return [af, rf, wall], pad_workspace_limit(scene)


def cost_figures(scene: Scene, ticks: int = 5000, warmup: int = 200, contact: bool = True) -> dict[str, float]:
    robot = RobotTwin(scene)
    fixtures, workspace = busiest_state(scene, robot, contact)
    pipeline = FixturePipeline(robot, workspace)
    pipeline.set_fixtures(fixtures)
    T0 = scene.start.T_world_tcp
    dt = pipeline.config.dt
    tick_ns = np.empty(ticks)
    max_force = 0.0
    mapped = 0
    clock = time.perf_counter_ns
    names = pipeline.required_frames
    poses_ns = np.empty(ticks)
    for k in range(warmup + ticks):
        t = k * dt
        T = T0.copy()
        T[:3, 3] += (0.004 * math.cos(2.0 * math.pi * 0.5 * t) - 0.004, 0.004 * math.sin(2.0 * math.pi * 0.5 * t), 0.0)
        gripper = 0.17 + 0.03 * math.sin(2.0 * math.pi * 0.7 * t)  # through the gripper wall and back
        state = robot.step(T, gripper)
        device = DeviceSample(position=state.T_world_tcp[:3, 3], rotation=state.T_world_tcp[:3, :3], gripper_angle=gripper)
        start = clock()
        frames = {name: robot.frame_pose(name) for name in names}
        middle = clock()
        out = pipeline.tick(frames, state.gripper_angle, device)
        stop = clock()
        if k >= warmup:
            poses_ns[k - warmup] = middle - start
            tick_ns[k - warmup] = stop - middle
            mapped += out.mapped_wrenches > 0
            max_force = max(max_force, float(np.linalg.norm(out.wrench_device[:3])))
    return {
        "tick_us_p50": float(np.percentile(tick_ns, 50) / 1e3),
        "tick_us_p99": float(np.percentile(tick_ns, 99) / 1e3),
        "poses_us_p50": float(np.percentile(poses_ns, 50) / 1e3),
        "mapped_tick_fraction": mapped / ticks,
        "cost_max_force_N": max_force,
    }


def run() -> dict[str, float]:
    scene = load_scene("dlr")
    switching = switch_figures(scene)
    cost = cost_figures(scene)
    figures: dict[str, float] = {
        "switch_max_step_N": switching["switch_max_step_N"],
        "switch_step_without_fade_N": switching["switch_step_without_fade_N"],
    }
    figures.update(passivity_figures())
    figures["max_force_seen_N"] = max(switching["switch_max_force_N"], cost["cost_max_force_N"])
    figures["tick_us_p50"] = cost["tick_us_p50"]
    figures["tick_us_p99"] = cost["tick_us_p99"]
    figures["poses_us_p50"] = cost["poses_us_p50"]
    figures["mapped_tick_fraction"] = cost["mapped_tick_fraction"]
    free = cost_figures(scene, ticks=2000, contact=False)
    figures["tick_us_p50_no_contact"] = free["tick_us_p50"]
    figures["mapped_tick_fraction_no_contact"] = free["mapped_tick_fraction"]
    return figures
