"""The SCOPE engine: Algorithm 1 of paper 001 inside the 1 kHz tick.

Each tick the engine asks the digital twin for the context C of the active SCT's reference and
target (getContextInformation, the twin's Algorithm 2), finds the current state (getCurrentState:
the first transition out of the state, or hand-over out of the SCT, whose conditions have held for
its dwell time), and on a change hands the new state's fixtures to a callback (getParameter +
parametrizeVF). Every change is logged with the values that fired it. The engine never moves
anything: it only reads the twin.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from twinscope.scope.sct import (
    Benchmark,
    Condition,
    FixtureSpec,
    Handover,
    QuantityCondition,
    Sct,
    SemanticCondition,
    Transition,
)


class ContextView(Protocol):
    """What a condition can read: target minus reference, world axes [m]; gripper [rad]; wrench
    norms [N, N m]; squeeze, the jaws' grip on the target ring [N]; the poses of reference and target (4x4, world)."""

    @property
    def T_world_ref(self) -> np.ndarray: ...

    @property
    def T_world_tar(self) -> np.ndarray: ...

    @property
    def d(self) -> float: ...

    @property
    def dxy(self) -> float: ...

    @property
    def dx(self) -> float: ...

    @property
    def dy(self) -> float: ...

    @property
    def dz(self) -> float: ...

    @property
    def gripper(self) -> float: ...

    @property
    def force(self) -> float: ...

    @property
    def torque(self) -> float: ...

    @property
    def squeeze(self) -> float: ...


class ContextSource(Protocol):
    """The digital twin as SCOPE sees it."""

    def context(self, reference: str, target: str) -> ContextView: ...

    def semantic(self, state: str, obj: str) -> bool | str | None:
        """A semantic state of an object; `ring_on_pin` returns the pin's name or None."""
        ...


@dataclass(frozen=True, kw_only=True)
class StateChange:
    """One entry of the transition log."""

    time_s: float
    sct: str
    source: str
    target_sct: str
    target: str
    fired_by: dict[str, float | bool | str | None]  # condition text -> the value that satisfied it


# (sct, state, active fixtures, context at the change, names of those among them kept as built from the state before) -> None
ParametrizeCallback = Callable[[Sct, str, tuple[FixtureSpec, ...], ContextView, tuple[str, ...]], None]


def _quantities_first(conditions: tuple[Condition, ...]) -> tuple[Condition, ...]:
    """Cheap comparisons before semantic queries, so a failing distance skips the physics query."""
    return tuple(c for c in conditions if isinstance(c, QuantityCondition)) + tuple(
        c for c in conditions if isinstance(c, SemanticCondition)
    )


class ScopeEngine:
    """Steps through a benchmark's SCT sequence from the twin's context."""

    _sct: Sct  # the active SCT and state, set on entering them
    _state: str
    _kept: tuple[FixtureSpec, ...]  # fixtures a hand-over kept on from the SCT before, while in its target state
    _start_time: float

    def __init__(
        self,
        benchmark: Benchmark,
        twin: ContextSource,
        *,
        objects: dict[str, str],
        parametrize: ParametrizeCallback | None = None,
    ) -> None:
        """objects maps the SCT roles (tcp, ring, goal_pin) to names in the twin (tcp, ring, goal)."""
        self.benchmark = benchmark
        self.twin = twin
        self.objects = dict(objects)
        for role in ("tcp", "ring", "goal_pin"):
            if role not in self.objects:
                raise KeyError(f"objects must name the twin's {role!r}")
        self.parametrize = parametrize
        self._scts = {sct.name: sct for sct in benchmark.sequence}
        self._order = [sct.name for sct in benchmark.sequence]
        # Per SCT and state: the candidates to leave it, transitions first, each with sorted conditions.
        self._candidates: dict[tuple[str, str], list[tuple[Transition | Handover, tuple[Condition, ...]]]] = {}
        for sct in benchmark.sequence:
            for state in sct.states:
                options: list[tuple[Transition | Handover, tuple[Condition, ...]]] = [
                    (t, _quantities_first(t.conditions)) for t in sct.transitions_from(state)
                ]
                options += [(h, _quantities_first(h.conditions)) for h in sct.exits if state in h.from_states]
                self._candidates[(sct.name, state)] = options
        self.log: list[StateChange] = []
        self.reset()

    def reset(self, time_s: float = 0.0) -> None:
        first = self.benchmark.sequence[0]
        self.log.clear()
        self._enter(first, first.start, time_s, None)

    def begin_step(self, objects: dict[str, str], time_s: float) -> StateChange | None:
        """The task's next step: its objects play the roles, and the SCT sequence starts again (logged as a change)."""
        self.objects = {**self.objects, **objects}
        first = self.benchmark.sequence[0]
        return self._enter(first, first.start, time_s, {"task_step": self.objects["ring"]})

    # ------------------------------------------------------------------ queries
    @property
    def sct(self) -> Sct:
        return self._sct

    @property
    def state(self) -> str:
        return self._state

    @property
    def done(self) -> bool:
        """True once the last SCT's goal state is reached (Algorithm 1 returns)."""
        return self._sct.name == self._order[-1] and self._state == self._sct.goal

    @property
    def active_fixtures(self) -> tuple[FixtureSpec, ...]:
        """The state's fixtures, after those a hand-over kept on from the SCT before."""
        return self._kept + tuple(self._sct.fixtures[name] for name in self._sct.states[self._state])

    def visited(self) -> list[tuple[str, float]]:
        """The visited states in order with their entry times [s].

        A hand-over into the next SCT's state of the same name continues the visit (pick hands over
        in ring_grasped to the transport SCT, which starts in ring_grasped).
        """
        first = (self.benchmark.sequence[0].start, self._start_time)
        return [first] + [(c.target, c.time_s) for c in self.log if c.target != c.source]

    # ------------------------------------------------------------------ the tick
    def tick(self, time_s: float) -> StateChange | None:
        """Algorithm 1, one pass: read the context, move to the current state, parameterise on change."""
        if self.done:
            return None
        context = self.twin.context(self._reference, self._target)
        for index, (candidate, conditions) in enumerate(self._options):
            fired = self._holds(conditions, context)
            if fired is None:
                self._since.pop(index, None)
                continue
            since = self._since.setdefault(index, time_s)
            if time_s - since + 1e-9 < candidate.dwell_s:
                continue
            if isinstance(candidate, Transition):
                return self._enter(self._sct, candidate.target, time_s, fired, context)
            target_sct = self._resolve(candidate.to_sct)
            kept = tuple(self._sct.fixtures[name] for name in candidate.keep)
            return self._enter(target_sct, target_sct.start, time_s, fired, context, kept)
        return None

    def _holds(self, conditions: tuple[Condition, ...], context: ContextView) -> dict[str, float | bool | str | None] | None:
        values: dict[str, float | bool | str | None] = {}
        for condition in conditions:
            if isinstance(condition, QuantityCondition):
                measured = getattr(context, condition.quantity)
                if not condition.holds(measured):
                    return None
                values[condition.text] = measured
            else:
                result = self.twin.semantic(condition.state, self._ring)
                satisfied = (result == self.objects[condition.pin_role]) if condition.pin_role is not None else bool(result)
                if satisfied == condition.negated:
                    return None
                values[condition.text] = result
        return values

    def _resolve(self, to_sct: str) -> Sct:
        if to_sct == "next":
            index = self._order.index(self._sct.name)
            return self._scts[self._order[min(index + 1, len(self._order) - 1)]]
        return self._scts[to_sct]

    def _enter(
        self,
        sct: Sct,
        state: str,
        time_s: float,
        fired: dict[str, float | bool | str | None] | None,
        context: ContextView | None = None,
        kept: tuple[FixtureSpec, ...] = (),
    ) -> StateChange | None:
        change = None
        if fired is not None:
            change = StateChange(time_s=time_s, sct=self._sct.name, source=self._state, target_sct=sct.name, target=state, fired_by=fired)
            self.log.append(change)
        else:
            self._start_time = time_s
        self._sct = sct
        self._state = state
        self._kept = kept
        self._reference = self.objects[sct.reference]
        self._target = self.objects[sct.target]
        self._ring = self.objects["ring"]
        self._options = self._candidates[(sct.name, state)]
        self._since: dict[int, float] = {}
        if self.parametrize is not None:
            context = context or self.twin.context(self._reference, self._target)
            self.parametrize(sct, state, self.active_fixtures, context, tuple(spec.name for spec in kept))
        return change
