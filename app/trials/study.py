"""Study protocols with a synthetic cohort: `twinscope study --protocol paper`.

Use: :func:`plan_study` makes a :class:`StudyPlan` (subjects, their parameters and every trial's
spec), :func:`run_study` runs it on an :class:`~twinscope.app.trials.executor.Executor` into a trial store.

The ``paper`` protocol is paper 001's pilot study (Section 4.1): the subjects are split into a test
and a control group, half each (S01, S03, ... test; S02, S04, ... control); every subject does five
trials of benchmark one, then five of benchmark two. The test group feels the fixtures in trials
2-4 and not in trials 1 and 5; the control group never feels them (they are computed and recorded,
not rendered, as in the study).

Subjects differ and learn after the model in a cohort model file (the shipped
``assets/cohorts/dlr.toml``; an assumption: the file documents it, docs/calibration.md#cohort says
where it stands): a trainee preset drawn per subject, log-normal jitter on a few
:class:`~twinscope.app.operator.trainee.TraineeParameters`, and an exponential practice curve over
the trials, applied through ``TrialSpec.trainee_overrides``.

Reproducibility: every random choice comes from a ``numpy.random.Generator`` seeded from the study
seed (a subject's from ``SeedSequence([seed, 0, subject])``), and each trial's seed from
``SeedSequence([seed, 1, subject, benchmark, trial_index])``, so the trials do not depend on how many
workers run them or in which order. They run on the executor (:mod:`twinscope.app.trials.executor`,
Dask), which stores each trial as it comes back, so a crash loses only the trials in progress and
the same command resumes the study in its session.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np

from twinscope.app.operator.trainee import TraineeParameters, trainee_presets
from twinscope.app.trials.executor import Executor, RunResult, TrialJob, job_key
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialSpec
from twinscope.app.trials.workload import rate_scripted_trials
from twinscope.app.trials.workload_scales import WorkloadScale, require_scale
from twinscope.scope.sct import load_benchmarks
from twinscope.twin.config import check_ranges, declaration, field_names, parameter, read_asset
from twinscope.twin.errors import ParameterError, TwinscopeError, UnknownNameError
from twinscope.twin.scene import load_scene

__all__ = [
    "PROTOCOLS",
    "CohortLearning",
    "CohortModel",
    "CohortSubjects",
    "PlannedTrial",
    "StudyError",
    "StudyPlan",
    "SyntheticSubject",
    "draw_subject",
    "load_cohort",
    "plan_study",
    "run_study",
    "study_jobs",
    "trial_seed",
]

PROTOCOLS = ("paper", "policies")  # policies: app/trials/policy_study.py
TRIALS_PER_BENCHMARK = 5
ASSISTED_TRIALS = (2, 3, 4)  # test group only
LEARNING_MODEL = (
    "p = p_subject * (1 + gain * (1 - exp(-P / tau_trials))), P = trials done before this one in the protocol "
    "(benchmark one's five, then benchmark two's), a trial under assistance of level a counting 1 + guidance_transfer * a "
    "(a: the rendered path stiffness over the paper's; 0 unassisted); values clipped to the parameter's valid range. "
    "The guidance hypothesis: assistance lowers deviation while it is on (the fixtures do that, in the physics), and "
    "practice under it transfers to unassisted trials by guidance_transfer (negative: reliance on the guidance slows the "
    "learning that transfers). An assumption, not a measurement."
)
SUBJECT_MODEL = "a trainee preset drawn with the given weights; each jittered parameter times exp(sigma * z), z ~ N(0, 1), once per subject"

Group = Literal["test", "control"]


class StudyError(TwinscopeError):
    """A study was asked for with values that cannot make one, or its trials could not be run."""


# --- the cohort model ------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class CohortSubjects:
    """``[subjects]``: the trainee presets subjects are drawn from, with their weights."""

    presets: tuple[str, ...] = parameter(min_items=1)  # presets of the shipped trainee preset file
    weights: tuple[float, ...] = parameter("-", 0.0)  # one per preset, not all zero

    def __post_init__(self) -> None:
        check_ranges(self)
        for preset in self.presets:
            if preset not in trainee_presets():
                raise ParameterError(
                    f"has {preset!r}; valid choices are: {', '.join(trainee_presets())}", owner="CohortSubjects", field="presets"
                )
        if len(self.weights) != len(self.presets) or sum(self.weights) <= 0.0:
            raise ParameterError(
                f"must be one non-negative number per preset ({len(self.presets)}), not all zero; got {list(self.weights)}",
                owner="CohortSubjects",
                field="weights",
            )


@dataclass(frozen=True, kw_only=True)
class CohortLearning:
    """``[learning]``: how practice changes a subject (LEARNING_MODEL)."""

    tau_trials: float = parameter("trials", 0.0, low_open=True)  # practice for 63 % of the gain
    guidance_transfer: float = parameter("-", -1.0, 1.0)  # practice an assisted trial adds per unit of assistance level
    gain: dict[str, float] = parameter("-", -0.95, 5.0)  # trainee parameter -> relative change at full practice

    def __post_init__(self) -> None:
        check_ranges(self)
        _check_trainee_parameters(self.gain, "CohortLearning", "gain")


def _check_trainee_parameters(values: Mapping[str, float], owner: str, field: str) -> None:
    valid = field_names(TraineeParameters)
    for name in values:
        if name not in valid:
            raise ParameterError(
                f"is not a trainee parameter; trainee parameters are: {', '.join(valid)}", owner=owner, field=f"{field}.{name}"
            )


@dataclass(frozen=True, kw_only=True)
class CohortModel:
    """How synthetic subjects differ and learn (a cohort model file, ``assets/cohorts/dlr.toml``); an assumption."""

    subjects: CohortSubjects
    jitter: dict[str, float] = parameter("-", 0.0, 1.0)  # trainee parameter -> sigma of the log-normal factor
    learning: CohortLearning

    def __post_init__(self) -> None:
        check_ranges(self)
        _check_trainee_parameters(self.jitter, "CohortModel", "jitter")

    def learning_factor(self, name: str, practice: float) -> float:
        """Multiplier of parameter `name` after `practice` trials' worth of practice [-]."""
        return 1.0 + self.learning.gain.get(name, 0.0) * (1.0 - math.exp(-practice / self.learning.tau_trials))

    def practice_of(self, assistance: float) -> float:
        """Trials' worth of practice one trial under assistance of level `assistance` (0: none, 1: the paper's) gives."""
        return 1.0 + self.learning.guidance_transfer * assistance

    def trainee_overrides(self, subject: SyntheticSubject, practice: float) -> dict[str, float]:
        """The subject's trainee parameters after `practice` trials' worth of practice, each within its valid range."""
        ranges = _parameter_ranges()
        overrides = {name: _clip(value * self.learning_factor(name, practice), ranges[name]) for name, value in subject.parameters.items()}
        TraineeParameters.from_preset(subject.preset, overrides)  # every value valid before anything runs
        return overrides

    def as_table(self) -> dict[str, Any]:
        """The model as plain data (stored with each subject, printed in reports)."""
        return {
            "subject_model": SUBJECT_MODEL,
            "learning_model": LEARNING_MODEL,
            "presets": list(self.subjects.presets),
            "weights": list(self.subjects.weights),
            "jitter_sigma": dict(self.jitter),
            "tau_trials": self.learning.tau_trials,
            "guidance_transfer": self.learning.guidance_transfer,
            "gain": dict(self.learning.gain),
        }


@cache
def load_cohort(name_or_path: str | Path = "dlr") -> CohortModel:
    """A shipped cohort model by name (``dlr``) or a cohort model file by path; checked whole."""
    return read_asset(CohortModel, "cohort", name_or_path)


# --- the plan ------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SyntheticSubject:
    name: str  # S01, S02, ...
    index: int  # 0-based
    group: Group
    preset: str
    jitter_factors: dict[str, float]
    parameters: dict[str, float]  # the subject's own values of the jittered and learned parameters, before practice

    def as_table(self) -> dict[str, Any]:
        """What the store keeps with the subject."""
        return {"preset": self.preset, "jitter_factors": self.jitter_factors, "parameters": self.parameters}


@dataclass(frozen=True, kw_only=True)
class PlannedTrial:
    subject: SyntheticSubject
    trial_index: int  # 1..5 within its benchmark
    practice: float  # trials' worth of practice before this one
    spec: TrialSpec


@dataclass(frozen=True, kw_only=True)
class StudyPlan:
    protocol: str
    seed: int
    cohort: CohortModel
    subjects: tuple[SyntheticSubject, ...]
    trials: tuple[PlannedTrial, ...]  # in protocol order per subject
    workload: WorkloadScale = "ows"  # the scale the trials' modelled ratings are on (the paper's: ows)


def _parameter_ranges() -> dict[str, tuple[float | None, float | None]]:
    declarations = {name: declaration(TraineeParameters, name) for name in field_names(TraineeParameters)}
    return {name: d.limits() for name, d in declarations.items() if d.unit is not None}


def _clip(value: float, bounds: tuple[float | None, float | None]) -> float:
    low, high = bounds
    if high is not None:
        value = min(value, high)
    if low is not None:
        value = max(value, low)
    return value


def draw_subject(index: int, seed: int, cohort: CohortModel) -> SyntheticSubject:
    """Subject `index` of a cohort drawn with `seed`: its preset and jittered parameters (the same whatever else is drawn)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0, index]))
    weights = np.asarray(cohort.subjects.weights, dtype=float)
    preset = cohort.subjects.presets[int(rng.choice(len(cohort.subjects.presets), p=weights / weights.sum()))]
    base = TraineeParameters.from_preset(preset)
    ranges = _parameter_ranges()
    factors = {name: float(math.exp(sigma * rng.standard_normal())) for name, sigma in sorted(cohort.jitter.items())}
    names = sorted({*cohort.jitter, *cohort.learning.gain})
    parameters = {name: _clip(getattr(base, name) * factors.get(name, 1.0), ranges[name]) for name in names}
    return SyntheticSubject(
        name=f"S{index + 1:02d}",
        index=index,
        group="test" if index % 2 == 0 else "control",
        preset=preset,
        jitter_factors=factors,
        parameters=parameters,
    )


def trial_seed(seed: int, subject_index: int, benchmark: int, trial_index: int) -> int:
    """The seed of one trial of a study (a 32-bit integer)."""
    return int(np.random.SeedSequence([seed, 1, subject_index, benchmark, trial_index]).generate_state(1)[0])


def plan_study(
    protocol: str,
    *,
    subjects: int,
    seed: int,
    time_limit_s: float | None = None,
    scene: str = "dlr",
    sct: str | None = None,
    cohort: CohortModel | None = None,
    workload: WorkloadScale = "ows",
) -> StudyPlan:
    """Every trial of a study, with its trainee parameters and seed; nothing runs yet.

    The trials run on `scene` (a name or a path) with its SCT set (or `sct`), every benchmark of the
    set in its order (the paper's: benchmark one's five trials, then benchmark two's). Each trial
    gets a modelled workload rating on `workload` (ows or nasa-tlx; :mod:`twinscope.app.trials.workload`).
    """
    workload = require_scale(workload)
    if protocol not in PROTOCOLS:
        raise UnknownNameError("protocol", protocol, PROTOCOLS)
    if protocol == "policies":
        raise StudyError("the policies protocol is planned round by round: twinscope.app.trials.policy_study.plan_policy_study")
    if isinstance(subjects, bool) or not isinstance(subjects, int) or subjects < 2 or subjects % 2:
        raise StudyError(
            f"the paper protocol splits subjects into two equal groups: --subjects must be an even number >= 2, got {subjects!r}"
        )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"seed must be a non-negative integer, got {seed!r}")
    cohort = cohort or load_cohort()
    benchmarks = sorted(load_benchmarks(sct if sct is not None else load_scene(scene).info.sct))
    people = tuple(draw_subject(i, seed, cohort) for i in range(subjects))
    trials = []
    for subject in people:
        practice = 0.0
        for benchmark in benchmarks:
            for trial_index in range(1, TRIALS_PER_BENCHMARK + 1):
                assist = subject.group == "test" and trial_index in ASSISTED_TRIALS
                overrides = cohort.trainee_overrides(subject, practice)
                spec = TrialSpec(
                    benchmark=benchmark,
                    assist=assist,
                    trainee=subject.preset,
                    seed=trial_seed(seed, subject.index, benchmark, trial_index),
                    time_limit_s=time_limit_s,
                    trainee_overrides=overrides,
                    scene=scene,
                    sct=sct,
                )
                trials.append(PlannedTrial(subject=subject, trial_index=trial_index, practice=practice, spec=spec))
                practice += cohort.practice_of(1.0 if assist else 0.0)
    return StudyPlan(protocol=protocol, seed=seed, cohort=cohort, subjects=people, trials=tuple(trials), workload=workload)


# --- running -------------------------------------------------------------------------------------


def study_jobs(plan: StudyPlan) -> tuple[str, tuple[TrialJob, ...]]:
    """The study's run key and its trials as jobs, benchmark two's longer trials first (so no worker is left with a long one at the end)."""
    head = {
        "protocol": plan.protocol,
        "seed": plan.seed,
        "subjects": len(plan.subjects),
        "cohort": plan.cohort.as_table(),
        "trials": [asdict(trial.spec) for trial in plan.trials],
    }
    if plan.workload != "ows":  # another scale is another session; an OWS study keeps the key it had before scales existed
        head["workload"] = plan.workload
    run_key = "study-" + hashlib.sha256(json.dumps(head, sort_keys=True, default=str).encode()).hexdigest()[:40]
    jobs = [
        TrialJob(
            key=job_key(run_key, trial.spec, subject=trial.subject.name, trial_index=trial.trial_index),
            spec=trial.spec,
            subject=trial.subject.name,
            trial_index=trial.trial_index,
            extra={
                "subject": trial.subject.name,
                "group": trial.subject.group,
                "trial_index": trial.trial_index,
                "practice": trial.practice,
                "trainee_overrides": dict(trial.spec.trainee_overrides),
            },
        )
        for trial in sorted(plan.trials, key=lambda trial: -trial.spec.benchmark)
    ]
    return run_key, tuple(jobs)


def run_study(plan: StudyPlan, store_folder: Path, executor: Executor, *, progress: TextIO | None = None) -> RunResult:
    """Run every trial of `plan` not yet stored on `executor` into its session of the store (found by the plan's key, else new).

    A progress line goes to `progress` (e.g. ``sys.stderr``) when given; a stop signal ends the run as
    :meth:`Executor.run` says, and the same command later resumes it. Every stored trial then gets its
    modelled workload rating on the plan's scale (synthetic; :func:`rate_scripted_trials`).
    """
    run_key, jobs = study_jobs(plan)
    with TrialStore.open(store_folder) as store:
        session_id = store.session_of_run(run_key)
        if session_id is None:
            session_id = store.create_session(
                f"study {plan.protocol}: {len(plan.subjects)} subjects, seed {plan.seed}", "simulated", run_key=run_key,
                spec={"protocol": plan.protocol, "subjects": len(plan.subjects), "seed": plan.seed, "workload": plan.workload},
                workload_scale=plan.workload,
            )  # fmt: skip
        subject_ids = {}
        for subject in plan.subjects:
            known = store.subject_id(session_id, subject.name)
            table = {"protocol": plan.protocol, "study_seed": plan.seed, **subject.as_table(), "cohort_model": plan.cohort.as_table()}
            subject_ids[subject.name] = known if known is not None else store.add_subject(session_id, subject.name, subject.group, table)
        result = executor.run(jobs, store, session_id, subject_ids=subject_ids, progress=progress)
        rate_scripted_trials(store, session_id)
        return result
