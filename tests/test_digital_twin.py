"""The digital twin: RDT as master, ODT following each tick, and the context C of Algorithm 2."""

from __future__ import annotations

import numpy as np
import pytest

from twinscope.app.bench.odt import PickPlaceScript, ScriptedOperator
from twinscope.twin.digital_twin import DigitalTwin, SyncTolerance, TwinSyncError
from twinscope.twin.errors import TwinscopeError, UnknownNameError
from twinscope.twin.odt import INSTRUMENT, OdtEventKind, PhysicsBlowupError
from twinscope.twin.scene import Scene

G = 9.81


@pytest.fixture
def twin(scene: Scene) -> DigitalTwin:
    return DigitalTwin(scene)


def _lissajous(twin: DigitalTwin, seconds: float, seed: int) -> float:
    """Drive the TCP along a seeded Lissajous figure above the ring; the worst sync error [m]."""
    rng = np.random.default_rng(seed)
    amplitude = rng.uniform(0.005, 0.015, 3)
    frequency = rng.uniform(0.3, 1.0, 3)
    T0 = twin.state.T_world_tcp.copy()
    worst = 0.0
    for k in range(1, round(seconds / twin.robot.settings.dt) + 1):
        t = k * twin.robot.settings.dt
        T = T0.copy()
        T[:3, 3] += amplitude * np.sin(2.0 * np.pi * frequency * t)
        twin.step(T, 0.1 + 0.1 * np.sin(3.0 * t))
        worst = max(worst, twin.check_sync()[0])
    return worst


def test_object_twin_jaws_follow_the_robot_twin_tcp(twin: DigitalTwin) -> None:
    worst = _lissajous(twin, seconds=1.0, seed=11)
    assert worst < 1e-6  # the clevis reaches each commanded pose within the step
    for link, T in twin.objects.jaw_poses().items():  # free jaws: where the RDT has them
        T_rdt = twin.robot.frame_pose(link)
        assert T[:3, 3] == pytest.approx(T_rdt[:3, 3], abs=1e-6)
        assert T[:3, :3] == pytest.approx(T_rdt[:3, :3], abs=2e-3)  # the jaw servo lags the gripper by < 2 mrad


def test_sync_check_raises_when_the_jaws_are_not_at_the_tcp(twin: DigitalTwin) -> None:
    twin.step(twin.state.T_world_tcp, 0.2)
    elsewhere = twin.state.T_world_tcp.copy()
    elsewhere[2, 3] += 5e-4
    twin.objects.place_instrument(elsewhere, 0.2)
    with pytest.raises(TwinSyncError, match=r"0\.500 mm .* in free space"):
        twin.check_sync()


def test_jaws_pushed_into_the_pad_are_blocked_not_out_of_sync(scene: Scene) -> None:
    twin = DigitalTwin(scene, sync_tolerance=SyncTolerance(position=2e-5))  # tight: free motion tracks to < 1 um
    T = twin.state.T_world_tcp.copy()
    T[:3, 3] = (0.37, -0.40, scene.pad.top_z + 0.003)  # closed jaw tips 2 mm above the pad, away from objects
    twin.reset(T, 0.002)
    for _ in range(300):  # down at 10 mm/s: the RDT's TCP ends 1 mm deeper than the pad lets the jaws go
        T[2, 3] -= 1e-5
        twin.step(T, 0.002)
    assert twin.blocked
    blocked = [e for e in twin.events if e.kind is OdtEventKind.INSTRUMENT_BLOCKED]
    assert len(blocked) == 1 and "'pad'" in blocked[0].detail
    for _ in range(300):
        T[2, 3] += 1e-5
        twin.step(T, 0.002)
    assert not twin.blocked
    assert twin.check_sync()[0] < 1e-6


def test_sync_tolerance_is_validated() -> None:
    with pytest.raises(TwinscopeError, match=r"SyncTolerance\.position"):
        SyncTolerance(position=0.0)


def test_context_with_a_robot_component_as_reference(twin: DigitalTwin, scene: Scene) -> None:
    """Algorithm 2, robot reference: gripper and pose from the RDT, target and wrench from the ODT."""
    twin.step(twin.state.T_world_tcp, 0.15)
    context = twin.context("tcp", "ring")
    assert context.T_world_ref == pytest.approx(twin.robot.frame_pose("tcp"))
    assert context.gripper == pytest.approx(twin.state.gripper_angle)
    assert context.T_world_tar == pytest.approx(twin.objects.pose("ring"))
    delta = context.T_world_tar[:3, 3] - context.T_world_ref[:3, 3]
    assert (context.dx, context.dy, context.dz) == pytest.approx(tuple(delta))
    assert context.d == pytest.approx(np.linalg.norm(delta))
    assert context.dxy == pytest.approx(np.linalg.norm(delta[:2]))
    assert context.force == 0.0 and context.torque == 0.0  # the jaws are above the ring
    rdt = twin.get_update_rdt("wrist")
    assert rdt.T_world_ref == pytest.approx(twin.robot.frame_pose("wrist"))
    assert twin.is_robot_component("wrist") and not twin.is_robot_component("ring")


def test_context_with_an_object_as_reference(twin: DigitalTwin, scene: Scene) -> None:
    """Algorithm 2, object reference: everything from the ODT (the ring resting on the pad)."""
    for _ in range(100):
        twin.step(twin.state.T_world_tcp, 0.2)
    context = twin.context("ring", "pad")
    assert context.T_world_ref == pytest.approx(twin.objects.pose("ring"))
    assert context.dz == pytest.approx(scene.pad.top_z - context.T_world_ref[2, 3])
    assert context.wrench_ref_tar[:3] == pytest.approx([0.0, 0.0, scene.rings[0].mass * G], abs=1e-6)
    goal = twin.context("ring", "goal")
    assert goal.T_world_tar[:3, 3] == pytest.approx(scene.pin("goal").base)
    assert goal.force == 0.0


def test_wrench_on_another_robot_component_is_moved_to_its_origin(twin: DigitalTwin, scene: Scene) -> None:
    ScriptedOperator(twin).grasp("ring", PickPlaceScript())
    assert twin.semantic("ring_grasped", "ring") is True
    at_tcp = twin.get_update_odt("tcp", "ring").wrench_ref_tar
    at_wrist = twin.get_update_odt("wrist", "ring").wrench_ref_tar
    lever = twin.robot.frame_pose("tcp")[:3, 3] - twin.robot.frame_pose("wrist")[:3, 3]
    assert at_wrist[:3] == pytest.approx(at_tcp[:3])
    assert at_wrist[3:] == pytest.approx(at_tcp[3:] + np.cross(lever, at_tcp[:3]), abs=1e-9)
    assert at_tcp[:3] == pytest.approx(twin.objects.wrench(INSTRUMENT, "ring")[:3])


def test_unknown_names_and_robot_targets_are_refused(twin: DigitalTwin) -> None:
    with pytest.raises(UnknownNameError, match="robot component or object"):
        twin.context("tcp", "cube")
    with pytest.raises(UnknownNameError, match="robot component or object"):
        twin.context("elbow", "ring")
    with pytest.raises(UnknownNameError, match="target object"):
        twin.context("ring", "wrist")
    with pytest.raises(UnknownNameError):
        twin.semantic("ring_on_table", "ring")


def test_reset_puts_robot_and_objects_back_at_the_start(twin: DigitalTwin, scene: Scene) -> None:
    _lissajous(twin, seconds=0.3, seed=2)
    twin.reset()
    assert twin.time == 0.0 and twin.events == []
    assert twin.objects.pose(INSTRUMENT) == pytest.approx(twin.state.T_world_tcp, abs=1e-9)
    assert twin.objects.pose("ring")[:3, 3] == pytest.approx(scene.rings[0].center)


def test_blow_up_marks_the_twin_invalid(twin: DigitalTwin) -> None:
    twin.objects.apply_external_force("ring", np.array([0.0, 0.0, 20.0]))
    twin.step(twin.state.T_world_tcp, 0.2)
    assert not twin.valid
    with pytest.raises(PhysicsBlowupError):
        twin.step(twin.state.T_world_tcp, 0.2)
    with pytest.raises(PhysicsBlowupError):
        twin.context("tcp", "ring")


class _Shifted:
    """A model of the scene: the ring lying 6 mm off in x and, once held, 8 mm beside the TCP; the goal pin 2 mm up after a second."""

    def position(self, name: str, time_s: float, p_world: np.ndarray, held: bool, p_world_tcp: np.ndarray) -> np.ndarray | None:
        if name == "ring":
            return p_world_tcp + (0.008, 0.0, 0.0) if held else p_world + (0.006, 0.0, 0.0)
        if name == "goal" and time_s >= 1.0:
            return p_world + (0.0, 0.0, 0.002)
        return None


def test_the_context_reports_objects_where_a_model_has_them(twin: DigitalTwin, scene: Scene) -> None:
    twin.reset(model=_Shifted())
    ring = twin.objects.pose("ring").copy()
    context = twin.context("tcp", "ring")
    np.testing.assert_allclose(context.T_world_tar[:3, 3], ring[:3, 3] + (0.006, 0.0, 0.0), atol=1e-12)
    assert twin.objects.pose("ring")[0, 3] == ring[0, 3]  # the physics is not moved
    goal = twin.objects.pose("goal")
    assert twin.context("tcp", "goal").T_world_tar == pytest.approx(goal)  # before t = 1 s
    # the ring as a reference too, and a held one where the model says
    ScriptedOperator(twin).grasp("ring", PickPlaceScript())
    assert twin.objects.semantic("ring_grasped", "ring") and twin.time >= 1.0
    context = twin.context("ring", "goal")
    np.testing.assert_allclose(context.T_world_ref[:3, 3], twin.state.T_world_tcp[:3, 3] + (0.008, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(context.T_world_tar[:3, 3], goal[:3, 3] + (0.0, 0.0, 0.002), atol=1e-12)
    twin.reset()
    assert twin.context("tcp", "ring").T_world_tar == pytest.approx(twin.objects.pose("ring"))  # no model after a plain reset
