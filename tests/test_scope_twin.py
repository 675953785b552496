"""SCOPE on the real digital twin: the ODT issue's scripted motion, states in order, fixtures per state."""

from __future__ import annotations

import pytest

from tests.test_scope_engine import BENCHMARK_TWO_STATES
from twinscope.app.bench_odt import pick_and_place
from twinscope.app.bench_scope import SCENE_OBJECTS, ScriptedScopeRun, scripted_scope_run
from twinscope.app.paper_metrics import skill_of_state
from twinscope.scope.engine import ScopeEngine
from twinscope.scope.sct import load_benchmark
from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.scene import Scene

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
        assert kinds == tuple(sct.fixtures[name].kind for name in sct.states[state])
        assert built == tuple(KIND_CLASS[k] for k in kinds)
    by_state = {state: built for _, state, _, built in run_two.fixtures_by_state}
    assert "PathParams" in by_state["transition_with_spline"]
    assert "AttractiveParams" in by_state["x_y_perfectly_over_ring"]
    pick_down = [built for sct, state, _, built in run_two.fixtures_by_state if (sct, state) == ("pick", "ring_grasped")]
    assert pick_down and "AttractiveParams" in pick_down[0]  # guided until the jaws hold the ring
    assert "AttractiveParams" not in by_state["ring_grasped"]  # the transport's ring_grasped: the last one seen
    assert by_state["placed"] == ()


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
    engine = ScopeEngine(load_benchmark(2), twin, objects=SCENE_OBJECTS)
    outcome = pick_and_place(twin, open_at=0.5, on_tick=lambda: engine.tick(twin.time))
    assert outcome.dropped
    states = [state for state, _ in engine.visited()]
    assert "transition_with_spline" in states
    after = states[states.index("transition_with_spline") + 1 :]
    assert after and after[0] == "init_state"  # back to pick's start: a regrasp is needed
    assert engine.sct.name == "pick"
