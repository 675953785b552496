"""Per-session estimates on made-up carries: the two-anchor height correction, the session's pin, the flags."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinscope.app.analysis.physical_events import JawClose, TrialEvents
from twinscope.app.analysis.session_estimate import estimate_trial, force_axis, height_correction, scope_model, session_path
from twinscope.scope.parametrize import fixture_curve
from twinscope.twin.scene import Scene, rpy_to_matrix

N_BEFORE, N_CARRY, N_AFTER = 200, 800, 100  # records: at rest before the grasp, carried, after the release
DT = 0.01  # [s]


def _events(
    scene: Scene, name: str, grasp_xy: tuple[float, float], carry_xy: tuple[float, float], *, z_grasp: float, z_release: float
) -> TrialEvents:
    """A trial whose jaws close at grasp_xy (z_grasp), lift 30 mm, move by carry_xy and reopen at z_release.

    The jaws point down with our closing axis along world +x, so the ring's centre lies one major
    radius in +x of the TCP at the grasp, and the carry is a pure translation.
    """
    R_world_tcp = rpy_to_matrix((math.pi, 0.0, 0.0))  # jaws down, closing along +x
    R_world_logtcp = R_world_tcp @ rpy_to_matrix((0.0, 0.0, scene.logs.tcp_yaw)).T
    s = np.linspace(0.0, 1.0, N_CARRY)
    carry = np.column_stack(
        [grasp_xy[0] + carry_xy[0] * s, grasp_xy[1] + carry_xy[1] * s, z_grasp + (z_release - z_grasp) * s + 0.03 * np.sin(np.pi * s)]
    )
    positions = np.vstack([np.tile([*grasp_xy, z_grasp], (N_BEFORE, 1)), carry, np.tile(carry[-1] + [0.0, 0.0, 0.02], (N_AFTER, 1))])
    n = positions.shape[0]
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = R_world_logtcp
    poses[:, :3, 3] = positions
    grasp, release = N_BEFORE, N_BEFORE + N_CARRY - 1
    return TrialEvents(
        name=name, participant="VP0", benchmark=1, t=np.arange(n) * DT, poses=poses, gripper=np.full(n, 0.2), cut_short=(),
        closes=(JawClose(start=grasp, end=release),), i_grasp=grasp, i_release=release, grasp_problem=None, release_problem=None,
    )  # fmt: skip


def _grasp_height(scene: Scene) -> float:
    return scene.pad.top_z + scene.ring(scene.roles.steps[0].ring).tube_radius + 0.0005  # the TCP 0.5 mm above the tube's centre


def test_a_release_below_the_grasp_is_raised_by_what_the_ring_would_sink(scene: Scene) -> None:
    z_grasp = _grasp_height(scene) + 0.003  # the log's heights 3 mm above the twin's
    events = _events(scene, "VP0_with_1", (0.33, -0.38), (0.065, 0.0), z_grasp=z_grasp, z_release=z_grasp - 0.004)
    height = height_correction(events, scene, scene.logs.tcp_yaw)
    assert height.grasp_shift == pytest.approx(-0.003)
    # at the release the rigidly carried ring's centre lies 4 mm below where it lay: raised by those 4 mm
    assert height.release_shift == pytest.approx(-0.003 + 0.004, abs=1e-6)
    # the lift: the first record 10 mm above the grasp; the landing: the ring within 12.5 mm of its last place
    s = np.linspace(0.0, 1.0, N_CARRY)
    rise = 0.03 * np.sin(np.pi * s) - 0.004 * s
    assert height.t_lift == pytest.approx((N_BEFORE + np.flatnonzero(rise >= 0.010)[0]) * DT)
    assert height.t_landing == pytest.approx((N_BEFORE + np.flatnonzero(0.065 * (1.0 - s) <= 0.0125)[0]) * DT)
    t = np.array([0.0, height.t_lift, 0.5 * (height.t_lift + height.t_landing), height.t_landing, 100.0])
    np.testing.assert_allclose(height.at(t), [-0.003, -0.003, -0.001, 0.001, 0.001], atol=1e-9)


def test_a_release_from_above_keeps_the_grasp_shift(scene: Scene) -> None:
    z_grasp = _grasp_height(scene) - 0.002
    events = _events(scene, "VP0_with_1", (0.33, -0.38), (0.065, 0.0), z_grasp=z_grasp, z_release=z_grasp + 0.008)
    height = height_correction(events, scene, scene.logs.tcp_yaw)
    assert height.grasp_shift == pytest.approx(0.002) and height.release_shift == pytest.approx(0.002)


def test_the_session_pin_leaves_the_trial_out_and_the_flags_name_the_outliers(scene: Scene) -> None:
    major = scene.ring(scene.roles.steps[0].ring).major_radius
    z = _grasp_height(scene)
    pin = np.array([0.402, -0.383])  # where this session's pin stood, 2 mm from the scene's
    # each implied pin = the ring's centre at the release = the TCP there + one major radius in +x
    # the last one 8 mm off: no point lies within the clearance (3.5 mm) of it and of the others
    offsets = [(0.0005, 0.0), (-0.0005, 0.0005), (0.0, -0.0005), (0.008, 0.0)]
    session = []
    for k, (dx, dy) in enumerate(offsets):
        release_tcp = pin + (dx, dy) - (major, 0.0)
        grasp_xy = (0.325 + 0.001 * k, -0.38)
        session.append(_events(scene, f"VP0_with_{k + 1}", grasp_xy, tuple(release_tcp - grasp_xy), z_grasp=z, z_release=z + 0.005))
    # where the real pick and place fixtures pulled, the same in each trial
    axes = {e.name: (np.array([0.3259, -0.3810]), np.array([0.4011, -0.3830])) for e in session}
    good = estimate_trial(session[0], session, scene, fixture_axes=axes)
    assert good.model.ring_xy == pytest.approx((0.3259, -0.3810)) and good.model.trials == ("VP0_with_2", "VP0_with_3", "VP0_with_4")
    goal = scene.pin(scene.roles.steps[0].goal_pin).base
    assert good.model.tcp_to_held_ring == pytest.approx((goal[0] - 0.4011, goal[1] + 0.3830))  # the place axis is the pin plus minus that
    assert good.pin.source == "session" and good.pin.trials == ("VP0_with_2", "VP0_with_3", "VP0_with_4")
    assert good.pin.inliers == 2
    assert math.dist(good.pin.xy, pin) < 0.001
    np.testing.assert_allclose(good.shift_xy, np.asarray(scene.pin(scene.roles.steps[0].goal_pin).base[:2]) - good.pin.xy)
    assert good.flags == ()
    outlier = estimate_trial(session[3], session, scene, fixture_axes=axes)
    assert outlier.implied_pin_xy is not None
    off = math.dist(outlier.implied_pin_xy, outlier.pin.xy)
    assert off == pytest.approx(0.008, abs=6e-4)  # from the three others' pin, within 0.5 mm of this session's
    assert outlier.flags == (f"the implied pin is {off * 1e3:.1f} mm from the session's pin (beyond the clearance 3.5 mm)",)
    # the ring where the jaws came down: one major radius from the TCP along the closing axis
    np.testing.assert_allclose(good.ring_xy, (0.325 + major, -0.38), atol=1e-9)
    alone = estimate_trial(session[0], session[:1], scene, fallback_pin_xy=(0.40, -0.38))
    assert alone.pin.source == "scene" and alone.pin.xy == (0.40, -0.38)
    assert "no other trial of the session has a release: the goal pin is the scene's" in alone.flags
    assert alone.model.ring_xy is None and alone.model.tcp_to_held_ring is None
    assert "no other trial of the session logged its pick fixture: SCOPE measures from the ring where the twin has it" in alone.flags
    assert "no other trial of the session logged its place fixture: SCOPE measures from the held ring where the twin has it" in alone.flags


def test_a_close_away_from_the_tube_is_flagged(scene: Scene) -> None:
    z = _grasp_height(scene)
    events = _events(scene, "VP0_with_1", (0.33, -0.38), (0.065, 0.0), z_grasp=z, z_release=z)
    # the open jaws last came down onto the tube 6 mm from where they closed (the TCP slid along the pad)
    poses = events.poses.copy()
    poses[: N_BEFORE - 50, 2, 3] += 0.01
    poses[: N_BEFORE - 40, 0, 3] -= 0.006  # it came down there, then slid 6 mm to the close
    moved = estimate_trial(TrialEvents(**{**events.__dict__, "poses": poses}), [events], scene)
    assert moved.tube_distance == pytest.approx(0.006)
    assert moved.flags[0] == "the TCP at the close is 6.0 mm from the ring's tube (the open jaws reach 3.7 mm)"


def test_a_force_field_s_axis_is_found_from_where_it_pulls() -> None:
    rng = np.random.default_rng(3)
    axis = np.array([0.3301, -0.3812])
    p = axis + rng.uniform(-0.02, 0.02, (300, 2))
    f = (axis - p) * 2400.0 + rng.normal(0.0, 0.05, (300, 2))  # a spring toward the axis, with noise on the reading
    np.testing.assert_allclose(force_axis(p, f), axis, atol=2e-4)
    assert force_axis(p[:10], f[:10]) is None  # too few samples
    assert force_axis(p, np.tile([1.0, 0.0], (300, 1))) is None  # parallel lines meet nowhere


def test_the_scope_model_is_the_other_trials_fixture_axes() -> None:
    pick = {"a": np.array([0.330, -0.381]), "b": np.array([0.331, -0.380]), "c": np.array([0.340, -0.390])}
    place = {"a": np.array([0.401, -0.381]), "b": None, "c": np.array([0.420, -0.380])}
    axes = {name: (pick[name], place[name]) for name in pick} | {"d": (None, None)}
    model = scope_model("c", axes, (0.40, -0.38))
    assert model.ring_xy == pytest.approx((0.3305, -0.3805)) and model.trials == ("a", "b")  # c left out, d has none
    assert model.tcp_to_held_ring == pytest.approx((-0.001, 0.001))  # pin minus a's place axis
    assert model.pin_xy == (0.40, -0.38)
    lone = scope_model("a", {"a": axes["a"]}, (0.40, -0.38))
    assert lone.ring_xy is None and lone.tcp_to_held_ring is None and lone.trials == ()


def test_the_session_s_path_curve_is_the_scene_s_moved_onto_the_other_trials_points(scene: Scene) -> None:
    curve = fixture_curve(scene)
    rng = np.random.default_rng(8)
    shift = np.array([0.0031, -0.0017, 0.0])
    points = {name: curve.points(rng.uniform(0.0, 1.0, 400)) + shift for name in ("one", "two")}
    path = session_path("one", points, curve)
    assert path.source == "session" and path.trials == ("two",)
    np.testing.assert_allclose(path.offset_xy, shift[:2], atol=3e-5)
    assert session_path("one", {"one": points["one"]}, curve).source == "scene"  # the trial's own points are left out
