"""SCOPE on the real digital twin: the ODT issue's scripted motion, states in order, fixtures per state;
the calibrated pick fixture as the factory poses it."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tests.test_scope_engine import BENCHMARK_TWO_STATES
from twinscope.app.analysis.paper_metrics import skill_of_state
from twinscope.app.bench.odt import ScriptedOperator, opening_direction, pick_and_place
from twinscope.app.bench.scope import ScriptedScopeRun, scripted_scope_run
from twinscope.fixtures import (
    AttractiveParams,
    FixturePipeline,
    LorentzianScale,
    PathParams,
    SineCurve,
    SplineCurve,
    TableScale,
    attractive_wrench,
)
from twinscope.scope.engine import ContextView, ScopeEngine
from twinscope.scope.parametrize import FixtureFactory, tube_point, workspace_limit
from twinscope.scope.sct import FixtureSpec, Sct, load_benchmark
from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.errors import AssetError, ParameterError
from twinscope.twin.scene import Scene, SplinePath, homogeneous, load_scene, rpy_to_matrix

KIND_CLASS = {"attractive": "AttractiveParams", "repulsive": "RepulsiveParams", "path": "PathParams", "gripper_wall": "GripperWallParams"}


@pytest.fixture(scope="module")
def run_two(scene: Scene) -> ScriptedScopeRun:
    return scripted_scope_run(scene, benchmark=2)


def test_benchmark_two_visits_every_state_once_in_order(run_two: ScriptedScopeRun) -> None:
    assert [state for state, _ in run_two.visited] == BENCHMARK_TWO_STATES
    assert run_two.reentries == 0
    assert run_two.placed and run_two.done
    times = [t for _, t in run_two.visited]
    assert times == sorted(times)


def test_each_state_activates_the_fixtures_its_file_names(run_two: ScriptedScopeRun) -> None:
    benchmark = load_benchmark(2)
    # one parametrisation per visit, and one more at the hand-over into follow_path's ring_grasped
    assert len(run_two.fixtures_by_state) == len(run_two.visited) + 1
    for sct_name, state, kinds, built in run_two.fixtures_by_state:
        sct = benchmark.sct(sct_name)
        kept = ("attractive",) if (sct_name, state) == ("follow_path", "ring_grasped") else ()  # pick's ring attractor, handed over
        assert kinds == kept + tuple(sct.fixtures[name].kind for name in sct.states[state])
        assert built == tuple(KIND_CLASS[k] for k in kinds)
    by_state = {state: built for _, state, _, built in run_two.fixtures_by_state}
    assert "PathParams" in by_state["transition_with_spline"]
    assert "AttractiveParams" in by_state["x_y_perfectly_over_ring"]
    pick_down = [built for sct, state, _, built in run_two.fixtures_by_state if (sct, state) == ("pick", "ring_grasped")]
    assert pick_down and "AttractiveParams" in pick_down[0]  # guided until the jaws hold the ring
    assert by_state["ring_grasped"] == ("AttractiveParams", "RepulsiveParams")  # the transport's: pick's attractor kept on
    assert "AttractiveParams" not in by_state["transition_with_spline"]
    assert by_state["placed"] == ("RepulsiveParams", "AttractiveParams")  # the pin attractor stays on after the release


def test_benchmark_one_carries_without_the_path_fixture(scene: Scene) -> None:
    run = scripted_scope_run(scene, benchmark=1)
    states = [state for state, _ in run.visited]
    assert states[:6] == BENCHMARK_TWO_STATES[:6]
    assert "transition_with_spline" not in states
    assert states[-1] == "placed" and run.done
    # The skills come in order; within place the ring, carried along the sine path, passes over
    # the pin and away again before the operator centres it: that back and forth is real.
    skills = [skill_of_state()[s] for s in states]
    assert skills == sorted(skills, key=["pick", "follow_path", "place"].index)
    assert all("PathParams" not in built for _, _, _, built in run.fixtures_by_state)


def test_a_drop_on_the_path_leads_back_to_pick(scene: Scene) -> None:
    twin = DigitalTwin(scene)
    engine = ScopeEngine(load_benchmark(2), twin, objects=twin.scene.roles.objects())
    outcome = pick_and_place(twin, open_at=0.5, on_tick=lambda: engine.tick(twin.time))
    assert outcome.dropped
    states = [state for state, _ in engine.visited()]
    assert "transition_with_spline" in states
    after = states[states.index("transition_with_spline") + 1 :]
    assert after and after[0] == "init_state"  # back to pick's start: a regrasp is needed
    assert engine.sct.name == "pick"


def test_the_ring_attractor_guides_an_approach_with_closed_jaws_as_with_open_ones(scene: Scene) -> None:
    """A trainee coming to the ring with the jaws almost closed (others in the study did, 0.015-0.04 rad) gets
    close_to_ring and its attractor when an open-jaw approach does."""
    entries = {}
    for gripper in (0.2, 0.03):
        twin = DigitalTwin(scene)
        pipeline = FixturePipeline(twin.robot, workspace_limit(scene))
        factory = FixtureFactory(scene)
        guided: list[float] = []

        def parametrize(
            sct: Sct,
            state: str,
            specs: tuple[FixtureSpec, ...],
            context: ContextView,
            kept: tuple[str, ...],
            twin: DigitalTwin = twin,
            pipeline: FixturePipeline = pipeline,
            factory: FixtureFactory = factory,
            guided: list[float] = guided,
        ) -> None:
            pipeline.set_fixtures(factory.build(sct, specs, context, twin.state.T_world_tcp, kept))
            if any(isinstance(p, AttractiveParams) for p in pipeline.fixtures):
                guided.append(twin.time)

        engine = ScopeEngine(load_benchmark(1), twin, objects=scene.roles.objects(), parametrize=parametrize)
        operator = ScriptedOperator(twin, on_tick=lambda engine=engine, twin=twin: engine.tick(twin.time))
        operator.grip(gripper, 0.2)
        ring = twin.objects.pose("ring")[:3, 3]
        above = ring + scene.rings[0].major_radius * opening_direction(scene) + (0.0, 0.0, 0.015)  # over the tube
        operator.move(above, 0.02)
        operator.wait(0.3)
        assert twin.state.gripper_angle == pytest.approx(gripper, abs=1e-3)
        visits = dict(engine.visited())
        assert "close_to_ring" in visits and guided and guided[0] == pytest.approx(visits["close_to_ring"], abs=1e-9)
        entries[gripper] = visits["close_to_ring"]
    assert entries[0.03] == pytest.approx(entries[0.2], abs=0.01)


def test_a_kept_fixture_is_the_one_built_before_and_the_others_are_built_anew(scene: Scene) -> None:
    benchmark = load_benchmark(1)
    pick, carry = benchmark.sct("pick"), benchmark.sct("carry")
    ring = scene.ring("ring")
    T_world_tcp = homogeneous(rpy_to_matrix((math.pi, 0.0, 0.0)), np.add(ring.center, (0.0, 0.0, 0.01)))
    context = SimpleNamespace(T_world_ref=T_world_tcp, T_world_tar=homogeneous(np.eye(3), ring.center))
    factory = FixtureFactory(scene, benchmark)
    names = pick.states["ring_grasped"]
    before = dict(zip(names, factory.build(pick, tuple(pick.fixtures[n] for n in names), context, T_world_tcp), strict=True))  # type: ignore[arg-type]
    moved = SimpleNamespace(T_world_ref=T_world_tcp, T_world_tar=homogeneous(np.eye(3), np.add(ring.center, (0.05, 0.0, 0.0))))
    specs = (pick.fixtures["ring_attractor"], *(carry.fixtures[n] for n in carry.states["ring_grasped"]))
    after = factory.build(carry, specs, moved, T_world_tcp, ("ring_attractor",))  # type: ignore[arg-type]
    assert after[0] is before["ring_attractor"]  # where it was built, not where the new context would put it
    assert isinstance(after[1], type(before["pad_guard"])) and len(after) == 2


def _ring_and_tcp(scene: Scene, tcp_yaw: float, tcp_tilt: float) -> tuple[np.ndarray, np.ndarray]:
    """The scene's ring turned about its axis, and a TCP 25 mm above and beside it, jaws down but tilted."""
    ring = scene.ring("ring")
    T_world_ring = homogeneous(rpy_to_matrix((0.0, 0.0, 0.7)), ring.center)
    T_world_tcp = homogeneous(rpy_to_matrix((math.pi + tcp_tilt, 0.0, tcp_yaw)), np.add(ring.center, (0.006, -0.004, 0.025)))
    return T_world_ring, T_world_tcp


def _pick_fixture(scene: Scene, T_world_ring: np.ndarray, T_world_tcp: np.ndarray) -> AttractiveParams:
    """The attractive fixture of pick's close_to_ring as the factory builds it on entering the state."""
    pick = load_benchmark(1).sct("pick")
    context = SimpleNamespace(T_world_ref=T_world_tcp, T_world_tar=T_world_ring)
    specs = tuple(pick.fixtures[name] for name in pick.states["close_to_ring"] if pick.fixtures[name].kind == "attractive")
    (af,) = FixtureFactory(scene).build(pick, specs, context, T_world_tcp)  # type: ignore[arg-type]
    assert isinstance(af, AttractiveParams)
    return af


@pytest.mark.parametrize(("tcp_yaw", "tcp_tilt"), [(0.0, 0.0), (-2.0, 0.2), (2.5, -0.3)])
def test_target_tube_is_the_grasp_point_on_the_tube_along_the_tcp_x_axis(scene: Scene, tcp_yaw: float, tcp_tilt: float) -> None:
    ring = scene.ring("ring")
    T_world_ring, T_world_tcp = _ring_and_tcp(scene, tcp_yaw, tcp_tilt)
    point = tube_point(T_world_ring, ring.major_radius, T_world_tcp)
    centre = T_world_ring[:3, 3]
    assert point[2] == pytest.approx(centre[2], abs=1e-12)  # on the tube's centre circle: the ring lies flat
    assert np.linalg.norm(point - centre) == pytest.approx(ring.major_radius, abs=1e-12)
    x = T_world_tcp[:3, 0].copy()
    x[2] = 0.0
    np.testing.assert_allclose((centre - point) / ring.major_radius, x / np.linalg.norm(x), atol=1e-12)  # centre on the jaws' +x side
    af = _pick_fixture(scene, T_world_ring, T_world_tcp)
    np.testing.assert_allclose(af.T_world_af[:3, 3], point + (0.0, 0.0, 0.020), atol=1e-12)  # 20 mm above the grasp point
    np.testing.assert_allclose(af.T_world_af[:3, 2], (0.0, 0.0, -1.0), atol=1e-12)  # a vertical axis


def test_the_pick_fixture_pulls_horizontally_toward_the_grasp_axis(scene: Scene) -> None:
    ring = scene.ring("ring")
    T_world_ring, T_world_entry = _ring_and_tcp(scene, -2.0, 0.2)
    af = _pick_fixture(scene, T_world_ring, T_world_entry)
    axis = tube_point(T_world_ring, ring.major_radius, T_world_entry)[:2]
    rng = np.random.default_rng(5)
    for _ in range(50):
        T = T_world_entry.copy()
        T[:3, 3] = (*(axis + rng.uniform(-0.012, 0.012, 2)), af.T_world_af[2, 3] + rng.uniform(-0.02, 0.02))
        f = attractive_wrench(T, np.zeros(6), af)[:3]
        radial = axis - T[:2, 3]
        if np.linalg.norm(radial) <= af.td_af:
            assert np.array_equal(f, np.zeros(3))
            continue
        assert f[2] == pytest.approx(0.0, abs=1e-9)  # horizontal
        np.testing.assert_allclose(f[:2] / np.linalg.norm(f[:2]), radial / np.linalg.norm(radial), atol=1e-9)  # toward the axis


def test_the_pick_fixture_falls_off_by_its_table(scene: Scene) -> None:
    T_world_ring, T_world_tcp = _ring_and_tcp(scene, 0.3, 0.0)
    af = _pick_fixture(scene, T_world_ring, T_world_tcp)
    table = load_benchmark(1).sct("pick").fixtures["ring_attractor"].s_f
    assert table is not None and af.s_f == table
    origin, rho = af.T_world_af[:3, 3], 0.005  # the POI 5 mm off the axis, moved along it
    distances = np.array(table.distances)
    expected = np.array(table.scales)
    middles = 0.5 * (distances[1:] + distances[:-1])
    for d, scale in (*zip(distances, expected, strict=True), *zip(middles, 0.5 * (expected[1:] + expected[:-1]), strict=True)):
        if d < rho:
            continue
        T = T_world_tcp.copy()
        T[:3, 3] = origin + (rho, 0.0, -math.sqrt(d * d - rho * rho))
        f = np.linalg.norm(attractive_wrench(T, np.zeros(6), af)[:3])
        assert f == pytest.approx(2400.0 * (rho - 0.001) * scale, rel=1e-9, abs=1e-12)


def test_an_attractive_fixture_without_a_table_keeps_the_default_scale(scene: Scene) -> None:
    pick = load_benchmark(1).sct("pick")
    spec = dataclasses.replace(pick.fixtures["ring_attractor"], s_f=None)
    T_world_ring, T_world_tcp = _ring_and_tcp(scene, 0.0, 0.0)
    context = SimpleNamespace(T_world_ref=T_world_tcp, T_world_tar=T_world_ring)
    (af,) = FixtureFactory(scene).build(pick, (spec,), context, T_world_tcp)  # type: ignore[arg-type]
    assert isinstance(af, AttractiveParams) and af.s_f == LorentzianScale()


def _scene_text(scene: Scene, tmp_path: Path, old: str, new: str) -> Path:
    text = scene.source.read_text()
    assert old in text
    path = tmp_path / "variant.toml"
    path.write_text(text.replace(old, new))
    return path


def _path_fixture(factory: FixtureFactory) -> PathParams:
    sct = load_benchmark(2).sct("follow_path")
    (built,) = [p for p in factory.build(sct, (sct.fixtures["path_guide"],), SimpleNamespace(), np.eye(4)) if isinstance(p, PathParams)]
    return built


def test_the_path_fixture_follows_the_scene_s_path_fixture_curve_with_the_sct_s_law(scene: Scene, tmp_path: Path) -> None:
    pf = _path_fixture(FixtureFactory(scene))
    assert scene.path_fixture is not None and isinstance(pf.curve, SplineCurve)
    assert pf.curve.waypoints == scene.path_fixture.points
    assert (pf.stiffness, pf.axial_scale, pf.td_af, pf.damping) == (3000.0, 0.5, 0.002, 2.0)
    assert isinstance(pf.s_f, TableScale) and pf.s_f(0.05) == 1.0  # no fall-off
    # without a [path_fixture] the fixture pulls toward the drawn path
    text = scene.source.read_text()
    table = text[text.index("\n# The curve the path fixture pulls toward") : text.index("\n# How the frames of the recorded trials")]
    drawn = load_scene(_scene_text(scene, tmp_path, table, ""))
    assert drawn.path_fixture is None
    curve = _path_fixture(FixtureFactory(drawn)).curve
    assert isinstance(curve, SineCurve) and curve == SineCurve.from_scene(scene.path)


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('kind = "spline"', 'kind = "polyline"', "\\[path_fixture.kind\\] is 'polyline'; valid choices are: sine, spline"),
        ("    [0.338261, -0.394462, 0.2050],", "    [0.333900, -0.391420, 0.2050],", "\\[path_fixture.points\\] repeats waypoint 0"),
        ("    [0.338261, -0.394462, 0.2050],", "    [0.338261, -0.394462],", "\\[path_fixture.points\\] must be a list of at least two"),
        (
            "    [0.338261, -0.394462, 0.2050],",
            "    [0.338261, nan, 0.2050],",
            "\\[path_fixture.points\\] must be a list .* got .*, \\[0.338261, nan, 0.205\\]",
        ),
    ],
)
def test_a_broken_path_fixture_table_is_one_clear_error(scene: Scene, tmp_path: Path, old: str, new: str, message: str) -> None:
    with pytest.raises(AssetError, match=message):
        load_scene(_scene_text(scene, tmp_path, old, new))


def test_a_path_fixture_curve_longer_than_the_kernel_holds_fails_when_the_trial_is_set_up(scene: Scene, tmp_path: Path) -> None:
    points = "\n".join(f"    [{0.33 + 0.001 * k:.3f}, -0.38, 0.205]," for k in range(65))
    text = scene.source.read_text()
    start = text.index("points = [\n", text.index("[path_fixture]"))
    end = text.index("]\n", text.index("\n]", start)) + 2
    path = tmp_path / "long.toml"
    path.write_text(text[:start] + "points = [\n" + points + "\n]\n" + text[end:])
    with pytest.raises(
        AssetError, match=r"long.toml: \[path_fixture.points\] SplineCurve waypoints: 65 is more than the fixture kernel holds \(64"
    ):
        FixtureFactory(load_scene(path), load_benchmark(2))


def test_a_spline_path_built_in_code_is_checked_too() -> None:
    with pytest.raises(ParameterError, match=r"SplinePath\.points must be 3 finite numbers"):
        SplinePath(kind="spline", points=((0.33, -0.38, 0.205), (0.34, math.inf, 0.205)))
