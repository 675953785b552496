"""SCOPE engine logic on scripted context values (the physics-driven runs are in test_scope_twin.py)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twinscope.scope.engine import ScopeEngine
from twinscope.scope.sct import FixtureSpec, Sct, load_benchmark

BENCHMARK_TWO_STATES = [
    "init_state",
    "start_state",
    "close_to_ring",
    "x_y_perfectly_over_ring",
    "valid_grasp_position",
    "ring_grasped",
    "transition_with_spline",
    "goal_state",
    "enter_place",
    "start_place",
    "close_to_pin_place",
    "over_pin",
    "valid_release_position",
    "placed",
]


@dataclass
class ScriptedContext:
    d: float = 0.05
    dxy: float = 0.05
    dx: float = 0.05
    dy: float = 0.0
    dz: float = -0.03
    gripper: float = 0.21
    force: float = 0.0
    torque: float = 0.0
    squeeze: float = 0.0


@dataclass
class ScriptedTwin:
    """Context values set by the test; records which reference/target pairs were asked for."""

    values: ScriptedContext = field(default_factory=ScriptedContext)
    semantics: dict[str, bool | str | None] = field(default_factory=dict)
    asked: list[tuple[str, str]] = field(default_factory=list)

    def context(self, reference: str, target: str) -> ScriptedContext:
        self.asked.append((reference, target))
        return self.values

    def semantic(self, state: str, obj: str) -> bool | str | None:
        assert obj == "ring"
        return self.semantics.get(state)


def _run(engine: ScopeEngine, twin: ScriptedTwin, t: float, seconds: float, **values: float) -> float:
    for key, value in values.items():
        setattr(twin.values, key, value)
    for _ in range(round(seconds * 1000)):
        t += 0.001
        engine.tick(t)
    return t


def _walk_to_the_path(engine: ScopeEngine, twin: ScriptedTwin) -> float:
    """Approach, grasp and lift onto the path: pick's states, then follow_path's first two."""
    t = _run(engine, twin, 0.0, 0.5)
    t = _run(engine, twin, t, 0.2, d=0.02)
    t = _run(engine, twin, t, 0.2, dxy=0.008, dz=-0.01)
    t = _run(engine, twin, t, 0.2, dz=-0.002)
    twin.semantics["ring_grasped"] = True
    t = _run(engine, twin, t, 0.2, gripper=0.01, squeeze=0.6)
    return _run(engine, twin, t, 0.2, dz=-0.02, dx=0.07)


def _walk_benchmark_two(engine: ScopeEngine, twin: ScriptedTwin) -> float:
    t = _walk_to_the_release(engine, twin)
    twin.semantics.update(ring_grasped=False, ring_on_pin="goal")
    return _run(engine, twin, t, 0.5, gripper=0.2, squeeze=0.0)


def test_benchmark_two_runs_through_every_state_in_order() -> None:
    twin = ScriptedTwin()
    engine = ScopeEngine(load_benchmark(2), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"})
    _walk_benchmark_two(engine, twin)
    assert [state for state, _ in engine.visited()] == BENCHMARK_TWO_STATES
    assert engine.done
    times = [t for _, t in engine.visited()]
    assert times == sorted(times)
    # Each SCT asked the twin about its own reference and target (paper 001, Table 2).
    assert {("tcp", "ring"), ("tcp", "goal"), ("ring", "goal")} <= set(twin.asked)


def test_the_transition_log_says_what_fired() -> None:
    twin = ScriptedTwin()
    engine = ScopeEngine(load_benchmark(2), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"})
    _walk_benchmark_two(engine, twin)
    close = next(c for c in engine.log if c.target == "close_to_ring")
    assert close.source == "start_state" and close.sct == "pick"
    assert close.fired_by == {"d < 0.03": 0.02}
    # The jaws came down to the ring, still open: ring_grasped, as the real SCOPE logged it ...
    down = next(c for c in engine.log if c.target == "ring_grasped")
    assert (down.sct, down.target_sct, down.source) == ("pick", "pick", "valid_grasp_position")
    assert down.fired_by == {"dz > -0.0098": -0.002}
    # ... and the jaws holding the ring hand over to the transport SCT.
    handover = next(c for c in engine.log if c.target_sct == "follow_path")
    assert (handover.sct, handover.source, handover.target) == ("pick", "ring_grasped", "ring_grasped")
    assert handover.fired_by["ring_grasped"] is True


def test_each_state_change_parameterises_its_fixtures() -> None:
    twin = ScriptedTwin()
    seen: list[tuple[str, str, tuple[str, ...]]] = []

    def parametrize(sct: Sct, state: str, fixtures: tuple[FixtureSpec, ...], context: object, kept: tuple[str, ...]) -> None:
        seen.append((sct.name, state, tuple(f.name for f in fixtures if f.name not in kept)))

    engine = ScopeEngine(load_benchmark(2), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"}, parametrize=parametrize)
    _walk_benchmark_two(engine, twin)
    benchmark = load_benchmark(2)
    for sct_name, state, fixtures in seen:
        assert fixtures == benchmark.sct(sct_name).states[state]
    assert ("follow_path", "transition_with_spline", ("pad_guard", "path_guide")) in seen
    assert len(seen) == len(engine.log) + 1  # the start, then every change (a hand-over too)
    # the hand-over from pick's ring_grasped into follow_path's continues one visit
    assert [(sct, state) for sct, state, _ in seen].count(("follow_path", "ring_grasped")) == 1
    assert len(engine.visited()) == len(seen) - 1


def test_noise_around_a_threshold_does_not_make_states_chatter() -> None:
    twin = ScriptedTwin()
    engine = ScopeEngine(load_benchmark(1), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"})
    t = _run(engine, twin, 0.0, 0.5)
    rng = np.random.default_rng(0)
    for k in range(3000):  # 3 s hovering across the close_to_ring threshold: 3 mm sway at 2 Hz plus jitter
        twin.values.d = 0.03 + 0.003 * np.sin(2 * np.pi * 2.0 * k * 1e-3) + rng.normal(0.0, 0.0002)
        t += 0.001
        engine.tick(t)
    states = [s for s, _ in engine.visited()]
    assert states == ["init_state", "start_state", "close_to_ring"]


def test_a_drop_during_transport_leads_back_to_pick() -> None:
    twin = ScriptedTwin()
    engine = ScopeEngine(load_benchmark(2), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"})
    t = _walk_to_the_path(engine, twin)
    assert engine.state == "transition_with_spline"
    twin.semantics.update(ring_grasped=False, ring_dropped=True)
    _run(engine, twin, t, 0.2, gripper=0.21, squeeze=0.0)
    assert (engine.sct.name, engine.state) == ("pick", "init_state")


def _engine(benchmark: int = 2) -> tuple[ScopeEngine, ScriptedTwin]:
    twin = ScriptedTwin()
    return ScopeEngine(load_benchmark(benchmark), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"}), twin


def test_closed_jaws_approach_the_ring_as_open_ones_do() -> None:
    """Other participants came to the ring with the jaws almost closed (0.015-0.04 rad) and the real SCOPE advanced."""
    entries = {}
    for gripper in (0.21, 0.02):
        engine, twin = _engine()
        t = _run(engine, twin, 0.0, 0.5, gripper=gripper)
        t = _run(engine, twin, t, 0.2, d=0.02)
        entries[gripper] = dict(engine.visited()).get("close_to_ring")
    assert entries[0.02] is not None and entries[0.02] == entries[0.21]


def test_straight_down_from_over_the_ring_to_ring_grasped() -> None:
    """The logged x_y_perfectly_over_ring -> ring_grasped edge: down to the ring without valid_grasp_position's centring."""
    engine, twin = _engine()
    t = _run(engine, twin, 0.0, 0.5)
    t = _run(engine, twin, t, 0.2, d=0.02)
    t = _run(engine, twin, t, 0.2, dxy=0.008, dz=-0.04)  # over the ring, more than 30 mm above it
    assert engine.state == "x_y_perfectly_over_ring"
    _run(engine, twin, t, 0.2, dxy=0.0105, dz=-0.005)  # down to it, off centre for valid_grasp_position
    assert [s for s, _ in engine.visited()][-2:] == ["x_y_perfectly_over_ring", "ring_grasped"]


def _walk_to_the_release(engine: ScopeEngine, twin: ScriptedTwin) -> float:
    t = _walk_to_the_path(engine, twin)
    t = _run(engine, twin, t, 0.6, dx=0.004)
    t = _run(engine, twin, t, 0.2, dxy=0.015)
    t = _run(engine, twin, t, 0.2, dxy=0.002, dz=-0.02)
    t = _run(engine, twin, t, 0.2, dz=-0.008)
    assert (engine.sct.name, engine.state) == ("place", "valid_release_position")
    return t


def test_a_ring_let_go_around_the_pin_is_placed_before_it_settles() -> None:
    """Released with the pin through its hole and still falling (not yet on the pin by the physics, not
    grasped, away from the jaws): placed, 0.1 s after the release, not back to pick."""
    engine, twin = _engine()
    t = _walk_to_the_release(engine, twin)
    twin.semantics.update(ring_grasped=False, ring_dropped=True, ring_on_pin=None)
    released = t
    t = _run(engine, twin, t, 0.3, gripper=0.2, squeeze=0.0, dxy=0.003, dz=-0.006)
    assert engine.done and engine.state == "placed"
    assert 0.1 <= engine.visited()[-1][1] - released <= 0.11


def test_a_ring_dropped_against_the_pin_keeps_the_place_and_one_dropped_away_goes_back_to_pick() -> None:
    engine, twin = _engine()
    t = _walk_to_the_release(engine, twin)
    twin.semantics.update(ring_grasped=False, ring_dropped=True, ring_on_pin=None)
    t = _run(engine, twin, t, 2.0, gripper=0.2, squeeze=0.0, dxy=0.008, dz=-0.004)  # leaning on the pin, its hole beside it
    assert engine.sct.name == "place" and not engine.done
    t = _run(engine, twin, t, 0.45, dxy=0.03, dz=-0.0015)  # rolled off, 30 mm away
    assert engine.sct.name == "place"
    _run(engine, twin, t, 0.1)
    assert (engine.sct.name, engine.state) == ("pick", "init_state")


def test_the_hand_over_keeps_pick_s_ring_attractor_as_built_until_the_transport_leaves_ring_grasped() -> None:
    twin = ScriptedTwin()
    kept_in: list[tuple[str, str, tuple[str, ...], tuple[str, ...]]] = []

    def parametrize(sct: Sct, state: str, fixtures: tuple[FixtureSpec, ...], context: object, kept: tuple[str, ...]) -> None:
        kept_in.append((sct.name, state, tuple(f.name for f in fixtures), kept))

    engine = ScopeEngine(load_benchmark(2), twin, objects={"tcp": "tcp", "ring": "ring", "goal_pin": "goal"}, parametrize=parametrize)
    _walk_benchmark_two(engine, twin)
    entered = {(sct, state): (names, kept) for sct, state, names, kept in kept_in}
    names, kept = entered[("follow_path", "ring_grasped")]
    assert kept == ("ring_attractor",) and names == ("ring_attractor", "pad_guard")
    assert all(kept == () for (sct, state), (_, kept) in entered.items() if (sct, state) != ("follow_path", "ring_grasped"))
    assert entered[("follow_path", "transition_with_spline")][0] == ("pad_guard", "path_guide")
