"""The object-centric twin: small-object physics, grasping through contact, wrenches, semantic states."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.bench.odt import (
    PickPlaceScript,
    ScriptedOperator,
    opening_direction,
    pick_and_place,
    resting,
    ring_start_offsets,
    single_jaw_press,
)
from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.errors import AssetError, InvalidCommandError, TwinscopeError, UnknownNameError
from twinscope.twin.odt import (
    INSTRUMENT,
    SEMANTIC_STATES,
    ObjectTwin,
    OdtEventKind,
    OdtSettings,
    PhysicsBlowupError,
    SceneOverlapError,
    torus_inertia,
)
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous, load_scene, rpy_to_matrix

G = 9.81


def _scene_variant(tmp_path: Path, scene: Scene, old: str, new: str) -> Scene:
    """The dlr scene file with one text replacement, written next to a copy of its robot description."""
    text = scene.source.read_text()
    assert old in text
    (tmp_path / "robots").mkdir(exist_ok=True)
    (tmp_path / "robots" / "mirosurge.urdf").write_text(scene.robot.urdf_path.read_text())
    (tmp_path / "scenes").mkdir(exist_ok=True)
    path = tmp_path / "scenes" / "variant.toml"
    path.write_text(text.replace(old, new))
    return load_scene(path)


def _grasp_and_lift(twin: DigitalTwin, lift: float = 0.02) -> ScriptedOperator:
    """The scripted grasp of the tube, then a lift [m]."""
    operator = ScriptedOperator(twin)
    operator.grasp("ring", PickPlaceScript(lift_height=lift))
    return operator


# ---------------------------------------------------------------------------------- small objects
def test_ring_resting_on_the_pad_stays_put_at_its_true_height(scene: Scene) -> None:
    drift, height_error = resting(scene, duration=2.0)
    assert drift < 1e-4
    assert abs(height_error) < 2e-4


def test_resting_ring_is_carried_by_the_pad_with_its_weight(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    for _ in range(200):
        odt.step()
    ring = scene.rings[0]
    on_ring = odt.wrench("ring", "pad")
    assert on_ring[:3] == pytest.approx([0.0, 0.0, ring.mass * G], abs=1e-6)
    assert np.abs(on_ring[3:]).max() < 1e-7  # support centred under the centre of mass
    on_pad = odt.wrench("pad", "ring")
    assert on_pad[:3] == pytest.approx(-on_ring[:3], abs=1e-9)
    assert odt.semantic("ring_on_pad", "ring") is True
    assert odt.semantic("ring_grasped", "ring") is False
    assert odt.semantic("ring_on_pin", "ring") is None
    assert odt.semantic("ring_dropped", "ring") is False


def test_friction_in_the_wrench_opposes_a_push_the_ring_resists(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    ring = scene.rings[0]
    push = np.array([0.3, -0.2, 0.0]) * 1e-3  # [N], below static friction 0.4 x 0.5 x m g = 0.8 mN
    for _ in range(300):
        odt.apply_external_force(ring.name, push)
        odt.step()
    on_ring = odt.wrench(ring.name, "pad")
    assert on_ring[:2] == pytest.approx(-push[:2], abs=2e-5)
    assert odt.wrench("pad", ring.name)[:3] == pytest.approx(-on_ring[:3], abs=1e-9)
    assert np.linalg.norm(odt.velocity(ring.name)[:3]) < 1e-4


def test_ring_start_offsets_are_seeded_and_bounded(scene: Scene) -> None:
    runs = ring_start_offsets(scene, runs=50, seed=5)
    again = ring_start_offsets(scene, runs=50, seed=5)
    center = np.array(scene.rings[0].center)
    for poses, same in zip(runs, again, strict=True):
        T = poses["ring"]
        assert np.array_equal(T, same["ring"])
        assert np.linalg.norm(T[:3, 3] - center) <= 1e-3 and T[2, 3] == center[2]
        assert abs(math.atan2(T[1, 0], T[0, 0])) <= math.radians(3.0) and T[2, 2] == 1.0
    assert not np.array_equal(runs[0]["ring"], ring_start_offsets(scene, runs=1, seed=6)[0]["ring"])


def test_ring_mass_and_inertia_are_the_tori(scene: Scene) -> None:
    ring = scene.rings[0]
    assert ring.mass == pytest.approx(1150.0 * 2 * math.pi**2 * 0.008 * 0.0015**2)
    lateral, _, axial = torus_inertia(ring.mass, ring.major_radius, ring.tube_radius)
    assert axial == pytest.approx(ring.mass * (0.008**2 + 0.75 * 0.0015**2))
    assert lateral == pytest.approx(ring.mass * (0.5 * 0.008**2 + 0.625 * 0.0015**2))


def test_jaws_sit_where_the_robot_twin_has_them(scene: Scene) -> None:
    robot, odt = RobotTwin(scene), ObjectTwin(scene)
    for angle in (0.002, 0.1, 0.21):
        state = robot.reset(scene.start.T_world_tcp, angle)
        odt.place_instrument(state.T_world_tcp, angle)
        for link, T in odt.jaw_poses().items():
            assert pytest.approx(robot.frame_pose(link), abs=1e-7) == T
        assert odt.pose(INSTRUMENT) == pytest.approx(state.T_world_tcp, abs=1e-9)
        assert odt.jaw_opening == pytest.approx(angle)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_thin_jaw_faces_are_where_the_robot_description_puts_them(scene: Scene, side: float) -> None:
    """PyBullet's default 1 mm margin would move one face of a 1.5 mm jaw by 0.25 mm."""
    odt = ObjectTwin(scene)
    pin = scene.pin("goal")
    angle = 0.002
    T = scene.start.T_world_tcp.copy()
    x_tcp = T[:3, 0]
    # closed jaws 5 mm above the pad; the outer face of one jaw leans out by 22 mm x sin(angle / 2)
    T[:3, 3] = np.array(pin.base) + np.array([0.0, 0.0, 0.010])
    face = 0.0015 * math.cos(0.5 * angle) + 0.022 * math.sin(0.5 * angle)
    gap = 0.0005
    T[:3, 3] -= side * (face + pin.radius + gap) * x_tcp
    odt.place_instrument(T, angle)
    # GJK between a flat face and a cylinder converges to a few 10 um; the margin error would be 250 um
    assert odt.clearance(INSTRUMENT, pin.name) == pytest.approx(gap, abs=5e-5)


# ---------------------------------------------------------------------------------- grasping
def test_one_jaw_pressing_on_the_ring_is_no_grasp(scene: Scene) -> None:
    twin = DigitalTwin(scene)
    pressing, other, grasped = single_jaw_press(twin)
    assert pressing >= twin.objects.settings.grasp_force  # a real press, harder than a grasp needs
    assert other < twin.objects.settings.touch_force
    assert not grasped
    assert not any(e.kind is OdtEventKind.GRASP for e in twin.events)


def test_grasp_comes_from_contact_of_both_jaws_and_the_held_ring_weighs_on_the_tcp(scene: Scene) -> None:
    twin = DigitalTwin(scene)
    operator = _grasp_and_lift(twin)
    grasps = [e for e in twin.events if e.kind is OdtEventKind.GRASP]
    assert len(grasps) == 1
    odt = twin.objects
    assert odt.semantic("ring_grasped", "ring") is True
    assert min(odt.jaw_forces("ring")) >= odt.settings.grasp_force
    assert odt.pose("ring")[2, 3] > scene.pad.top_z + 0.015  # lifted with the jaws
    operator.wait(0.2)
    ring = scene.rings[0]
    w = odt.wrench(INSTRUMENT, "ring")  # what the ring exerts on the instrument, about the TCP
    weight = np.array([0.0, 0.0, -ring.mass * G])
    lever = odt.pose("ring")[:3, 3] - twin.state.T_world_tcp[:3, 3]
    assert w[:3] == pytest.approx(weight, abs=2e-5)
    assert w[3:] == pytest.approx(np.cross(lever, weight), abs=2e-7)
    assert odt.wrench("ring", INSTRUMENT)[:3] == pytest.approx(-weight, abs=2e-5)
    context = twin.context("tcp", "ring")
    assert context.force == pytest.approx(ring.mass * G, rel=0.01)


def _press_the_held_ring_onto_the_pin_top(twin: DigitalTwin, scene: Scene) -> ScriptedOperator:
    """Grasp and lift the ring, carry it with its tube over the goal pin and press it 4 mm past touching the pin's top."""
    operator = _grasp_and_lift(twin, lift=0.025)
    ring, pin = scene.rings[0], scene.pin("goal")
    offset = operator.T[:3, 3] - twin.objects.pose(ring.name)[:3, 3]
    along_tube = np.cross([0.0, 0.0, 1.0], opening_direction(scene))
    over = np.array(pin.base) - ring.major_radius * along_tube + offset  # the pin under the tube
    over[2] = operator.T[2, 3]
    operator.move(over, 0.04)
    push = over.copy()
    push[2] = pin.base[2] + pin.height + ring.tube_radius + offset[2] - 0.004
    operator.move(push, 0.02)
    return operator


def test_a_ring_pushed_onto_a_pin_top_turns_in_the_jaws_stays_grasped_and_falls_beside_it_when_let_go(scene: Scene) -> None:
    twin = DigitalTwin(scene)
    operator = _press_the_held_ring_onto_the_pin_top(twin, scene)
    ring, odt = scene.rings[0], twin.objects
    assert odt.semantic("ring_grasped", ring.name) is True
    assert not any(e.kind is OdtEventKind.HOLD_BROKEN for e in twin.events)
    tilt = math.degrees(math.acos(odt.pose(ring.name)[2, 2]))
    assert tilt > 3.0  # the pin's top turned the ring in the jaws
    fastest = 0.0
    operator.grip(twin.robot.gripper_range[1], 0.2)
    for _ in range(500):
        operator.tick(operator.T[:3, 3], operator.gripper)
        fastest = max(fastest, float(np.linalg.norm(odt.velocity(ring.name)[:3])))
    assert odt.semantic("ring_dropped", ring.name) is True
    assert odt.semantic("ring_on_pin", ring.name) is None
    assert fastest < 1.0  # it falls off the jaws and the pin's top; nothing flings it


def test_a_held_ring_pressed_onto_the_pad_stays_held_and_slides_up_the_jaws(scene: Scene) -> None:
    """VP3 held the ring 0.6-1.5 s at or below its grasp height near the pin, the carried ring 2.8-5.8 mm
    into the pad by the logged TCP, and placed it every time: pressed down so, the grip holds."""
    twin = DigitalTwin(scene)
    operator = _grasp_and_lift(twin, lift=0.01)
    odt, ring = twin.objects, scene.rings[0]
    grasp_z = operator.T[2, 3] - 0.01
    lying = scene.pad.top_z + ring.tube_radius
    for depth in (0.003, 0.006):
        press = operator.T[:3, 3].copy()
        press[2] = grasp_z - depth
        operator.move(press, 0.01)
        operator.wait(1.5)
        assert odt.semantic("ring_grasped", ring.name) is True
        assert not any(e.kind is OdtEventKind.HOLD_BROKEN for e in twin.events)
        assert lying - 1e-3 < odt.pose(ring.name)[2, 3] < lying + 2e-4  # on the pad (a little into it), not up the jaws
    operator.move(operator.T[:3, 3] + (0.0, 0.0, 0.02), 0.02)
    assert odt.semantic("ring_grasped", ring.name) is True
    assert odt.pose(ring.name)[2, 3] > lying + 0.01  # lifted with the jaws, held higher in them


def test_a_held_ring_pressed_onto_a_pin_top_stays_held_while_pressed(scene: Scene) -> None:
    """The tube on the pin's top, pressed 4 mm past touching and held there 1.5 s (VP3 held the ring 2.2-4.9 s at
    the pin before letting go)."""
    twin = DigitalTwin(scene)
    operator = _press_the_held_ring_onto_the_pin_top(twin, scene)
    ring, pin, odt = scene.rings[0], scene.pin("goal"), twin.objects
    operator.wait(1.5)
    assert odt.semantic("ring_grasped", ring.name) is True
    assert not any(e.kind is OdtEventKind.HOLD_BROKEN for e in twin.events)
    assert odt.pose(ring.name)[2, 3] < pin.base[2] + pin.height + ring.tube_radius + 1e-3  # on the pin's top, not up the jaws


@pytest.mark.parametrize(("share", "held"), [(0.5, True), (2.0, False)])
def test_a_pull_beyond_the_grip_s_friction_slides_the_ring_out_of_the_jaws(scene: Scene, share: float, held: bool) -> None:
    """The grip's friction: mu (ring on jaw, the engine multiplies the two) times the squeeze of both jaws at their
    drives' torque (the URDF effort) on the TCP's lever arm. A pull toward the jaws' tips of half of it holds, of twice
    it the ring slides out and falls."""
    twin = DigitalTwin(scene)
    operator = _grasp_and_lift(twin, lift=0.02)
    odt, ring = twin.objects, scene.rings[0]
    instrument = odt.instrument
    squeeze = sum(jaw.grip_torque for jaw in instrument.jaws) / float(np.linalg.norm(instrument.T_clevis_tcp[:3, 3]))
    friction = ring.friction * scene.instrument.jaw_friction * squeeze  # about 1.6 N
    out = twin.state.T_world_tcp[:3, 2]  # along the jaws, toward their tips
    for _ in range(300):  # pulled for 0.3 s, or until it is out
        if not odt.semantic("ring_grasped", ring.name):
            break
        odt.apply_external_force(ring.name, share * friction * out)
        operator.tick(operator.T[:3, 3], operator.gripper)
    assert odt.semantic("ring_grasped", ring.name) is held
    broken = [e for e in twin.events if e.kind is OdtEventKind.HOLD_BROKEN]
    if held:
        assert not broken
    else:
        assert len(broken) == 1 and "slid out of the jaws" in broken[0].detail
        operator.wait(0.5)
        assert odt.semantic("ring_dropped", ring.name) is True


@pytest.mark.parametrize("run", [0, 7, 13])
def test_scripted_pick_along_the_path_and_place_on_the_goal_pin(scene: Scene, run: int) -> None:
    poses = ring_start_offsets(scene, runs=20, seed=20240603)[run]
    twin = DigitalTwin(scene, T_world_rings=poses)
    outcome = pick_and_place(twin)
    assert outcome.grasped_on_path, outcome.events
    assert outcome.placed_on == "goal", outcome.events
    assert not outcome.dropped
    assert abs(outcome.height_error) < 2e-4  # resting on the pad at the pin's base
    assert outcome.speed < 1e-3
    assert outcome.placed_at_goal
    kinds = [e.kind for e in twin.events]
    assert kinds == [OdtEventKind.GRASP, OdtEventKind.RELEASE]
    assert "on pin 'goal'" in twin.events[-1].detail


def test_opening_the_jaws_mid_path_drops_the_ring(scene: Scene) -> None:
    twin = DigitalTwin(scene)
    outcome = pick_and_place(twin, open_at=0.5)
    assert outcome.dropped
    assert outcome.placed_on is None
    assert twin.semantic("ring_on_pad", "ring") is True
    assert twin.semantic("ring_grasped", "ring") is False
    release = [e for e in twin.events if e.kind is OdtEventKind.RELEASE]
    assert len(release) == 1 and "away from the pins" in release[0].detail


def test_a_ring_pushed_off_the_pad_lands_on_the_table_under_it(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    ring = scene.rings[0]
    for _ in range(250):  # 2 mN toward -x, 2.5 times the sliding friction: off the pad's edge
        odt.apply_external_force("ring", np.array([-2e-3, 0.0, 0.0]))
        odt.step()
    for _ in range(1500):
        odt.step()
    assert odt.valid
    x, _, z = odt.pose("ring")[:3, 3]
    assert x < scene.pad.center[0] - 0.5 * scene.pad.size[0]  # beside the pad
    table_top = scene.pad.top_z - scene.pad.size[2]
    assert z == pytest.approx(table_top + ring.tube_radius, abs=2e-4)  # lying flat on the table
    assert odt.semantic("ring_on_pad", "ring") is False
    assert np.linalg.norm(odt.velocity("ring")[:3]) < 1e-3


def test_on_the_pad_the_physics_is_the_same_with_or_without_the_table(scene: Scene) -> None:
    # A jaw pressing the tube's flank is knife-edge (the ring may squeeze out): a table in the
    # physics from the start would change its outcome although it carries nothing.
    runs = []
    for variant in (scene, dataclasses.replace(scene, table=None)):
        twin = DigitalTwin(variant)
        runs.append((single_jaw_press(twin), twin.objects.pose("ring").tolist()))
    assert runs[0] == runs[1]


def test_a_table_smaller_than_the_pad_is_an_asset_error(tmp_path: Path, scene: Scene) -> None:
    with pytest.raises(AssetError, match=r"\[table.size\] .* is smaller than the pad"):
        _scene_variant(tmp_path, scene, "size = [1.2, 0.8, 0.04]", "size = [0.1, 0.8, 0.04]")


def test_closed_jaws_lowered_onto_the_pad_touch_it_and_feel_its_push(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    T = scene.start.T_world_tcp.copy()
    T[:3, 3] = (0.37, -0.40, scene.pad.top_z + 0.003)  # away from ring and pins; jaw tips 2 mm above the pad
    odt.place_instrument(T, 0.002)
    assert odt.semantic("instrument_touching_pad", INSTRUMENT) is False
    pushes = []
    for _ in range(250):  # down at 10 mm/s, 0.5 mm into the pad at the end
        T[2, 3] -= 1e-5
        odt.drive_jaws(T, 0.002)
        odt.step()
        pushes.append(odt.wrench(INSTRUMENT, "pad")[2])
    assert odt.semantic("instrument_touching_pad", INSTRUMENT) is True
    assert odt.semantic("instrument_touching_pin", INSTRUMENT) is None
    assert max(pushes[:150]) == 0.0  # no force before the tips reach the pad, 2 mm down
    assert min(pushes[-40:]) > 0.0  # then the pad pushes the jaws up


def test_the_pad_gives_under_the_jaws_like_silicone(scene: Scene) -> None:
    """Pressed 0.2 and 0.5 mm into the pad, the jaws feel a push that grows with the depth, a few newtons,
    not the tens of newtons of a rigid pad that stops them within a step."""
    odt = ObjectTwin(scene)
    T = scene.start.T_world_tcp.copy()
    T[:3, 3] = (0.37, -0.40, scene.pad.top_z + 0.003)  # jaw tips 2 mm above the pad, away from ring and pins
    odt.place_instrument(T, 0.002)
    pushes = []
    for _ in range(250):  # down at 10 mm/s: the tips reach the pad after 2 mm, then 0.5 mm into it
        T[2, 3] -= 1e-5
        odt.drive_jaws(T, 0.002)
        odt.step()
        pushes.append(odt.wrench(INSTRUMENT, "pad")[2])
    shallow, deep = pushes[219], pushes[249]
    assert 0.0 < shallow < deep < 20.0
    assert deep / shallow > 1.5


def test_open_jaws_pressed_onto_the_pad_across_the_tube_stay_open_and_leave_the_ring_on_the_pad(scene: Scene) -> None:
    """Novice seed 0's descent (benchmark one, assistance off): jaws open and tilted 13 deg, the TCP on
    the tube's centre line, lowered at 5 mm/s to 0.2 mm below it, so that the tips press into the pad.

    A rigid pad pushed the jaws, which follow the robot, back with the solver's penetration correction
    (35 N here): on the tilted tips that closed them to 0.12 rad onto the tube, and the squeezed ring
    climbed the jaws by 24 mm at up to 0.5 m/s. The silicone pad gives: a few N, the jaws stay open.
    """
    c, s = math.cos(0.0481), math.sin(0.0481)
    T_ring = homogeneous(np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]), (0.334174, -0.38126, scene.rings[0].center[2]))
    R = np.array([[-0.605451, -0.772599, 0.191102], [-0.762473, 0.631906, 0.139035], [-0.228177, -0.061531, -0.971673]])
    u, _, vt = np.linalg.svd(R)
    bottom = T_ring[2, 3] - 2e-4
    T = homogeneous(u @ vt, (0.337344, -0.374647, bottom + 0.005))
    odt = ObjectTwin(scene, T_world_rings={"ring": T_ring})
    odt.place_instrument(T, 0.21)
    rest = odt.pose("ring")[2, 3]
    opening, rise, fastest, push = odt.jaw_opening, 0.0, 0.0, 0.0
    for _ in range(2500):  # 1 s down, 1.5 s pressed
        T[2, 3] = max(bottom, T[2, 3] - 5e-6)
        odt.drive_jaws(T, 0.21)
        odt.step()
        opening = min(opening, odt.jaw_opening)
        rise = max(rise, odt.pose("ring")[2, 3] - rest)
        fastest = max(fastest, float(np.linalg.norm(odt.velocity("ring")[:3])))
        push = max(push, odt.wrench(INSTRUMENT, "pad")[2])
    assert odt.semantic("instrument_touching_pad", INSTRUMENT) is True
    assert 0.5 < push < 5.0  # the tips are in the pad and it pushes back like silicone, not with tens of N
    assert opening > 0.2  # commanded 0.21
    assert rise < 1e-4 and fastest < 0.02  # the ring stays lying on the pad
    assert odt.semantic("ring_on_pad", "ring") is True


def test_a_pad_with_a_contact_stiffness_but_no_damping_is_an_asset_error(tmp_path: Path, scene: Scene) -> None:
    stiffness = f"contact_stiffness = {scene.pad.contact_stiffness}\n"
    damping = f"contact_damping = {scene.pad.contact_damping}\n"
    with pytest.raises(AssetError, match=r"\[pad\] needs both contact_stiffness and contact_damping"):
        _scene_variant(tmp_path, scene, damping, "")
    rigid = _scene_variant(tmp_path, scene, stiffness + damping, "")
    assert rigid.pad.contact_stiffness is None and rigid.pad.contact_damping is None
    with pytest.raises(AssetError, match=r"\[pad.contact_damping\] must be a finite number > 0.0 N s/m, got 0.0"):
        _scene_variant(tmp_path, scene, damping, "contact_damping = 0.0\n")


# ---------------------------------------------------------------------------------- determinism
def _drop(scene: Scene, seed: int, others: list[ObjectTwin] | None = None) -> np.ndarray:
    """A ring let fall from a seeded pose 5 mm above the pad; poses every 10 ms for 0.6 s."""
    rng = np.random.default_rng(seed)
    ring = scene.rings[0]
    T = homogeneous(rpy_to_matrix(tuple(rng.uniform(-0.3, 0.3, 3))), np.array(ring.center) + [0.0, 0.0, 0.005])
    odt = ObjectTwin(scene, T_world_rings={ring.name: T})
    trace = []
    for k in range(600):
        odt.step()
        for other in others or []:
            other.step()
        if k % 10 == 0:
            trace.append(odt.pose(ring.name))
    return np.array(trace)


def test_same_seed_same_result_and_twins_in_one_process_do_not_interfere(scene: Scene) -> None:
    first = _drop(scene, seed=3)
    assert first[-1][2, 3] == pytest.approx(scene.pad.top_z + scene.rings[0].tube_radius, abs=3e-4)  # it fell and landed
    assert np.array_equal(first, _drop(scene, seed=3))
    busy = [ObjectTwin(scene), ObjectTwin(scene)]
    assert np.array_equal(first, _drop(scene, seed=3, others=busy))
    assert not np.array_equal(first, _drop(scene, seed=4))


# ---------------------------------------------------------------------------------- bad input
def test_unknown_names_list_the_valid_ones(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    with pytest.raises(UnknownNameError, match="ring_on_pad, ring_grasped"):
        odt.semantic("ring_held", "ring")
    with pytest.raises(UnknownNameError, match="valid rings are: ring"):
        odt.semantic("ring_on_pad", "torus")
    with pytest.raises(UnknownNameError, match="instrument"):
        odt.semantic("instrument_touching_pad", "ring")
    with pytest.raises(UnknownNameError, match="instrument, pad, goal, left, right, ring"):
        odt.wrench(INSTRUMENT, "cube")
    with pytest.raises(UnknownNameError):
        odt.pose("cube")
    assert set(SEMANTIC_STATES) >= {"ring_on_pad", "ring_grasped", "ring_on_pin", "ring_dropped", "instrument_touching_pad"}


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_commands_and_poses_are_refused(scene: Scene, bad: float) -> None:
    odt = ObjectTwin(scene)
    T = scene.start.T_world_tcp.copy()
    T[0, 3] = bad
    with pytest.raises(InvalidCommandError, match="instrument"):
        odt.drive_jaws(T, 0.1)
    with pytest.raises(InvalidCommandError, match="instrument"):
        odt.drive_jaws(scene.start.T_world_tcp, bad)
    ring = homogeneous(np.eye(3), scene.rings[0].center)
    ring[2, 3] = bad
    with pytest.raises(InvalidCommandError, match="ring 'ring'"):
        ObjectTwin(scene, T_world_rings={"ring": ring})
    with pytest.raises(InvalidCommandError, match="ring 'ring'"):
        odt.apply_external_force("ring", np.array([0.0, bad, 0.0]))


def test_ring_pose_that_is_no_rigid_transform_is_refused(scene: Scene) -> None:
    T = homogeneous(2.0 * np.eye(3), scene.rings[0].center)
    with pytest.raises(InvalidCommandError, match="not a rotation"):
        ObjectTwin(scene, T_world_rings={"ring": T})
    with pytest.raises(UnknownNameError):
        ObjectTwin(scene, T_world_rings={"torus": homogeneous(np.eye(3), scene.rings[0].center)})


# A scene file's layout is checked when it loads (tests/test_scene_checks.py); the object twin still
# refuses start poses of rings given at run time (a replay's) that overlap or leave the pad.
def test_ring_sunk_into_the_pad_is_an_overlap(scene: Scene) -> None:
    sunk = homogeneous(np.eye(3), (0.3339, -0.3808, 0.1788))
    with pytest.raises(SceneOverlapError, match=r"ring 'ring' intersects pad 'pad' by 1\.00 mm"):
        ObjectTwin(scene, T_world_rings={"ring": sunk})


def test_ring_spawned_inside_a_pin_is_an_overlap(scene: Scene) -> None:
    # the tube's centre line on the goal pin's axis: the pin pierces the tube
    inside = homogeneous(np.eye(3), (0.3929, -0.3857, 0.1798))
    with pytest.raises(SceneOverlapError, match="ring 'ring' intersects pin 'goal'"):
        ObjectTwin(scene, T_world_rings={"ring": inside})


def test_ring_around_a_pin_is_no_overlap_and_is_on_that_pin(scene: Scene) -> None:
    pin = scene.pin("left")
    T = homogeneous(np.eye(3), (pin.base[0], pin.base[1], scene.rings[0].center[2]))
    odt = ObjectTwin(scene, T_world_rings={"ring": T})
    assert odt.semantic("ring_on_pin", "ring") == "left"


def test_a_ring_off_the_pad_is_refused(scene: Scene) -> None:
    off = homogeneous(np.eye(3), (0.5339, -0.3808, 0.1798))
    with pytest.raises(SceneOverlapError, match=r"ring 'ring' .* is not above the pad"):
        ObjectTwin(scene, T_world_rings={"ring": off})


def test_negative_jaw_friction_in_the_scene_is_an_asset_error(tmp_path: Path, scene: Scene) -> None:
    with pytest.raises(AssetError, match=r"\[instrument.jaw_friction\] must be"):
        _scene_variant(tmp_path, scene, "jaw_friction = 1.0", "jaw_friction = -1.0")


@pytest.mark.parametrize(
    "settings",
    [dict(ring_segments=24), dict(dt=0.0), dict(grasp_force=1e-4), dict(max_speed=float("nan")), dict(grasp_ticks=0)],
)
def test_settings_are_validated(settings: dict[str, float]) -> None:
    with pytest.raises(TwinscopeError, match="OdtSettings"):
        OdtSettings(**settings)  # type: ignore[arg-type]


def test_physics_blow_up_is_an_event_and_invalidates_the_twin(scene: Scene) -> None:
    odt = ObjectTwin(scene)
    odt.step()
    odt.apply_external_force("ring", np.array([10.0, 0.0, 0.0]))  # 10 N on 0.4 g: 24 m/s in one step
    odt.step()
    assert not odt.valid
    assert odt.events[-1].kind is OdtEventKind.BLOWUP and "ring 'ring' moves at" in odt.events[-1].detail
    with pytest.raises(PhysicsBlowupError, match="invalid since"):
        odt.pose("ring")
    with pytest.raises(PhysicsBlowupError):
        odt.semantic("ring_on_pad", "ring")
    with pytest.raises(PhysicsBlowupError):
        odt.step()


def test_pick_place_script_is_validated() -> None:
    with pytest.raises(TwinscopeError, match="path_speed"):
        PickPlaceScript(path_speed=0.0)
