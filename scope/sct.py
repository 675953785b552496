"""Shared-control templates (SCTs) as data files, and their validation.

An SCT file (TOML) holds one skill: its reference and target roles (paper 001, Table 2), its states
with the virtual fixtures active in each, and the transitions between states with the conditions
over the context C that fire them. An SCT set is a folder of SCT files with a ``benchmarks.toml``
that lists the SCT sequence of each benchmark; the shipped set is ``dlr`` (``assets/sct/dlr/``),
any other folder is given by path (:func:`load_benchmark`). Loading a set reads every file with the
one reader (:mod:`twinscope.twin.config`) and checks every fixture parameter against its one
declaration in :mod:`twinscope.fixtures.params` (whose stiffness, damping and force bounds are the
shipped sigma.7's), so a broken file fails when it loads, naming the file, the key path and what is
valid, never later inside a trial.

Conditions are short strings:

- ``"QUANTITY OP VALUE"`` with QUANTITY one of :data:`QUANTITIES`, OP one of ``< <= > >=``, and
  VALUE in the quantity's SI unit (m, rad, N, N m); values out of a plausible range are rejected so
  a millimetre slip ("d < 20") is caught;
- ``"SEMANTIC"`` or ``"not SEMANTIC"`` with SEMANTIC one of :data:`SEMANTIC_STATES`, about the SCT's
  ring; ``"ring_on_pin == ROLE"`` for the pin playing a role (``goal_pin``).

A path fixture with ``anchor = "learned_path"`` names a learned path file in ``learned_path`` (a
shipped asset of kind ``path`` or a file relative to the SCT file): it is read and checked with the
SCT, and must be learned for the skill of the states the fixture acts in; its largest stiffness is the
fixture's ``stiffness`` (its peak) unless the SCT gives one (:mod:`twinscope.scope.parametrize` builds it).

An attractive or path fixture may give its force scale s_f(d) as a table, ``s_f_distances`` [m]
(strictly increasing, from 0) and ``s_f_scales`` (in [0, 1]), one scale per distance, linear in
between (:class:`~twinscope.fixtures.TableScale`); without them the fixture library's default
scale applies.

A trial may set a fixture's numbers other than its file does (a parameter sweep): the keys are
``"<sct>.<fixture>.<parameter>"``; :func:`fixture_parameters` lists a benchmark's, each with its value
and declared range, :func:`check_fixture_overrides` checks a mapping of them and
:func:`with_fixture_overrides` gives the benchmark with them applied (new objects, the loaded ones
untouched).

Use :func:`load_benchmark` for a benchmark's SCT sequence, :func:`load_sct` for one file; the keys
of both files are described in docs/guide.md#sct.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

from twinscope.fixtures.kernel import FixtureCapacityError
from twinscope.fixtures.learned import LearnedPath, load_learned_path
from twinscope.fixtures.params import AttractiveParams, FixtureParameterError, GripperWallParams, RepulsiveParams, TableScale
from twinscope.fixtures.paths import PathParams
from twinscope.twin import assets
from twinscope.twin.config import Declaration, check_value, declaration, declared_as, did_you_mean, parameter, read_file, where
from twinscope.twin.errors import AssetError, ParameterError, UnknownNameError


class SctError(AssetError):
    """A shared-control template, a benchmarks.toml or an SCT set is malformed."""


Skill = Literal["pick", "follow_path", "place"]
FixtureKind = Literal["attractive", "repulsive", "path", "gripper_wall"]
Operator = Literal["<", "<=", ">", ">="]
PointOfInterest = Literal["tcp", "wrist", "shaft_tip", "shaft_mid"]
POINTS_OF_INTEREST = get_args(PointOfInterest)
PIN_ROLES = ("goal_pin",)  # the roles "ring_on_pin == ROLE" may name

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
    pin_role: str | None  # for "ring_on_pin == ROLE": the role of the pin (one of PIN_ROLES)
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
    learned: LearnedPath | None = None  # a path fixture's learned path (anchor learned_path)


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
    keep: tuple[str, ...] = ()  # fixtures of those states that stay on, as built, in the next SCT's first state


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
    sequence: tuple[Sct, ...]  # run once per step of the scene's task ([[roles.steps]])
    along_path: bool = False  # the task, as the trainee is told it: carry the ring along the path drawn on the pad

    def state_skills(self) -> dict[str, str]:
        """State name -> skill over the sequence's SCTs (a state of the same name in two SCTs has one skill)."""
        mapping: dict[str, str] = {}
        for sct in self.sequence:
            for state, skill in sct.state_skills.items():
                if mapping.setdefault(state, skill) != skill:
                    raise SctError(
                        f"{sct.source.name}: state {state!r} belongs to two skills in benchmark {self.number}, {mapping[state]} and {skill}"
                    )
        return mapping

    def sct(self, name: str) -> Sct:
        for sct in self.sequence:
            if sct.name == name:
                return sct
        raise SctError(f"benchmark {self.number} has no SCT {name!r}; its SCTs are: {', '.join(s.name for s in self.sequence)}")


_QUANTITY_PATTERN = re.compile(r"^\s*([a-z_]+)\s*(<=|>=|<|>)\s*([-+0-9.eE]+)\s*$")
_SEMANTIC_PATTERN = re.compile(r"^\s*(not\s+)?([a-z_]+)\s*(?:==\s*([A-Za-z0-9_]+))?\s*$")


def parse_condition(text: str, location: str) -> Condition:
    """Parse one condition string; `location` names the file and key for the error message."""
    if not isinstance(text, str):
        raise SctError(f'{location}: a condition must be a string like "d < 0.02", got {text!r}')
    match = _QUANTITY_PATTERN.match(text)
    if match:
        quantity, operator, number = match.groups()
        if quantity not in QUANTITIES:
            raise SctError(f"{location}: unknown quantity {quantity!r} in {text!r}; quantities are: {', '.join(QUANTITIES)}")
        try:
            value = float(number)
        except ValueError:
            raise SctError(f"{location}: {number!r} in {text!r} is not a number") from None
        unit, low, high = QUANTITIES[quantity]
        if not (math.isfinite(value) and low <= value <= high):
            raise SctError(f"{location}: {text!r}: {value:g} {unit} is outside the plausible range [{low:g}, {high:g}] {unit} (SI units)")
        return QuantityCondition(quantity=quantity, operator=operator, value=value, text=text.strip())  # type: ignore[arg-type]
    match = _SEMANTIC_PATTERN.match(text)
    if match:
        negation, state, role = match.groups()
        if state not in SEMANTIC_STATES:
            if state in QUANTITIES:
                raise SctError(f"{location}: {text!r} needs a comparison (<, <=, >, >=) and a number")
            raise SctError(
                f"{location}: unknown condition {text!r}; semantic states are: {', '.join(SEMANTIC_STATES)}; "
                f"quantities are: {', '.join(QUANTITIES)}"
            )
        if role is not None and state != "ring_on_pin":
            raise SctError(f"{location}: only ring_on_pin takes '== ROLE', got {text!r}")
        if role is not None and role not in PIN_ROLES:
            raise SctError(f"{location}: {text!r} names {role!r}; ring_on_pin takes a pin's role, one of: {', '.join(PIN_ROLES)}")
        return SemanticCondition(state=state, negated=bool(negation), pin_role=role, text=text.strip())
    raise SctError(f'{location}: cannot read condition {text!r}; write "QUANTITY OP VALUE" or "[not] SEMANTIC_STATE"')


# ------------------------------------------------------------------ the file's tables
# A fixture's table holds its kind, where it sits and the Table-1 parameters an SCT may set, each
# declared as the fixture parameter it sets (fixtures/params.py); where it sits: the SCT's target
# (for place: shifted so that the reference, the ring, would sit on the target when the TCP is at the
# fixture; target_tube: the grasp point on a ring target's tube), or a scene object named by kind.
_CONDITIONS = 'a non-empty list of conditions like "d < 0.02" or "not ring_grasped"'


@dataclass(frozen=True, kw_only=True)
class _ScaleTable:
    """The s_f(d) table an attractive or path fixture may give: distances (a plausible range) and scales."""

    s_f_distances: tuple[float, ...] | None = parameter("m", 0.0, 0.5, min_items=1, default=None)
    s_f_scales: tuple[float, ...] | None = declared_as(TableScale, "scales", default=None)
    s_f: TableScale | None = dataclasses.field(init=False, default=None)

    def _scale(self) -> None:
        given = [key for key in ("s_f_distances", "s_f_scales") if getattr(self, key) is not None]
        if len(given) == 1:
            missing = "s_f_scales" if given == ["s_f_distances"] else "s_f_distances"
            raise ParameterError(f"is missing: {given[0]} needs it (one scale per distance)", field=missing)
        if given:
            try:
                scale = TableScale(distances=self.s_f_distances, scales=self.s_f_scales)  # type: ignore[arg-type]
            except FixtureParameterError as exc:
                raise ParameterError(exc.detail, field=f"s_f_{exc.field or 'distances'}") from None
            except FixtureCapacityError as exc:
                raise ParameterError(f"is too long: {exc}", field="s_f_distances") from None
            object.__setattr__(self, "s_f", scale)


@dataclass(frozen=True, kw_only=True)
class _AttractiveTable(_ScaleTable):
    kind: Literal["attractive"]
    anchor: Literal["target", "target_via_reference", "target_tube"] = "target"
    td_af: float = declared_as(AttractiveParams, "td_af")
    rd_af: float = declared_as(AttractiveParams, "rd_af")
    stiffness: float | None = declared_as(AttractiveParams, "stiffness", default=None)
    rotational_stiffness: float | None = declared_as(AttractiveParams, "rotational_stiffness", default=None)
    damping: float | None = declared_as(AttractiveParams, "damping", default=None)
    height: float = parameter("m", -0.1, 0.1, default=0.0)  # the attractive pose above its anchor

    def __post_init__(self) -> None:
        self._scale()


@dataclass(frozen=True, kw_only=True)
class _RepulsiveTable:
    kind: Literal["repulsive"]
    anchor: Literal["pad"] = "pad"
    pois: tuple[PointOfInterest, ...] = parameter(min_items=1, default=("tcp",))
    margin: float = parameter("m", 0.0, 0.05, default=0.0)  # the box is the anchor grown by this on every side
    pd_rf: float = declared_as(RepulsiveParams, "pd_rf")
    stiffness: float | None = declared_as(RepulsiveParams, "stiffness", default=None)
    damping: float | None = declared_as(RepulsiveParams, "damping", default=None)


@dataclass(frozen=True, kw_only=True)
class _PathTable(_ScaleTable):
    kind: Literal["path"]
    # scene_path: the scene's path fixture curve; reference_to_target: the straight line, `height` above the
    # target, from over where the reference is at the state's entry to over the target; learned_path: the
    # curve and stiffness profile of the learned path file `learned_path`
    anchor: Literal["scene_path", "reference_to_target", "learned_path"] = "scene_path"
    height: float | None = parameter("m", -0.1, 0.1, default=None)  # reference_to_target: the line's height above the target
    learned_path: Path | None = parameter(asset="path", default=None)  # learned_path: a shipped learned path or a file
    td_af: float = declared_as(PathParams, "td_af")
    stiffness: float | None = declared_as(PathParams, "stiffness", default=None)  # learned_path: the peak (default the file's)
    damping: float | None = declared_as(PathParams, "damping", default=None)
    axial_scale: float | None = declared_as(PathParams, "axial_scale", default=None)

    def __post_init__(self) -> None:
        self._scale()
        if self.anchor == "learned_path" and self.learned_path is None:
            raise ParameterError(
                "is missing; anchor 'learned_path' needs it: a shipped learned path's name or a file's path relative to this file",
                field="learned_path",
            )
        if self.anchor != "learned_path" and self.learned_path is not None:
            raise ParameterError(f"is given, but the anchor is {self.anchor!r}; only anchor 'learned_path' takes it", field="learned_path")


@dataclass(frozen=True, kw_only=True)
class _GripperWallTable:
    kind: Literal["gripper_wall"]
    anchor: Literal["gripper"] = "gripper"
    angle: float = declared_as(GripperWallParams, "angle")
    force: float = declared_as(GripperWallParams, "force")
    width: float = declared_as(GripperWallParams, "width")


_FixtureTable = _AttractiveTable | _RepulsiveTable | _PathTable | _GripperWallTable
_NOT_PARAMETERS = ("kind", "anchor", "pois", "s_f_distances", "s_f_scales", "s_f", "learned_path")


@dataclass(frozen=True, kw_only=True)
class _Header:
    """[sct]: the SCT's name and skill, its reference and target roles, its start and goal states."""

    name: str
    skill: Skill
    reference: Literal["tcp", "ring"]
    target: Literal["ring", "goal_pin"]
    start: str
    goal: str


@dataclass(frozen=True, kw_only=True)
class _State:
    fixtures: tuple[str, ...] = ()
    skill: Skill | None = None  # the skill its samples count toward, when not the SCT's


@dataclass(frozen=True, kw_only=True)
class _Transition:
    source: str = parameter(key="from")
    target: str = parameter(key="to")
    when: tuple[str, ...] = parameter(min_items=1, what=_CONDITIONS)
    dwell: float = parameter("s", 0.0, 10.0, default=0.0)  # the conditions must hold this long


@dataclass(frozen=True, kw_only=True)
class _Exit:
    to_sct: str
    when: tuple[str, ...] = parameter(min_items=1, what=_CONDITIONS)
    dwell: float = parameter("s", 0.0, 10.0, default=0.0)
    source: tuple[str, ...] | None = parameter(key="from", default=None)  # None: every state
    keep: tuple[str, ...] = ()  # fixtures active in every `from` state that stay on, as built, until the next SCT leaves its first state


@dataclass(frozen=True, kw_only=True)
class _SctFile:
    sct: _Header
    fixtures: dict[str, _FixtureTable] = parameter(default_factory=dict)
    states: dict[str, _State]
    transitions: tuple[_Transition, ...] = ()
    exits: tuple[_Exit, ...] = ()


@dataclass(frozen=True, kw_only=True)
class _BenchmarkEntry:
    description: str
    sequence: tuple[str, ...] = parameter(min_items=1)  # SCT names, each a file NAME.toml beside benchmarks.toml or in `base`
    along_path: bool = False


@dataclass(frozen=True, kw_only=True)
class _BenchmarksFile:
    base: Path | None = parameter(asset="sct_set", default=None)  # the set the SCT files not in this folder come from
    benchmark: dict[str, _BenchmarkEntry]


def load_sct(path: Path, known_scts: tuple[str, ...] = ()) -> Sct:
    """Read and check one SCT file. `known_scts` are the SCT names hand-overs may lead to."""
    data: _SctFile = read_file(_SctFile, path, kind="SCT", error=SctError)
    head = data.sct

    def fail(keys: tuple[str | int, ...], detail: str) -> SctError:
        return SctError(f"{where(path, keys)} {detail}")

    def choice(keys: tuple[str | int, ...], value: str, valid: tuple[str, ...] | list[str]) -> str:
        if value not in valid:
            raise fail(keys, f"is {value!r}; valid choices are: {', '.join(valid)}")
        return value

    def conditions(keys: tuple[str | int, ...], texts: tuple[str, ...]) -> tuple[Condition, ...]:
        return tuple(parse_condition(text, where(path, keys)) for text in texts)

    fixtures: dict[str, FixtureSpec] = {}
    for name, table in data.fixtures.items():
        if table.anchor == "target_tube" and head.target != "ring":
            raise fail(("fixtures", name, "anchor"), f"is 'target_tube', which needs [sct.target] = 'ring', not {head.target!r}")
        parameters = {
            f.name: getattr(table, f.name)
            for f in dataclasses.fields(table)
            if f.name not in _NOT_PARAMETERS and getattr(table, f.name) is not None
        }
        learned = None
        if isinstance(table, _PathTable) and table.learned_path is not None:
            learned = _learned_path(path, name, table.learned_path, data)
            parameters.setdefault("stiffness", max(learned.stiffness))  # the peak: an override of it scales the whole profile
        fixtures[name] = FixtureSpec(
            name=name,
            kind=table.kind,
            anchor=table.anchor,
            pois=getattr(table, "pois", ("tcp",)),
            parameters=parameters,
            s_f=getattr(table, "s_f", None),
            learned=learned,
        )

    if not data.states:
        raise fail(("states",), "must define at least one state")
    states: dict[str, tuple[str, ...]] = {}
    state_skills: dict[str, Skill] = {}
    for name, state in data.states.items():
        for fixture in state.fixtures:
            if fixture not in fixtures:
                raise fail(
                    ("states", name, "fixtures"), f"unknown fixture {fixture!r}; fixtures are: {', '.join(fixtures) or '(none defined)'}"
                )
        states[name] = state.fixtures
        state_skills[name] = state.skill or head.skill
    state_names = tuple(states)
    start = choice(("sct", "start"), head.start, state_names)
    goal = choice(("sct", "goal"), head.goal, state_names)

    transitions = tuple(
        Transition(
            source=choice(("transitions", i, "from"), t.source, state_names),
            target=choice(("transitions", i, "to"), t.target, state_names),
            conditions=conditions(("transitions", i, "when"), t.when),
            dwell_s=t.dwell,
        )
        for i, t in enumerate(data.transitions)
    )
    exits = []
    for i, e in enumerate(data.exits):
        if known_scts:
            choice(("exits", i, "to_sct"), e.to_sct, ("next", *known_scts))
        for name in e.source or ():
            if name not in states:
                raise fail(("exits", i, "from"), f"unknown state {name!r}; states are: {', '.join(state_names)}")
        from_states = e.source or state_names
        for name in e.keep:
            missing = [state for state in from_states if name not in states[state]]
            if missing:
                raise fail(
                    ("exits", i, "keep"),
                    f"{name!r} is not active in {', '.join(missing)}; a kept fixture must be active in every `from` state",
                )
        exits.append(
            Handover(
                to_sct=e.to_sct, conditions=conditions(("exits", i, "when"), e.when), dwell_s=e.dwell, from_states=from_states, keep=e.keep
            )
        )

    _check_goal_reachable(path, start, goal, transitions)
    return Sct(
        name=head.name,
        skill=head.skill,
        source=path,
        reference=head.reference,
        target=head.target,
        start=start,
        goal=goal,
        states=states,
        state_skills=state_skills,
        fixtures=fixtures,
        transitions=transitions,
        exits=tuple(exits),
    )


def _learned_path(path: Path, fixture: str, file: Path, data: _SctFile) -> LearnedPath:
    """The learned path file a path fixture names, checked whole and against the skills of the states the fixture acts in."""
    keys = ("fixtures", fixture, "learned_path")
    try:
        learned = load_learned_path(file)
    except AssetError as exc:
        raise SctError(f"{where(path, keys)} names {file}: {exc}") from None
    acting = [(f"in state {state!r}", table.skill or data.sct.skill) for state, table in data.states.items() if fixture in table.fixtures]
    for place, skill in acting or [(f"in SCT {data.sct.name!r}", data.sct.skill)]:
        if skill != learned.task:
            raise SctError(
                f"{where(path, keys)} names {file.name}, a path learned for task {learned.task!r}, but the fixture acts {place}, of skill {skill!r}; "
                f"name a path learned for {skill!r} or use the fixture in a {learned.task!r} state"
            )
    if max(learned.stiffness) <= 0.0:
        raise SctError(
            f"{where(path, keys)} names {file.name}, whose stiffness is 0 N/m at every waypoint: the fixture would render nothing"
        )
    return learned


def _check_goal_reachable(path: Path, start: str, goal: str, transitions: tuple[Transition, ...]) -> None:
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


def sct_set_names() -> list[str]:
    """Names of the shipped SCT sets (assets/sct)."""
    return assets.names("sct_set")


def sct_folder(name_or_path: str | Path = "dlr") -> Path:
    """The folder of an SCT set: a shipped one by name, or a folder holding benchmarks.toml by path."""
    return assets.locate("sct_set", name_or_path)


def load_benchmarks(name_or_path: str | Path = "dlr") -> dict[int, Benchmark]:
    """Every benchmark of an SCT set (shipped by name, or a folder by path), each SCT file checked whole."""
    folder = sct_folder(name_or_path)
    path = folder / "benchmarks.toml"
    data: _BenchmarksFile = read_file(_BenchmarksFile, path, kind="benchmark list", error=SctError)
    benchmarks: dict[int, Benchmark] = {}
    for key, entry in data.benchmark.items():
        if not key.isdigit() or int(key) < 1:
            raise SctError(
                f"{where(path, ('benchmark', key))} is not a benchmark number; benchmarks are numbered [benchmark.1], [benchmark.2], ..."
            )
        scts = tuple(
            load_sct(_sct_file(folder, data.base, name), known_scts=entry.sequence) for name in entry.sequence
        )  # hand-overs stay in the benchmark
        for name, sct in zip(entry.sequence, scts, strict=True):
            if sct.name != name:
                raise SctError(f"{sct.source.name}: [sct.name] is {sct.name!r} but the file is listed as {name!r} in benchmarks.toml")
        benchmarks[int(key)] = Benchmark(number=int(key), description=entry.description, sequence=scts, along_path=entry.along_path)
    return benchmarks


def _sct_file(folder: Path, base: Path | None, name: str) -> Path:
    """SCT `name`'s file: beside benchmarks.toml, else in the base set (a missing one is named where it was looked for)."""
    own = folder / f"{name}.toml"
    if own.is_file() or base is None:
        return own
    return base / f"{name}.toml"


def load_benchmark(number: int, name_or_path: str | Path = "dlr") -> Benchmark:
    """The SCT sequence of benchmark `number` in an SCT set (the whole set is loaded and checked)."""
    benchmarks = load_benchmarks(name_or_path)
    if number not in benchmarks:
        raise SctError(f"unknown benchmark {number!r}; benchmarks are: {', '.join(str(n) for n in benchmarks)}")
    return benchmarks[number]


# ------------------------------------------------------------------ fixture overrides
_TABLES: dict[FixtureKind, type] = {
    "attractive": _AttractiveTable,
    "repulsive": _RepulsiveTable,
    "path": _PathTable,
    "gripper_wall": _GripperWallTable,
}
_PARAMS: dict[FixtureKind, type] = {  # the fixture library's class each kind builds: the defaults of what a file leaves out
    "attractive": AttractiveParams,
    "repulsive": RepulsiveParams,
    "path": PathParams,
    "gripper_wall": GripperWallParams,
}
OVERRIDE_KEY = "<sct>.<fixture>.<parameter>"


@dataclass(frozen=True, kw_only=True)
class FixtureParameter:
    """A number of a benchmark's fixture that a trial may override, with the value it has and its declared range."""

    key: str  # "<sct>.<fixture>.<parameter>", e.g. "follow_path.path_guide.stiffness"
    value: float  # the SCT file's value, else the fixture library's default [unit]
    unit: str  # "-": dimensionless
    low: float | None  # the declared range [unit]; None: unbounded
    high: float | None
    low_open: bool  # the range is (low, high], not [low, high]
    declaration: Declaration = dataclasses.field(repr=False)  # the one declaration the value is checked against

    def check(self, value: object) -> float:
        """`value` as a float, or a ParameterError naming the key, the range, its unit and where a bound comes from."""
        try:
            check_value(value, self.declaration)
        except ParameterError as exc:
            raise ParameterError(f"fixture override {self.key!r} {exc.detail}") from None
        return float(value)  # type: ignore[arg-type]


def _fixture_parameters(sct: Sct, spec: FixtureSpec) -> dict[str, FixtureParameter]:
    """The numbers of a fixture table of this kind (fixtures/params.py declares them) that have a value for this spec."""
    defaults = {f.name: f.default for f in dataclasses.fields(_PARAMS[spec.kind])}
    found: dict[str, FixtureParameter] = {}
    for f in dataclasses.fields(_TABLES[spec.kind]):
        declared = declaration(_TABLES[spec.kind], f.name)
        if f.name in _NOT_PARAMETERS or declared.unit is None:
            continue
        value = spec.parameters.get(f.name, f.default)
        if value is None or value is dataclasses.MISSING:
            value = defaults.get(f.name)
        if value is None or value is dataclasses.MISSING:  # e.g. a path's height on the scene's curve: it sets nothing
            continue
        low, high = declared.limits()
        key = f"{sct.name}.{spec.name}.{f.name}"
        found[f.name] = FixtureParameter(
            key=key, value=float(value), unit=declared.unit, low=low, high=high, low_open=declared.low_open, declaration=declared
        )
    return found


def fixture_parameters(sct_set: str | Path, benchmark: int) -> dict[str, FixtureParameter]:
    """Every fixture number of a benchmark that a trial may override, by key, in the sequence's and the files' order."""
    chosen = load_benchmark(benchmark, sct_set)
    return {
        parameter.key: parameter
        for sct in chosen.sequence
        for spec in sct.fixtures.values()
        for parameter in _fixture_parameters(sct, spec).values()
    }


def check_fixture_overrides(benchmark: Benchmark, overrides: Mapping[str, object]) -> dict[str, float]:
    """The overrides as a plain dict of float, sorted by key; or one error naming the bad key or value and what is valid.

    Keys are ``"<sct>.<fixture>.<parameter>"``: an SCT of the benchmark's sequence, a fixture of that
    SCT, a number its kind takes (:func:`fixture_parameters`); a value must lie in the parameter's
    declared range.
    """
    checked: dict[str, float] = {}
    scts = {sct.name: sct for sct in benchmark.sequence}
    for key, value in overrides.items():
        parts = key.split(".") if isinstance(key, str) else []
        if len(parts) != 3 or not all(parts):
            raise ParameterError(
                f"fixture override key {key!r} is not {OVERRIDE_KEY!r} (three names joined by dots, e.g. 'follow_path.path_guide.stiffness')"
            )
        sct_name, fixture, name = parts
        if sct_name not in scts:
            hint = f" (the sequence of benchmark {benchmark.number}; fixture override {key!r}){did_you_mean(sct_name, scts)}"
            raise UnknownNameError("SCT", sct_name, list(scts), hint=hint)
        sct = scts[sct_name]
        if fixture not in sct.fixtures:
            hint = f" (of SCT {sct_name}; fixture override {key!r}){did_you_mean(fixture, sct.fixtures)}"
            raise UnknownNameError("fixture", fixture, list(sct.fixtures), hint=hint)
        spec = sct.fixtures[fixture]
        parameters = _fixture_parameters(sct, spec)
        if name not in parameters:
            hint = f" (of {spec.kind} fixture {fixture} in SCT {sct_name}; fixture override {key!r}){did_you_mean(name, parameters)}"
            raise UnknownNameError("parameter", name, list(parameters), hint=hint)
        checked[key] = parameters[name].check(value)
    return dict(sorted(checked.items()))


def with_fixture_overrides(benchmark: Benchmark, overrides: Mapping[str, float]) -> Benchmark:
    """The benchmark with the overrides (checked: :func:`check_fixture_overrides`) in its fixture specs; the same object when there are none.

    New frozen objects throughout (``dataclasses.replace``): the benchmark given and its SCTs and specs are left as they were.
    """
    checked = check_fixture_overrides(benchmark, overrides)
    if not checked:
        return benchmark
    by_fixture: dict[tuple[str, str], dict[str, float]] = {}
    for key, value in checked.items():
        sct_name, fixture, name = key.split(".")
        by_fixture.setdefault((sct_name, fixture), {})[name] = value

    def overridden(sct: Sct) -> Sct:
        if not any(sct_name == sct.name for sct_name, _ in by_fixture):
            return sct
        fixtures = {
            name: dataclasses.replace(spec, parameters={**spec.parameters, **by_fixture[sct.name, name]})
            if (sct.name, name) in by_fixture
            else spec
            for name, spec in sct.fixtures.items()
        }
        return dataclasses.replace(sct, fixtures=fixtures)

    return dataclasses.replace(benchmark, sequence=tuple(overridden(sct) for sct in benchmark.sequence))
