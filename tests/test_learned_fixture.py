"""A learned path file as a path fixture: its stiffness profile in the law, an SCT naming it, a trial with it, bad input."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from twinscope.app.devices.guard import OutputGuard
from twinscope.app.operator.teleop import load_teleop
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialSpec, run_and_store
from twinscope.fixtures import (
    DeviceSample,
    FixturePipeline,
    LorentzianScale,
    PathParams,
    PipelineConfig,
    SineCurve,
    SplineCurve,
    path_force,
)
from twinscope.fixtures.learned import LearnedPath, StiffnessRule
from twinscope.scope.parametrize import FixtureFactory, workspace_limit
from twinscope.scope.sct import SctError, fixture_parameters, load_benchmark, load_sct, sct_folder, with_fixture_overrides
from twinscope.twin.device import load_device
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene

STIFF, SOFT = 3000.0, 600.0  # [N/m] in the first and the second half of the waypoints
GUIDE = 'anchor = "scene_path"\ntd_af = 0.002\nstiffness = 3000.0\n'  # follow_path.toml's path_guide, as shipped
SPLINE_STATE = "transition_with_spline"  # follow_path's state with the path fixture on


def _learned(scene: Scene, *, scene_name: str = "dlr") -> LearnedPath:
    """The scene's [path_fixture] waypoints, stiff in the first half, soft in the second."""
    points = scene.path_fixture.points
    half = len(points) // 2
    stiffness = tuple(STIFF if i < half else SOFT for i in range(len(points)))
    return LearnedPath(
        task="follow_path",
        scene=scene_name,
        method="dtw+gmr",
        demonstrations=6,
        synthetic=True,
        sources=("constructed in tests/test_learned_fixture.py",),
        points=points,
        spread=tuple(0.001 if k == STIFF else 0.001 * math.sqrt(STIFF / SOFT) for k in stiffness),
        stiffness=stiffness,
        rule=StiffnessRule(k_max=STIFF, k_min=SOFT, spread_floor=0.001),
    )


def _sct_set(tmp_path: Path, scene: Scene, guide: str = 'anchor = "learned_path"\nlearned_path = "learned.toml"\ntd_af = 0.002\n') -> Path:
    """A copy of the dlr SCT set whose follow_path.path_guide is `guide` (default: the learned path beside it, no stiffness)."""
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    _learned(scene).write(folder / "learned.toml")
    follow = folder / "follow_path.toml"
    text = follow.read_text()
    assert GUIDE in text, "test out of date: follow_path.toml's path_guide changed"
    follow.write_text(text.replace(GUIDE, guide))
    return folder


def _independent_spline(points: tuple) -> tuple[CubicSpline, np.ndarray]:
    """The natural cubic spline through the waypoints, s by chord length (as SplineCurve says), built here with scipy."""
    p = np.asarray(points)
    chords = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(chords)]) / chords.sum()
    return CubicSpline(s, p, bc_type="natural"), s


# ------------------------------------------------------------------ the law
def test_a_profiled_path_fixture_pulls_with_the_stiffness_of_the_part_of_the_path_it_is_at(scene: Scene) -> None:
    """At points along the path, offset across it: the force of the spring-damper of that s's stiffness (and damping)."""
    learned = _learned(scene)
    spline, breaks = _independent_spline(learned.points)
    factors = np.array(learned.stiffness) / STIFF
    half_distance, td, damping, axial = 0.01, 0.002, 3.0, 0.5
    params = PathParams(
        curve=SplineCurve(waypoints=learned.points),
        td_af=td,
        stiffness=STIFF,
        damping=damping,
        axial_scale=axial,
        s_f=LorentzianScale(half_distance=half_distance),
        stiffness_profile=tuple(zip(breaks.tolist(), factors.tolist(), strict=True)),
    )
    rng = np.random.default_rng(23)
    ratios = {}
    for s in (0.05, 0.2, 0.35, 0.45, 0.5, 0.55, 0.65, 0.8, 0.95):
        c, tangent = spline(s), spline(s, 1)
        t = tangent / np.linalg.norm(tangent)
        across = np.cross(t, rng.normal(size=3))
        n_out = across / np.linalg.norm(across)  # a direction at right angles to the path
        rho = rng.uniform(0.004, 0.012)
        T = np.eye(4)
        T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * [1.0, 1.0, 1.0]
        if np.linalg.det(T[:3, :3]) < 0:
            T[:3, 2] *= -1.0
        T[:3, 3] = c + rho * n_out
        v = rng.uniform(-0.05, 0.05, 3)
        k = np.interp(s, breaks, factors)  # the profile: linear in s between the waypoints
        n = -n_out  # toward the path
        x = rho - td
        ramp = min(x / params.damping_ramp, 1.0)
        f = k / (1.0 + rho**2 / half_distance**2) * (STIFF * x - damping * ramp * (v @ n)) * n
        w = T[:3, 2]
        expected = f - (1.0 - axial) * (f @ w) * w
        np.testing.assert_allclose(path_force(T, v, s, params), expected, rtol=1e-9, atol=1e-9)
        ratios[s] = k
    assert ratios[0.2] == 1.0 and ratios[0.8] == SOFT / STIFF  # the two halves: 3000 and 600 N/m
    assert SOFT / STIFF < ratios[0.5] < 1.0  # in between, linear from the last stiff waypoint to the first soft one


# Today's law (commit 604e36c, before profiles) at these poses: (curve, position, rotation about world y [rad], v, s, force).
# The dlr scene's [path_fixture] spline and its sine path; stiffness 3000 N/m, damping 2 N s/m, td 2 mm, axial scale 0.5.
BEFORE_PROFILES = [
    (
        "spline",
        [0.3413947198524684, -0.387960558190364, 0.20060331503984946],
        0.12509546660466697,
        [-0.019983371508877457, 0.03735534453962619, -0.04947346954344253],
        0.08573283988999635,
        [-3.349230223492712, -9.200397399730324, 3.186817743741319],
    ),
    (
        "spline",
        [0.359606627680438, -0.39352516193406667, 0.19757088446037752],
        -0.33978796614215545,
        [0.0014888820271370257, -0.003379397467471089, 0.041716777319285234],
        0.3318035684662792,
        [-3.5688211664286706, 5.88149643931439, 4.148389730689397],
    ),
    (
        "spline",
        [0.36790681127664354, -0.3815117977971864, 0.2102807636768279],
        -0.2993932760130048,
        [-0.03455389189385602, -0.023240069543621455, 0.03803321539808287],
        0.5214325998735646,
        [-5.182215325886558, 4.0240631124945985, -4.7939286157895005],
    ),
    (
        "spline",
        [0.3908320514490276, -0.3597680904839075, 0.20643986708816975],
        0.3163381038190757,
        [0.010505625382985127, 0.013799658078833224, 0.017645024381278823],
        0.9182054868416238,
        [-2.376628938401417, -7.852182849787269, -0.7475583299124213],
    ),
    (
        "sine",
        [0.3324267213036651, -0.39283964503480356, 0.21019543581341527],
        0.17176516261128494,
        [-0.03683841841916943, 0.0345074320874553, 0.04449481711449796],
        0.06712950822769831,
        [-1.1834735224723838, -1.1708063600564786, -1.2440942091054303],
    ),
    (
        "sine",
        [0.3577836834690255, -0.3877378368125802, 0.20475461295648362],
        0.376218808109271,
        [0.02513249198549279, -0.047480312919823964, -0.012781472743479606],
        0.5028609945866649,
        [0.14743362150458555, -0.47036667881804883, 1.3496006055038043],
    ),
    (
        "sine",
        [0.3879147102769188, -0.3860922606937575, 0.21164764005756406],
        -0.3489377219231845,
        [0.031052683031724523, -0.03632359484574185, -0.008109634908681482],
        0.9708168689176595,
        [-0.7884859656038253, 0.046276762354024815, -2.930213894886044],
    ),
]


@pytest.mark.parametrize("profile", [(), ((0.0, 1.0),), ((0.0, 1.0), (0.4, 1.0), (1.0, 1.0))])
def test_a_uniform_profile_gives_the_force_of_before_profiles_bit_for_bit(scene: Scene, profile: tuple) -> None:
    curves = {"spline": SplineCurve(waypoints=scene.path_fixture.points), "sine": SineCurve.from_scene(scene.path)}
    for name, position, angle, v, s, force in BEFORE_PROFILES:
        params = PathParams(curve=curves[name], td_af=0.002, stiffness=3000.0, damping=2.0, axial_scale=0.5, stiffness_profile=profile)
        T = np.eye(4)
        T[:3, :3] = [[math.cos(angle), 0, math.sin(angle)], [0, 1, 0], [-math.sin(angle), 0, math.cos(angle)]]
        T[:3, 3] = position
        assert path_force(T, np.array(v), s, params).tolist() == force


@pytest.mark.parametrize(
    ("profile", "message"),
    [
        (((0.0, 0.5), (1.0, 0.2)), r"has factors \[0.5, 0.2\]; it must be \(s, factor\) pairs"),
        (((0.0, 1.0), (1.0, 1.5)), r"has factors \[1.0, 1.5\]"),
        (((0.5, 1.0), (0.5, 0.2)), r"has s \[0.5, 0.5\]; it must be \(s, factor\) pairs, s strictly increasing in \[0, 1\]"),
        (((0.0, 1.0), (1.2, 0.2)), r"has s \[0.0, 1.2\]"),
        (((0.0, math.nan),), r"has a value that is not finite"),
        ((1.0, 0.5), r"is \(1.0, 0.5\); it must be"),
    ],
)
def test_a_bad_stiffness_profile_is_one_message(scene: Scene, profile: tuple, message: str) -> None:
    with pytest.raises(Exception, match=r"PathParams.stiffness_profile " + message) as caught:
        PathParams(curve=SineCurve.from_scene(scene.path), td_af=0.002, stiffness_profile=profile)
    assert type(caught.value).__name__ == "FixtureParameterError"


# ------------------------------------------------------------------ through the pipeline and the guard
def test_a_learned_fixture_with_a_stiff_half_renders_within_the_device_limits_through_the_guard(scene: Scene, tmp_path: Path) -> None:
    """Trial-like ticks (the trial's pipeline settings, the safety guard after it): the TCP along the whole path, up to
    15 mm beside it, where the stiff half's spring asks for several times the device's force."""
    benchmark = load_benchmark(2, _sct_set(tmp_path, scene))
    params = FixtureFactory(scene, benchmark).path(benchmark.sct("follow_path").fixtures["path_guide"])
    robot = RobotTwin(scene)
    device = load_device("sigma7")
    teleop = load_teleop("dlr")
    dt = robot.settings.dt
    config = PipelineConfig(dt=dt, R_device_world=teleop.R_world_device.T, force_scale=teleop.motion_scaling)
    pipeline = FixturePipeline(robot, workspace_limit(scene), config)
    pipeline.set_fixtures([params])
    guard = OutputGuard(device, dt)
    spline, breaks = _independent_spline(scene.path_fixture.points)
    T_tcp = robot.frame_pose("tcp")
    frames = {name: robot.frame_pose(name) for name in pipeline.required_frames}
    computed = {"stiff": 0.0, "soft": 0.0}
    rendered, saturated = 0.0, 0
    ticks = 4000  # 4 s along the path, about 2 cm/s
    for i in range(ticks):
        s = i / (ticks - 1)
        beside = 0.015 * math.sin(2.0 * math.pi * 6.0 * s)  # in and out across the path, 6 times
        tangent = spline(s, 1)
        across = np.array([-tangent[1], tangent[0], 0.0]) / math.hypot(tangent[0], tangent[1])
        T = T_tcp.copy()
        T[:3, 3] = spline(s) + beside * across
        frames["tcp"] = T
        handle = T[:3, 3] / teleop.motion_scaling
        out = pipeline.tick(frames, 0.1, DeviceSample(position=handle, rotation=np.eye(3), gripper_angle=0.1))
        wrench, grip = guard.apply(out.wrench_device, out.gripper_force_device, 0.0)
        assert np.linalg.norm(wrench[:3]) <= device.translation.force_limit * (1 + 1e-9)
        assert np.linalg.norm(wrench[3:]) <= device.rotation.torque_limit * (1 + 1e-9)
        assert abs(grip) <= device.grip.force_limit
        rendered, saturated = max(rendered, float(np.linalg.norm(wrench[:3]))), saturated + out.saturated
        part = "stiff" if s < breaks[len(breaks) // 2 - 1] else ("soft" if s > breaks[len(breaks) // 2] else None)
        if part is not None:
            computed[part] = max(computed[part], float(np.linalg.norm(out.wrench_tcp[:3])))
    assert computed["stiff"] > 2.0 * device.translation.force_limit  # the limits had work to do
    assert computed["soft"] < 0.3 * computed["stiff"]  # 600 against 3000 N/m, the same offsets
    assert saturated > 0 and rendered > 0.99 * device.translation.force_limit  # held at the limit, not beyond


# ------------------------------------------------------------------ an SCT naming it
def test_an_sct_naming_a_learned_path_loads_with_its_peak_as_the_stiffness_that_overrides_scale(scene: Scene, tmp_path: Path) -> None:
    folder = _sct_set(tmp_path, scene)
    benchmark = load_benchmark(2, folder)
    guide = benchmark.sct("follow_path").fixtures["path_guide"]
    assert guide.anchor == "learned_path" and guide.learned is not None
    assert guide.learned.source == (folder / "learned.toml").resolve()
    assert guide.parameters["stiffness"] == STIFF  # the file's largest, the SCT giving none
    assert fixture_parameters(folder, 2)["follow_path.path_guide.stiffness"].value == STIFF
    params = FixtureFactory(scene, benchmark).path(guide)
    _, breaks = _independent_spline(scene.path_fixture.points)
    half = len(breaks) // 2
    expected = [(s, 1.0 if i < half else SOFT / STIFF) for i, s in enumerate(breaks)]
    np.testing.assert_allclose(params.stiffness_profile, expected, rtol=0, atol=1e-15)
    assert params.stiffness == STIFF and isinstance(params.curve, SplineCurve)
    np.testing.assert_allclose(params.curve.waypoints, scene.path_fixture.points, atol=1e-15)
    # An override of the stiffness sets the peak: the whole profile scales, 1500 N/m in the stiff half, 300 in the soft one.
    tuned = with_fixture_overrides(benchmark, {"follow_path.path_guide.stiffness": 1500.0})
    softer = FixtureFactory(scene, tuned).path(tuned.sct("follow_path").fixtures["path_guide"])
    assert softer.stiffness == 1500.0 and softer.stiffness_profile == params.stiffness_profile
    T = np.eye(4)
    for s, k in ((0.1, 1500.0), (0.9, 300.0)):
        c, t, _ = softer.curve.evaluate(s)
        T[:3, 3] = np.array(c) + 0.006 * np.cross(np.array(t) / np.linalg.norm(t), (0.0, 0.0, 1.0))  # 6 mm beside, level
        force = np.linalg.norm(path_force(T, np.zeros(3), s, softer))
        assert force == pytest.approx(k * (0.006 - 0.002) * 1.0, rel=1e-9)  # z along the world z: across the path, no axial cut
    # An SCT that gives the stiffness sets the peak itself.
    given = _sct_set(
        tmp_path / "given", scene, 'anchor = "learned_path"\nlearned_path = "learned.toml"\ntd_af = 0.002\nstiffness = 2000.0\n'
    )
    assert load_benchmark(2, given).sct("follow_path").fixtures["path_guide"].parameters["stiffness"] == 2000.0


def test_a_short_trial_with_a_learned_path_runs_and_the_fixture_acts(scene: Scene, tmp_path: Path) -> None:
    """Benchmark 2, seed 0, 18 s: the ring is carried onto the path from about 15 s (the stiff half's start)."""
    spec = TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, sct=str(_sct_set(tmp_path, scene)), time_limit_s=18.0)
    with TrialStore.open(tmp_path / "store") as store:
        session = store.create_session("learned", "simulated")
        summary = run_and_store(store, session, None, spec)
        series = store.series(summary["trial_id"], ["sct_state", "computed_wrench"])
    assert summary["outcome"] == "timeout" and summary["max_rendered_force_N"] <= 12.0 + 1e-9
    assert SPLINE_STATE in [state for state, _ in summary["states"]]
    on = series["sct_state"] == SPLINE_STATE
    assert on.sum() > 250  # over a second with the path fixture on
    force = np.linalg.norm(series["computed_wrench"][on, :3], axis=1)
    assert force.max() > 1.0  # only the pad guard and the path fixture act there, the TCP above the pad: the path pulls


# ------------------------------------------------------------------ bad input: one message each
LEARNED = 'anchor = "learned_path"\nlearned_path = "learned.toml"\ntd_af = 0.002\n'


@pytest.mark.parametrize(
    ("guide", "message"),
    [
        (
            'anchor = "learned_path"\ntd_af = 0.002\n',
            r"follow_path.toml: \[fixtures.path_guide.learned_path\] is missing; anchor 'learned_path' needs it: "
            r"a shipped learned path's name or a file's path relative to this file",
        ),
        (
            'anchor = "scene_path"\nlearned_path = "learned.toml"\ntd_af = 0.002\n',
            r"follow_path.toml: \[fixtures.path_guide.learned_path\] is given, but the anchor is 'scene_path'; "
            r"only anchor 'learned_path' takes it",
        ),
        (
            'anchor = "learned_path"\nlearned_path = "paths/missing.toml"\ntd_af = 0.002\n',
            r"follow_path.toml: \[fixtures.path_guide.learned_path\] names 'paths/missing.toml', but .*missing.toml does not exist",
        ),
    ],
)
def test_a_bad_learned_path_key_is_one_message(scene: Scene, tmp_path: Path, guide: str, message: str) -> None:
    with pytest.raises(SctError, match=message):
        load_benchmark(2, _sct_set(tmp_path, scene, guide))


def test_a_path_learned_for_another_task_is_one_message(scene: Scene, tmp_path: Path) -> None:
    folder = _sct_set(tmp_path, scene)
    follow = folder / "follow_path.toml"
    follow.write_text(follow.read_text().replace('skill = "follow_path"', 'skill = "pick"', 1))
    with pytest.raises(
        SctError,
        match=r"follow_path.toml: \[fixtures.path_guide.learned_path\] names learned.toml, a path learned for task 'follow_path', "
        r"but the fixture acts in state 'transition_with_spline', of skill 'pick'",
    ):
        load_sct(follow)


def test_a_path_learned_in_another_scene_is_one_message_when_the_trial_is_set_up(scene: Scene, tmp_path: Path) -> None:
    other = tmp_path / "other_pad.toml"
    shutil.copy(scene.source, other)
    folder = _sct_set(tmp_path, scene)
    _learned(scene, scene_name=str(other)).write(folder / "learned.toml")
    benchmark = load_benchmark(2, folder)  # the file itself is fine
    message = (
        rf"follow_path.toml: \[fixtures.path_guide.learned_path\]: learned.toml is a path learned in scene '{other}', "
        r"but the trial's scene is 'dlr'"
    )
    with pytest.raises(SctError, match=message):
        FixtureFactory(scene, benchmark)
    with pytest.raises(SctError, match=message):
        TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, sct=str(folder))
    # Learned in that scene, it runs there.
    TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, scene=str(other), sct=str(folder))
