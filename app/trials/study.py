"""Study protocols with a synthetic cohort: `twinscope study --protocol paper`.

Use: :func:`plan_study` makes a :class:`StudyPlan` (subjects, their parameters and every trial's
spec), :func:`run_study` runs it in worker processes into a trial store.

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
worker processes run them or in which order. Each worker opens its own trial store and commits each
trial in one transaction when it ends, so a crash loses only the trials in progress.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
import time
from collections import deque
from collections.abc import Mapping
from contextlib import suppress
from dataclasses import dataclass
from functools import cache
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as connection_wait
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np

from twinscope.app import stops
from twinscope.app.operator.trainee import TraineeParameters, trainee_presets
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialSpec, run_and_store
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
    "ProgressBar",
    "StudyError",
    "StudyPlan",
    "StudyResult",
    "SyntheticSubject",
    "load_cohort",
    "plan_study",
    "run_study",
    "trial_seed",
]

PROTOCOLS = ("paper",)
TRIALS_PER_BENCHMARK = 5
ASSISTED_TRIALS = (2, 3, 4)  # test group only
LEARNING_MODEL = (
    "p = p_subject * (1 + gain * (1 - exp(-P / tau_trials))), P = trials done before this one in the protocol "
    "(benchmark one's five, then benchmark two's), an assisted trial counting 1 + assisted_bonus; values clipped "
    "to the parameter's valid range. An assumption, not a measurement."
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
    assisted_bonus: float = parameter("-", 0.0)  # extra practice credited for an assisted trial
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

    def as_table(self) -> dict[str, Any]:
        """The model as plain data (stored with each subject, printed in reports)."""
        return {
            "subject_model": SUBJECT_MODEL,
            "learning_model": LEARNING_MODEL,
            "presets": list(self.subjects.presets),
            "weights": list(self.subjects.weights),
            "jitter_sigma": dict(self.jitter),
            "tau_trials": self.learning.tau_trials,
            "assisted_bonus": self.learning.assisted_bonus,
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


def _draw_subject(index: int, seed: int, cohort: CohortModel) -> SyntheticSubject:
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
) -> StudyPlan:
    """Every trial of a study, with its trainee parameters and seed; nothing runs yet.

    The trials run on `scene` (a name or a path) with its SCT set (or `sct`), every benchmark of the
    set in its order (the paper's: benchmark one's five trials, then benchmark two's).
    """
    if protocol not in PROTOCOLS:
        raise UnknownNameError("protocol", protocol, PROTOCOLS)
    if isinstance(subjects, bool) or not isinstance(subjects, int) or subjects < 2 or subjects % 2:
        raise StudyError(
            f"the paper protocol splits subjects into two equal groups: --subjects must be an even number >= 2, got {subjects!r}"
        )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise StudyError(f"seed must be a non-negative integer, got {seed!r}")
    cohort = cohort or load_cohort()
    benchmarks = sorted(load_benchmarks(sct if sct is not None else load_scene(scene).info.sct))
    ranges = _parameter_ranges()
    people = tuple(_draw_subject(i, seed, cohort) for i in range(subjects))
    trials = []
    for subject in people:
        practice = 0.0
        for benchmark in benchmarks:
            for trial_index in range(1, TRIALS_PER_BENCHMARK + 1):
                assist = subject.group == "test" and trial_index in ASSISTED_TRIALS
                overrides = {
                    name: _clip(value * cohort.learning_factor(name, practice), ranges[name]) for name, value in subject.parameters.items()
                }
                TraineeParameters.from_preset(subject.preset, overrides)  # every value valid before anything runs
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
                practice += 1.0 + (cohort.learning.assisted_bonus if assist else 0.0)
    return StudyPlan(protocol=protocol, seed=seed, cohort=cohort, subjects=people, trials=tuple(trials))


# --- running -------------------------------------------------------------------------------------


def _run_planned(store_folder: Path, session_id: int, subject_id: int, trial: PlannedTrial) -> dict[str, Any]:
    """Worker: one planned trial into the store (each worker process opens its own)."""
    extra = {
        "subject": trial.subject.name,
        "group": trial.subject.group,
        "trial_index": trial.trial_index,
        "practice": trial.practice,
        "trainee_overrides": dict(trial.spec.trainee_overrides),
    }
    with TrialStore.open(store_folder) as store:
        summary = run_and_store(store, session_id, subject_id, trial.spec, trial_index=trial.trial_index, extra=extra, stop=stops.reason)
    return {key: summary[key] for key in ("trial_id", "outcome", "duration_s", "wall_time_s")}


class ProgressBar:
    """Plain-text progress on a terminal stream: trials done / total, elapsed time, ETA."""

    def __init__(self, total: int, stream: TextIO, width: int = 30) -> None:
        self.total = total
        self.stream = stream
        self.width = width
        self.start = time.monotonic()
        self._redraw = stream.isatty()
        self.update(0)

    @staticmethod
    def _clock(seconds: float) -> str:
        minutes, secs = divmod(round(seconds), 60)
        return f"{minutes}m{secs:02d}s"

    def update(self, done: int) -> None:
        elapsed = time.monotonic() - self.start
        filled = self.width * done // max(self.total, 1)
        eta = self._clock(elapsed / done * (self.total - done)) if done else "?"
        line = f"[{'#' * filled}{'.' * (self.width - filled)}] {done}/{self.total} trials, {self._clock(elapsed)} elapsed, ETA {eta}"
        if self._redraw:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._redraw:
            self.stream.write("\n")
            self.stream.flush()


@dataclass(frozen=True, kw_only=True)
class StudyResult:
    session_id: int
    trials: int
    outcomes: dict[str, int]  # outcome -> count of stored trials
    failed: tuple[str, ...]  # trials that raised, in words
    wall_time_s: float
    stopped: stops.Stop | None = None  # the stop signal that ended the study early (None: it ran to its end)
    aborted_by_stop: int = 0  # trials running at the stop, stored as aborted
    not_started: int = 0  # trials the stop left unrun (or, killed after STOP_GRACE_S, unstored)


POLL_S = 0.05  # [s] the parent's wait for a result between checks of the stop flag and the workers
STOP_GRACE_S = 1.5  # [s] after a stop, the workers' time to store their aborted trials and end before they are killed

_Task = tuple[int, int, PlannedTrial]  # (index in the plan, subject id, trial)
_Result = tuple[int, dict[str, Any] | None, str | None]  # (index, what _run_planned returned, or the error in words)


def _work(store_folder: Path, session_id: int, channel: Connection) -> None:
    """Worker process: a planned trial from `channel`, its result back, until None, the parent's end or a stop signal.

    It ends with its parent (:func:`stops.end_with_parent`). A stop signal while it waits ends it; during
    a trial it aborts the trial, which is stored as aborted, and the worker ends without taking another.
    """
    stops.end_with_parent()
    stops.install()
    while stops.received() is None:
        try:
            task: _Task | None = channel.recv()
        except EOFError:  # the parent is gone
            break
        if task is None:
            break
        index, subject_id, trial = task
        try:
            result = _run_planned(store_folder, session_id, subject_id, trial)
        except Exception as exc:  # one broken trial does not stop the study; it is named at the end
            reply: _Result = (index, None, f"{type(exc).__name__}: {exc}")
        else:
            reply = (index, result, None)
        try:
            channel.send(reply)
        except OSError:  # the parent is gone; the trial is stored
            break
    channel.close()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # without the interpreter's teardown (numba, PyBullet: about a second); nothing is left to clean up


class _Workers:
    """The study's worker processes (spawned: no forked PyBullet / BLAS state), one trial in flight per worker."""

    def __init__(self, count: int, store_folder: Path, session_id: int) -> None:
        context = multiprocessing.get_context("spawn")
        self.processes: list[multiprocessing.process.BaseProcess] = []
        self.process_of: dict[Connection, multiprocessing.process.BaseProcess] = {}
        self.idle: list[Connection] = []
        self.busy: dict[Connection, int] = {}  # channel -> the index of the trial it runs
        with stops.blocked():  # a worker holds the stop signals back until its handlers are in
            for n in range(count):
                ours, theirs = context.Pipe()
                process = context.Process(
                    target=_work, args=(store_folder, session_id, theirs), name=f"twinscope-study-{n + 1}", daemon=True
                )
                process.start()
                theirs.close()
                self.processes.append(process)
                self.process_of[ours] = process
                self.idle.append(ours)

    def give(self, task: _Task) -> bool:
        """`task` to an idle worker; False if none is idle."""
        while self.idle:
            channel = self.idle.pop()
            try:
                channel.send(task)
            except OSError:  # it died idle: its end shows in wait()
                continue
            self.busy[channel] = task[0]
            return True
        return False

    def wait(self, timeout_s: float) -> list[tuple[int, _Result | None]]:
        """(trial index, result) of the workers that answered within `timeout_s`; None: the worker ended without one."""
        answers: list[tuple[int, _Result | None]] = []
        for channel in connection_wait(list(self.busy), timeout=timeout_s):
            assert isinstance(channel, Connection)
            index = self.busy.pop(channel)
            try:
                answers.append((index, channel.recv()))
                self.idle.append(channel)
            except (EOFError, OSError):
                answers.append((index, None))
        return answers

    def forward(self, stop: stops.Stop) -> None:
        """The stop signal on to the workers still running (a Ctrl-C at a terminal reached them already; once more is harmless)."""
        for process in self.processes:
            if process.pid is not None and process.is_alive():
                with suppress(ProcessLookupError):
                    os.kill(process.pid, stop.signal)

    def end(self, deadline: float) -> None:
        """Every worker ended: an idle one told to (None), a busy one sent SIGTERM (its trial is stored as aborted),
        each joined if it ends before `deadline` (time.monotonic), else killed."""
        for channel in self.idle:
            with suppress(OSError):
                channel.send(None)
        for channel in self.busy:
            self.process_of[channel].terminate()
        for process in self.processes:
            process.join(timeout=max(0.0, deadline - time.monotonic()))
        for process in self.processes:
            if process.is_alive():
                process.kill()
                process.join(timeout=5.0)
        for channel in (*self.idle, *self.busy):
            channel.close()


def run_study(plan: StudyPlan, store_folder: Path, *, workers: int | None = None, progress: TextIO | None = None) -> StudyResult:
    """Run every trial of `plan` in `workers` processes (default: one per core) into the trial store.

    A progress bar goes to `progress` (e.g. ``sys.stderr``) when given. On SIGINT or SIGTERM (with
    :func:`stops.install` in this process) the signal goes on to the workers: their running trials
    end aborted and are stored so, queued trials do not start, and the result says so (``stopped``);
    the bar is closed and not drawn again. A worker still running STOP_GRACE_S after the stop is killed.
    """
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise StudyError(f"--workers must be a positive integer, got {workers!r}")
    start = time.monotonic()
    with TrialStore.open(store_folder) as store:
        session_id = store.create_session(f"study {plan.protocol}: {len(plan.subjects)} subjects, seed {plan.seed}", "simulated")
        subject_ids = {}
        for subject in plan.subjects:
            subject_ids[subject.name] = store.add_subject(
                session_id,
                subject.name,
                subject.group,
                {
                    "protocol": plan.protocol,
                    "study_seed": plan.seed,
                    "preset": subject.preset,
                    "jitter_factors": subject.jitter_factors,
                    "parameters": subject.parameters,
                    "cohort_model": plan.cohort.as_table(),
                },
            )
    # Benchmark two's longer trials first, so that no worker is left with a long one at the end.
    queue = deque(
        (index, subject_ids[trial.subject.name], trial)
        for index, trial in sorted(enumerate(plan.trials), key=lambda item: -item[1].spec.benchmark)
    )
    bar = ProgressBar(len(plan.trials), progress) if progress is not None else None
    outcomes: dict[str, int] = {}
    failed: list[str] = []
    answered = aborted_by_stop = 0
    stop: stops.Stop | None = None
    deadline = math.inf  # after a stop: when the workers still running are killed

    def take(index: int, result: _Result | None) -> None:
        nonlocal answered, aborted_by_stop
        if result is None:
            if stop is None:
                raise StudyError(
                    f"a worker process died; {sum(outcomes.values())} of {len(plan.trials)} trials were stored in session "
                    f"{session_id} of {store_folder}; the next opening of the store marks the trials in progress incomplete"
                )
            return  # killed after the stop: its trial is lost, counted as not started
        answered += 1
        _, summary, error = result
        if summary is None:
            trial = plan.trials[index]
            failed.append(f"{trial.subject.name} benchmark {trial.spec.benchmark} trial {trial.trial_index}: {error}")
            return
        outcomes[summary["outcome"]] = outcomes.get(summary["outcome"], 0) + 1
        if stop is not None and summary["outcome"] == "aborted":
            aborted_by_stop += 1

    with stops.polled():
        pool = _Workers(min(workers, len(plan.trials)), Path(store_folder), session_id)
        try:
            while queue and pool.give(queue[0]):
                queue.popleft()
            while pool.busy and stops.received() is None:
                for index, result in pool.wait(POLL_S):
                    take(index, result)
                    if bar is not None and stops.received() is None:
                        bar.update(answered)
                while queue and stops.received() is None and pool.give(queue[0]):
                    queue.popleft()
            stop = stops.received()
            if stop is None and queue:
                raise StudyError(f"every worker process died; {sum(outcomes.values())} of {len(plan.trials)} trials were stored")
            if stop is not None:
                pool.forward(stop)
                deadline = time.monotonic() + STOP_GRACE_S
                while pool.busy and time.monotonic() < deadline:
                    for index, result in pool.wait(POLL_S):
                        take(index, result)
        finally:
            if bar is not None:
                bar.close()
            pool.end(deadline if stop is not None else time.monotonic() + STOP_GRACE_S)
    return StudyResult(
        session_id=session_id,
        trials=len(plan.trials),
        outcomes=outcomes,
        failed=tuple(failed),
        wall_time_s=time.monotonic() - start,
        stopped=stop,
        aborted_by_stop=aborted_by_stop,
        not_started=len(plan.trials) - answered,
    )
