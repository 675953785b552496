"""Shared-control templates (SCTs) as data files, and their validation.

An SCT file (TOML, under ``assets/sct/``) holds one skill: its reference and target (paper 001,
Table 2), its states with the virtual fixtures active in each, and the transitions between states
with the conditions over the context C that fire them. A benchmark file lists the SCT sequence of
each benchmark. Loading validates everything and names the file, the key path and the valid
choices in every message, so a broken file never fails later inside the engine.

Conditions are short strings:

- ``"QUANTITY OP VALUE"`` with QUANTITY one of :data:`QUANTITIES`, OP one of ``< <= > >=``, and
  VALUE in the quantity's SI unit (m, rad, N, N m); values out of a plausible range are rejected so
  a millimetre slip ("d < 20") is caught;
- ``"SEMANTIC"`` or ``"not SEMANTIC"`` with SEMANTIC one of :data:`SEMANTIC_STATES`, about the SCT's
  ring; ``"ring_on_pin == NAME"`` for a particular pin.

An attractive or path fixture may give its force scale s_f(d) as a table, ``s_f_distances`` [m]
(strictly increasing, from 0) and ``s_f_scales`` (in [0, 1]), one scale per distance, linear in
between (:class:`~twinscope.fixtures.TableScale`); without them the fixture library's default
scale applies.

Use :func:`load_benchmark` for a benchmark's SCT sequence, :func:`load_sct` for one file; the keys
of both files are described in docs/guide.md#sct.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections import deque
from dataclasses import dataclass
from importlib import resources
from itertools import pairwise
from pathlib import Path
from typing import Any, Literal, get_args

from twinscope.fixtures.params import TableScale
from twinscope.twin.errors import TwinscopeError


class SctError(TwinscopeError):
    """A shared-control template or benchmark file is malformed."""


Skill = Literal["pick", "follow_path", "place"]
FixtureKind = Literal["attractive", "repulsive", "path", "gripper_wall"]
Operator = Literal["<", "<=", ">", ">="]

# Context quantities a condition can test, with their unit and the range a sane threshold lies in.
# d* are between the SCT's reference and target, target minus reference, world axes; force and
# torque are the norms of the wrench between them; squeeze is the weaker jaw's grip on the ring.
QUANTITIES: dict[str, tuple[str, float, float]] = {
    "d": ("m", 0.0, 0.5),
    "dxy": ("m", 0.0, 0.5),
    "dx": ("m", -0.5, 0.5),
    "dy": ("m", -0.5, 0.5),
    "dz": ("m", -0.5, 0.5),
    "gripper": ("rad", 0.0, 0.25),
    "force": ("N", 0.0, 50.0),
    "torque": ("N m", 0.0, 5.0),
    "squeeze": ("N", 0.0, 20.0),
}
SEMANTIC_STATES = ("ring_grasped", "ring_on_pad", "ring_dropped", "ring_on_pin", "instrument_touching_pad")

# Per fixture kind: the parameters an SCT may set (paper 001 Table 1 names), unit, range.
FIXTURE_PARAMETERS: dict[str, dict[str, tuple[str, float, float]]] = {
    "attractive": {
        "td_af": ("m", 0.0, 0.05),
        "rd_af": ("rad", 0.0, math.pi),
        "stiffness": ("N/m", 0.0, 4000.0),
        "rotational_stiffness": ("N m/rad", 0.0, 5.0),
        "damping": ("N s/m", 0.0, 30.0),
        "height": ("m", -0.1, 0.1),
    },
    "repulsive": {
        "margin": ("m", 0.0, 0.05),
        "pd_rf": ("m", 0.0, 0.02),
        "stiffness": ("N/m", 0.0, 4000.0),
        "damping": ("N s/m", 0.0, 30.0),
    },
    "path": {
        "td_af": ("m", 0.0, 0.05),
        "stiffness": ("N/m", 0.0, 4000.0),
        "damping": ("N s/m", 0.0, 30.0),
    },
    "gripper_wall": {
        "angle": ("rad", 0.0, 0.25),
        "force": ("N", 0.0, 8.0),
        "width": ("rad", 0.0, 0.1),
    },
}
# The s_f(d) table of an attractive or path fixture: distances [m] (their plausible range) and scales.
SCALE_TABLE_KINDS = ("attractive", "path")
SCALE_TABLE_KEYS = ("s_f_distances", "s_f_scales")
SCALE_TABLE_MAX_DISTANCE = 0.5  # [m]
# Where a fixture sits: the SCT's target (for place: shifted so that the reference, the ring, would
# sit on the target when the TCP is at the fixture; target_tube: the grasp point on a ring target's
# tube), or a scene object named by kind.
FIXTURE_ANCHORS: dict[str, tuple[str, ...]] = {
    "attractive": ("target", "target_via_reference", "target_tube"),
    "repulsive": ("pad",),
    "path": ("scene_path",),
    "gripper_wall": ("gripper",),
}
POINTS_OF_INTEREST = ("tcp", "wrist", "shaft_tip", "shaft_mid")


@dataclass(frozen=True, kw_only=True)
class QuantityCondition:
    quantity: str
    operator: Operator
    value: float
    text: str

    def holds(self, measured: float) -> bool:
        if self.operator == "<":
            return measured < self.value
        if self.operator == "<=":
            return measured <= self.value
        if self.operator == ">":
            return measured > self.value
        return measured >= self.value


@dataclass(frozen=True, kw_only=True)
class SemanticCondition:
    state: str
    negated: bool
    pin: str | None  # for "ring_on_pin == NAME"
    text: str


Condition = QuantityCondition | SemanticCondition


@dataclass(frozen=True, kw_only=True)
class FixtureSpec:
    name: str
    kind: FixtureKind
    anchor: str
    pois: tuple[str, ...]
    parameters: dict[str, float]
    s_f: TableScale | None = None  # the force scale's table; None: the fixture library's default


@dataclass(frozen=True, kw_only=True)
class Transition:
    source: str
    target: str
    conditions: tuple[Condition, ...]
    dwell_s: float  # the conditions must hold this long without a break [s]


@dataclass(frozen=True, kw_only=True)
class Handover:
    """Leaving the SCT for another one (the next in the sequence, or back, e.g. after a drop)."""

    to_sct: str
    conditions: tuple[Condition, ...]
    dwell_s: float
    from_states: tuple[str, ...]  # states of this SCT the hand-over may fire in


@dataclass(frozen=True, kw_only=True)
class Sct:
    name: str
    skill: Skill
    source: Path
    reference: str
    target: str
    start: str
    goal: str
    states: dict[str, tuple[str, ...]]  # state -> names of the fixtures active in it
    state_skills: dict[str, Skill]  # state -> the skill its samples count toward (the SCT's unless its table names another)
    fixtures: dict[str, FixtureSpec]
    transitions: tuple[Transition, ...]
    exits: tuple[Handover, ...]

    def transitions_from(self, state: str) -> tuple[Transition, ...]:
        return tuple(t for t in self.transitions if t.source == state)


@dataclass(frozen=True, kw_only=True)
class Benchmark:
    number: int
    description: str
    sequence: tuple[Sct, ...]

    def sct(self, name: str) -> Sct:
        for sct in self.sequence:
            if sct.name == name:
                return sct
        raise SctError(f"benchmark {self.number} has no SCT {name!r}; its SCTs are: {', '.join(s.name for s in self.sequence)}")


_QUANTITY_PATTERN = re.compile(r"^\s*([a-z_]+)\s*(<=|>=|<|>)\s*([-+0-9.eE]+)\s*$")
_SEMANTIC_PATTERN = re.compile(r"^\s*(not\s+)?([a-z_]+)\s*(?:==\s*([A-Za-z0-9_]+))?\s*$")


def parse_condition(text: str, where: str) -> Condition:
    """Parse one condition string; `where` names the file and key for the error message."""
    if not isinstance(text, str):
        raise SctError(f'{where}: a condition must be a string like "d < 0.02", got {text!r}')
    match = _QUANTITY_PATTERN.match(text)
    if match:
        quantity, operator, number = match.groups()
        if quantity not in QUANTITIES:
            raise SctError(f"{where}: unknown quantity {quantity!r} in {text!r}; quantities are: {', '.join(QUANTITIES)}")
        try:
            value = float(number)
        except ValueError:
            raise SctError(f"{where}: {number!r} in {text!r} is not a number") from None
        unit, low, high = QUANTITIES[quantity]
        if not (math.isfinite(value) and low <= value <= high):
            raise SctError(f"{where}: {text!r}: {value:g} {unit} is outside the plausible range [{low:g}, {high:g}] {unit} (SI units)")
        return QuantityCondition(quantity=quantity, operator=operator, value=value, text=text.strip())  # type: ignore[arg-type]
    match = _SEMANTIC_PATTERN.match(text)
    if match:
        negation, state, pin = match.groups()
        if state not in SEMANTIC_STATES:
            if state in QUANTITIES:
                raise SctError(f"{where}: {text!r} needs a comparison (<, <=, >, >=) and a number")
            raise SctError(
                f"{where}: unknown condition {text!r}; semantic states are: {', '.join(SEMANTIC_STATES)}; "
                f"quantities are: {', '.join(QUANTITIES)}"
            )
        if pin is not None and state != "ring_on_pin":
            raise SctError(f"{where}: only ring_on_pin takes '== PIN', got {text!r}")
        return SemanticCondition(state=state, negated=bool(negation), pin=pin, text=text.strip())
    raise SctError(f'{where}: cannot read condition {text!r}; write "QUANTITY OP VALUE" or "[not] SEMANTIC_STATE"')


class _Table:
    """A TOML table with the file and key path for error messages, and unknown-key detection."""

    def __init__(self, data: Any, source: Path, path: str) -> None:
        if not isinstance(data, dict):
            raise SctError(f"{source.name}: [{path}] must be a table")
        self.data = data
        self.source = source
        self.path = path

    def where(self, key: str | None = None) -> str:
        full = f"{self.path}.{key}" if key and self.path else (key or self.path)
        return f"{self.source.name}: [{full}]"

    def only(self, allowed: tuple[str, ...] | list[str]) -> None:
        for key in self.data:
            if key not in allowed:
                raise SctError(f"{self.where(key)} is not a known key; valid keys are: {', '.join(allowed)}")

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        if key not in self.data:
            if default is ...:
                raise SctError(f"{self.where(key)} is missing")
            return default
        value = self.data[key]
        if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
            raise SctError(f"{self.where(key)} has the wrong type: got {value!r}")
        if not isinstance(value, kind):
            names = " or ".join(k.__name__ for k in (kind if isinstance(kind, tuple) else (kind,)))
            raise SctError(f"{self.where(key)} must be of type {names}, got {value!r}")
        return value

    def choice(self, key: str, choices: tuple[str, ...], default: Any = ...) -> str:
        value = self.get(key, str, default)
        if value not in choices:
            raise SctError(f"{self.where(key)} is {value!r}; valid choices are: {', '.join(choices)}")
        return value

    def seconds(self, key: str) -> float:
        value = float(self.get(key, (int, float), 0.0))
        if not (math.isfinite(value) and 0.0 <= value <= 10.0):
            raise SctError(f"{self.where(key)} must be between 0 and 10 s, got {value!r}")
        return value

    def numbers(self, key: str) -> tuple[float, ...]:
        values = self.get(key, list)
        if not values or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise SctError(f"{self.where(key)} must be a non-empty list of finite numbers, got {values!r}")
        return tuple(float(v) for v in values)

    def conditions(self, key: str) -> tuple[Condition, ...]:
        values = self.get(key, list)
        if not values:
            raise SctError(f"{self.where(key)} must list at least one condition")
        return tuple(parse_condition(v, self.where(key)) for v in values)


def _scale_table(table: _Table) -> TableScale | None:
    """The fixture's s_f table (``s_f_distances``, ``s_f_scales``); None when it gives neither key."""
    given = [key for key in SCALE_TABLE_KEYS if key in table.data]
    if not given:
        return None
    if len(given) == 1:
        missing = next(key for key in SCALE_TABLE_KEYS if key not in given)
        raise SctError(f"{table.where(missing)} is missing: {given[0]} needs it (one scale per distance)")
    distances = table.numbers("s_f_distances")
    scales = table.numbers("s_f_scales")
    if len(scales) != len(distances):
        raise SctError(
            f"{table.where('s_f_scales')} has {len(scales)} values but s_f_distances has {len(distances)}; give one scale per distance"
        )
    if distances[0] < 0.0 or any(b <= a for a, b in pairwise(distances)):
        raise SctError(f"{table.where('s_f_distances')} must be >= 0 and strictly increasing, got {list(distances)}")
    if distances[-1] > SCALE_TABLE_MAX_DISTANCE:
        raise SctError(
            f"{table.where('s_f_distances')}: {distances[-1]:g} m is outside the plausible range [0, {SCALE_TABLE_MAX_DISTANCE:g}] m (SI units)"
        )
    bad = [s for s in scales if not 0.0 <= s <= 1.0]
    if bad:
        raise SctError(f"{table.where('s_f_scales')} must lie in [0, 1], got {bad[0]!r}")
    return TableScale(distances=distances, scales=scales)


def _read_toml(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise SctError(f"SCT file {path} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SctError(f"{path.name} is not valid TOML: {exc}") from exc


def load_sct(path: Path, known_scts: tuple[str, ...] = ()) -> Sct:
    """Read and validate one SCT file. `known_scts` are the SCT names hand-overs may lead to."""
    data = _read_toml(path)
    top = _Table(data, path, "")
    top.only(("sct", "fixtures", "states", "transitions", "exits"))
    head = _Table(top.get("sct", dict), path, "sct")
    head.only(("name", "skill", "reference", "target", "start", "goal"))
    name = head.get("name", str)
    skill = head.choice("skill", get_args(Skill))
    reference = head.choice("reference", ("tcp", "ring"))
    target = head.choice("target", ("ring", "goal_pin"))

    fixtures: dict[str, FixtureSpec] = {}
    for fixture_name, raw in top.get("fixtures", dict, {}).items():
        table = _Table(raw, path, f"fixtures.{fixture_name}")
        kind = table.choice("kind", get_args(FixtureKind))
        allowed = FIXTURE_PARAMETERS[kind]
        table.only(("kind", "anchor", "pois", *allowed, *(SCALE_TABLE_KEYS if kind in SCALE_TABLE_KINDS else ())))
        anchor = table.choice("anchor", FIXTURE_ANCHORS[kind], FIXTURE_ANCHORS[kind][0])
        if anchor == "target_tube" and target != "ring":
            raise SctError(f"{table.where('anchor')} is 'target_tube', which needs [sct.target] = 'ring', not {target!r}")
        pois = tuple(table.get("pois", list, ["tcp"]))
        for poi in pois:
            if poi not in POINTS_OF_INTEREST:
                raise SctError(f"{table.where('pois')}: unknown point of interest {poi!r}; valid ones are: {', '.join(POINTS_OF_INTEREST)}")
        parameters = {}
        for key, (unit, low, high) in allowed.items():
            if key in table.data:
                value = table.get(key, (int, float))
                if not (math.isfinite(value) and low <= value <= high):
                    raise SctError(f"{table.where(key)} = {value!r} {unit} is outside [{low:g}, {high:g}] {unit}")
                parameters[key] = float(value)
        fixtures[fixture_name] = FixtureSpec(
            name=fixture_name,
            kind=kind,
            anchor=anchor,
            pois=pois,
            parameters=parameters,
            s_f=_scale_table(table),  # type: ignore[arg-type]
        )

    states: dict[str, tuple[str, ...]] = {}
    state_skills: dict[str, Skill] = {}
    for state_name, raw in top.get("states", dict).items():
        table = _Table(raw, path, f"states.{state_name}")
        table.only(("fixtures", "skill"))
        state_skills[state_name] = table.choice("skill", get_args(Skill), skill)  # type: ignore[assignment]
        active = tuple(table.get("fixtures", list, []))
        for fixture in active:
            if fixture not in fixtures:
                valid = ", ".join(fixtures) or "(none defined)"
                raise SctError(f"{table.where('fixtures')}: unknown fixture {fixture!r}; fixtures are: {valid}")
        states[state_name] = active
    if not states:
        raise SctError(f"{path.name}: [states] must define at least one state")
    state_names = tuple(states)

    start = head.choice("start", state_names)
    goal = head.choice("goal", state_names)

    transitions = []
    for index, raw in enumerate(top.get("transitions", list, [])):
        table = _Table(raw, path, f"transitions[{index}]")
        table.only(("from", "to", "when", "dwell"))
        transitions.append(
            Transition(
                source=table.choice("from", state_names),
                target=table.choice("to", state_names),
                conditions=table.conditions("when"),
                dwell_s=table.seconds("dwell"),
            )
        )
    exits = []
    for index, raw in enumerate(top.get("exits", list, [])):
        table = _Table(raw, path, f"exits[{index}]")
        table.only(("to_sct", "when", "dwell", "from"))
        to_sct = table.get("to_sct", str)
        if known_scts and to_sct not in (*known_scts, "next"):
            raise SctError(f"{table.where('to_sct')} is {to_sct!r}; valid choices are: next, {', '.join(known_scts)}")
        from_states = tuple(table.get("from", list, list(state_names)))
        for state in from_states:
            if state not in states:
                raise SctError(f"{table.where('from')}: unknown state {state!r}; states are: {', '.join(state_names)}")
        exits.append(Handover(to_sct=to_sct, conditions=table.conditions("when"), dwell_s=table.seconds("dwell"), from_states=from_states))

    _check_goal_reachable(path, start, goal, transitions)
    return Sct(
        name=name,
        skill=skill,  # type: ignore[arg-type]
        source=path,
        reference=reference,
        target=target,
        start=start,
        goal=goal,
        states=states,
        state_skills=state_skills,
        fixtures=fixtures,
        transitions=tuple(transitions),
        exits=tuple(exits),
    )


def _check_goal_reachable(path: Path, start: str, goal: str, transitions: list[Transition]) -> None:
    reached = {start}
    frontier = deque([start])
    while frontier:
        state = frontier.popleft()
        for transition in transitions:
            if transition.source == state and transition.target not in reached:
                reached.add(transition.target)
                frontier.append(transition.target)
    if goal not in reached:
        raise SctError(
            f"{path.name}: goal state {goal!r} cannot be reached from start state {start!r}; reachable states are: {', '.join(sorted(reached))}"
        )


def sct_folder() -> Path:
    return Path(str(resources.files("twinscope.assets").joinpath("sct")))


def load_benchmark(number: int, folder: Path | None = None) -> Benchmark:
    """The SCT sequence of benchmark `number` as listed in ``benchmarks.toml``."""
    folder = folder or sct_folder()
    path = folder / "benchmarks.toml"
    data = _read_toml(path)
    top = _Table(data, path, "")
    benchmarks = _Table(top.get("benchmark", dict), path, "benchmark")
    numbers = tuple(benchmarks.data)
    if str(number) not in benchmarks.data:
        raise SctError(f"unknown benchmark {number!r}; benchmarks are: {', '.join(numbers)}")
    entry = _Table(benchmarks.data[str(number)], path, f"benchmark.{number}")
    entry.only(("description", "sequence"))
    names = tuple(entry.get("sequence", list))
    scts = tuple(load_sct(folder / f"{name}.toml", known_scts=names) for name in names)
    for name, sct in zip(names, scts, strict=True):
        if sct.name != name:
            raise SctError(f"{sct.source.name}: [sct.name] is {sct.name!r} but the file is listed as {name!r} in benchmarks.toml")
    return Benchmark(number=number, description=entry.get("description", str), sequence=scts)
