"""Parameter sweeps: `twinscope sweep SPEC.toml`, every trial of a grid (or a list) of fixture parameters.

A sweep spec (docs/guide.md#sweeps; ``examples/path_stiffness_sweep.toml``) names the scene and
its SCT set, the benchmark, the trainee presets or a cohort, the assistance (``assist = ["on", "off"]``),
the seeds, and the fixture parameters to vary: ``[grid."<sct>.<fixture>.<parameter>"]`` with
``values = [...]`` or ``from`` / ``to`` / ``steps`` (every combination of the grid's axes), or
``[[cells]]`` tables listing the cells one by one. It is read and checked whole by
:func:`load_sweep` before anything runs: unknown keys, empty axes, parameters of no fixture or out of
their declared range, unknown presets each give one message naming the key and what is valid.

Each trial of the plan runs one cell for one trainee (a preset, or a cohort's subject) and one seed.
The seeds are shared by every cell and trainee (common random numbers: a seed's trainee draws the
same noise whatever the fixture does), so two cells differ only by what was swept. The trials run
seed by seed over the whole grid, so a stopped sweep's trials cover every cell.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np

from twinscope.app.operator.trainee import trainee_presets
from twinscope.app.trials import TIME_LIMIT_MAX_S
from twinscope.app.trials.executor import Executor, RunResult, TrialJob, job_key
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.study import SyntheticSubject, draw_subject, load_cohort
from twinscope.app.trials.trial import TrialSpec
from twinscope.scope.sct import fixture_parameters, load_benchmarks
from twinscope.twin import assets
from twinscope.twin.config import check_ranges, parameter, read_file
from twinscope.twin.errors import AssetError, UnknownNameError
from twinscope.twin.scene import load_scene

__all__ = ["ASSIST", "SweepAxis", "SweepCell", "SweepError", "SweepPlan", "SweepSpec", "load_sweep", "run_sweep"]

ASSIST = "assist"  # the name of the assistance axis among the swept parameters
SEEDS_MAX = 100_000
Assist = Literal["on", "off"]


class SweepError(AssetError):
    """A sweep spec that cannot make a sweep; the message names the key and what is valid."""


@dataclass(frozen=True, kw_only=True)
class SweepAxis:
    """``[grid."<sct>.<fixture>.<parameter>"]``: the values `values`, or `steps` evenly spaced from `start` to `stop`."""

    values: tuple[float, ...] | None = None
    start: float | None = parameter(key="from", default=None)
    stop: float | None = parameter(key="to", default=None)
    steps: int | None = parameter("-", 2, 10_000, default=None)

    def __post_init__(self) -> None:
        check_ranges(self)
        ranged = (self.start, self.stop, self.steps)
        if self.values is not None and any(v is not None for v in ranged):
            raise SweepError("give either values = [...] or from, to and steps, not both")
        if self.values is None and any(v is None for v in ranged):
            raise SweepError("give values = [...], or all of from, to and steps (steps >= 2)")
        if self.values is not None and not self.values:
            raise SweepError("values is empty: a swept parameter needs at least one value")

    def points(self) -> tuple[float, ...]:
        if self.values is not None:
            return tuple(float(v) for v in self.values)
        assert self.start is not None and self.stop is not None and self.steps is not None
        return tuple(float(v) for v in np.linspace(self.start, self.stop, self.steps))


@dataclass(frozen=True, kw_only=True)
class SweepCell:
    """``[[cells]]``: one cell given whole: its fixture parameters and (optionally) its assistance."""

    parameters: dict[str, float] = field(default_factory=dict)
    assist: Assist | None = None


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A sweep spec file, as read (names resolved, nothing checked against the scene yet)."""

    name: str
    benchmark: int = parameter("-", 1, 1000)
    scene: str = "dlr"  # a shipped scene's name or a scene file's path (relative to the spec file)
    sct: str | None = None  # an SCT set's name or folder (default: the scene's)
    time_limit_s: float | None = parameter("s", 0.0, TIME_LIMIT_MAX_S, low_open=True, default=None)
    trainees: tuple[str, ...] = ()  # trainee presets; or a cohort:
    cohort: str | None = None  # a cohort model by name or path (assets/cohorts): subjects drawn from it
    subjects: int | None = parameter("-", 1, 10_000, default=None)
    cohort_seed: int = parameter("-", 0, 2**32 - 1, default=0)  # the subjects' draw
    assist: tuple[Assist, ...] = ("on",)  # the assistance policies swept: "on" renders the fixtures, "off" records them only
    seeds: int = parameter("-", 1, SEEDS_MAX)  # trials per cell and trainee, with seeds first_seed, first_seed + 1, ...
    first_seed: int = parameter("-", 0, 2**32 - 1 - SEEDS_MAX, default=0)
    grid: dict[str, SweepAxis] = field(default_factory=dict)
    cells: tuple[SweepCell, ...] = ()


@dataclass(frozen=True, kw_only=True)
class SweepPlan:
    """A checked sweep: its spec as plain data, its key, the swept parameters and every trial's job."""

    source: Path
    spec: dict[str, Any]  # the spec file's content, names resolved (stored with the session)
    run_key: str
    swept: tuple[str, ...]  # fixture parameter keys, then "assist" when it varies
    cells: tuple[dict[str, Any], ...]  # each cell's values of the swept parameters
    subjects: tuple[SyntheticSubject, ...]  # a cohort's subjects (none: presets)
    jobs: tuple[TrialJob, ...]

    @property
    def name(self) -> str:
        return str(self.spec["name"])


def _fail(path: Path, keys: str, detail: str) -> SweepError:
    return SweepError(f"{path.name}: [{keys}] {detail}")


def load_sweep(path: Path | str) -> SweepPlan:
    """Read, check and plan the sweep spec at `path`; nothing runs yet."""
    path = Path(path).resolve()
    spec: SweepSpec = read_file(SweepSpec, path, kind="sweep spec", error=SweepError)
    scene = spec.scene if assets.is_name(spec.scene) else str((path.parent / spec.scene).resolve())
    sct = spec.sct if spec.sct is None or assets.is_name(spec.sct) else str((path.parent / spec.sct).resolve())
    load_scene(scene)
    sct_set = sct if sct is not None else load_scene(scene).info.sct
    benchmarks = load_benchmarks(sct_set)
    if spec.benchmark not in benchmarks:
        raise UnknownNameError("benchmark", str(spec.benchmark), [str(n) for n in benchmarks], hint=f" (in {path.name})")
    if bool(spec.trainees) == (spec.cohort is not None):
        raise _fail(path, "trainees", "give the trainee presets (trainees = [...]) or a cohort (cohort = NAME, subjects = N), one of them")
    for preset in spec.trainees:
        if preset not in trainee_presets():
            raise _fail(path, "trainees", f"has {preset!r}; valid choices are: {', '.join(trainee_presets())}")
    if spec.cohort is not None and spec.subjects is None:
        raise _fail(path, "subjects", "a cohort needs the number of subjects to draw (subjects = N)")
    if spec.cohort is None and spec.subjects is not None:
        raise _fail(path, "subjects", "is for a cohort (cohort = NAME); with trainee presets leave it out")
    if not spec.assist:
        raise _fail(path, "assist", 'is empty: give "on", "off" or both')
    if spec.grid and spec.cells:
        raise _fail(path, "cells", "give a [grid] or [[cells]], not both")
    valid = fixture_parameters(sct_set, spec.benchmark)

    def check(keys: str, name: str, value: float) -> None:
        if name not in valid:
            raise _fail(
                path, keys, f"{name!r} is not a fixture parameter of benchmark {spec.benchmark}; valid ones are: {', '.join(valid)}"
            )
        p = valid[name]
        if not ((p.low is None or value >= p.low) and (p.high is None or value <= p.high)):
            raise _fail(path, keys, f"{name} = {value!r} is outside its range [{p.low}, {p.high}] {p.unit}")

    axes: list[tuple[str, tuple[Any, ...]]] = []
    for name, axis in spec.grid.items():
        points = axis.points()
        for value in points:
            check(f'grid."{name}"', name, value)
        axes.append((name, points))
    cells: list[dict[str, Any]]
    if spec.cells:
        cells = []
        for n, given in enumerate(spec.cells):
            for name, value in given.parameters.items():
                check(f"cells.{n}.parameters", name, value)
            cells.append({**given.parameters, ASSIST: given.assist or spec.assist[0]})
        fixture_keys = tuple(dict.fromkeys(name for given in spec.cells for name in given.parameters))
        if len(spec.assist) > 1:
            raise _fail(path, "assist", "with [[cells]], give each cell's assist in the cell")
    else:
        axes.append((ASSIST, tuple(spec.assist)))
        cells = [dict(zip([name for name, _ in axes], values, strict=True)) for values in itertools.product(*(p for _, p in axes))]
        fixture_keys = tuple(name for name, _ in axes if name != ASSIST)
    varies_assist = len({cell[ASSIST] for cell in cells}) > 1
    swept = fixture_keys + ((ASSIST,) if varies_assist else ())
    plain = {**asdict(spec), "scene": scene, "sct": sct}
    run_key = "sweep-" + hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()[:40]
    subjects: tuple[SyntheticSubject, ...] = ()
    trainees: list[tuple[str, SyntheticSubject | None]]
    if spec.cohort is not None:
        cohort = load_cohort(spec.cohort if assets.is_name(spec.cohort) else (path.parent / spec.cohort).resolve())
        assert spec.subjects is not None
        subjects = tuple(draw_subject(i, spec.cohort_seed, cohort) for i in range(spec.subjects))
        trainees = [(subject.preset, subject) for subject in subjects]
    else:
        trainees = [(preset, None) for preset in spec.trainees]
    jobs = []
    for index, cell in enumerate(cells):
        overrides = {name: float(cell[name]) for name in fixture_keys if name in cell}
        for preset, subject in trainees:
            for seed_index in range(spec.seeds):
                trial = TrialSpec(
                    benchmark=spec.benchmark,
                    assist=cell[ASSIST] == "on",
                    trainee=preset,
                    seed=spec.first_seed + seed_index,
                    scene=scene,
                    sct=sct,
                    time_limit_s=spec.time_limit_s,
                    trainee_overrides=dict(subject.parameters) if subject is not None else {},
                    fixture_overrides=overrides,
                )
                subject_name = subject.name if subject is not None else None
                labels = {
                    "name": spec.name,
                    "swept": list(swept),
                    "parameters": {name: cell[name] if name != ASSIST else cell[ASSIST] == "on" for name in swept},
                    "preset": preset,
                    "subject": subject_name,
                    "seed_index": seed_index,
                    "cell": index,
                }
                jobs.append(
                    TrialJob(
                        key=job_key(run_key, trial, cell=index, subject=subject_name),
                        spec=trial,
                        subject=subject_name,
                        extra={"sweep": labels},
                    )
                )
    jobs.sort(key=lambda job: job.extra["sweep"]["seed_index"])  # seed by seed over every cell: a partial run covers the whole grid
    return SweepPlan(source=path, spec=plain, run_key=run_key, swept=swept, cells=tuple(cells), subjects=subjects, jobs=tuple(jobs))


def run_sweep(plan: SweepPlan, store_folder: Path, executor: Executor, *, progress: TextIO | None = None) -> RunResult:
    """Run the plan's trials not yet stored into its session of the store (found by the plan's key, else new)."""
    with TrialStore.open(store_folder) as store:
        session_id = store.session_of_run(plan.run_key)
        if session_id is None:
            session_id = store.create_session(
                f"sweep {plan.name}: {len(plan.cells)} cells, {len(plan.jobs)} trials", "simulated", run_key=plan.run_key, spec=plan.spec
            )
        subject_ids = {}
        for subject in plan.subjects:
            known = store.subject_id(session_id, subject.name)
            subject_ids[subject.name] = (
                known if known is not None else store.add_subject(session_id, subject.name, None, subject.as_table())
            )
        return executor.run(plan.jobs, store, session_id, subject_ids=subject_ids, progress=progress)
