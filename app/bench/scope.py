"""SCOPE benchmark: the ODT benchmark's scripted benchmark-two motion (`pick_and_place`) watched by the SCOPE engine.

Prints the visited states with their entry times, the re-entries (states entered more than once;
the scripted motion never regrasps, so every re-entry is chatter) and the engine's per-tick cost
(context query + state evaluation) on ticks without a transition.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from twinscope.app.bench.odt import pick_and_place
from twinscope.fixtures import FixturePipeline
from twinscope.scope.engine import ContextView, ScopeEngine
from twinscope.scope.parametrize import FixtureFactory, workspace_limit
from twinscope.scope.sct import FixtureSpec, Sct, load_benchmark
from twinscope.twin.digital_twin import DigitalTwin
from twinscope.twin.scene import Scene, load_scene


@dataclass
class ScriptedScopeRun:
    """What SCOPE did along one scripted run."""

    visited: list[tuple[str, float]]
    fixtures_by_state: list[tuple[str, str, tuple[str, ...], tuple[str, ...]]]  # sct, state, spec kinds, pipeline kinds
    tick_ns: np.ndarray  # engine ticks without a transition
    placed: bool
    done: bool
    reentries: int = field(init=False)

    def __post_init__(self) -> None:
        counts = Counter(state for state, _ in self.visited)
        self.reentries = sum(n - 1 for n in counts.values())


def scripted_scope_run(scene: Scene, benchmark: int = 2, T_world_rings: dict[str, np.ndarray] | None = None) -> ScriptedScopeRun:
    twin = DigitalTwin(scene, T_world_rings=T_world_rings)
    pipeline = FixturePipeline(twin.robot, workspace_limit(scene))
    factory = FixtureFactory(scene)
    fixtures_by_state: list[tuple[str, str, tuple[str, ...], tuple[str, ...]]] = []

    def parametrize(sct: Sct, state: str, specs: tuple[FixtureSpec, ...], context: ContextView, kept: tuple[str, ...]) -> None:
        pipeline.set_fixtures(factory.build(sct, specs, context, twin.state.T_world_tcp, kept))
        kinds = tuple(spec.kind for spec in specs)
        built = tuple(type(p).__name__ for p in pipeline.fixtures)
        fixtures_by_state.append((sct.name, state, kinds, built))

    engine = ScopeEngine(load_benchmark(benchmark), twin, objects=scene.roles.objects(), parametrize=parametrize)
    tick_ns: list[int] = []
    clock = time.perf_counter_ns

    def watch() -> None:
        start = clock()
        change = engine.tick(twin.time)
        if change is None:
            tick_ns.append(clock() - start)

    outcome = pick_and_place(twin, on_tick=watch)
    return ScriptedScopeRun(
        visited=engine.visited(),
        fixtures_by_state=fixtures_by_state,
        tick_ns=np.asarray(tick_ns, dtype=float),
        placed=outcome.placed_at_goal,
        done=engine.done,
    )


def run() -> dict[str, object]:
    result = scripted_scope_run(load_scene("dlr"))
    return {
        "states": [[state, round(t, 3)] for state, t in result.visited],
        "reentries": result.reentries,
        "tick_us_p50": float(np.percentile(result.tick_ns, 50) / 1e3),
        "tick_us_p99": float(np.percentile(result.tick_ns, 99) / 1e3),
        "placed": result.placed,
        "goal_reached": result.done,
    }
