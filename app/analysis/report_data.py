"""What a report shows, read from a trial store or from the original study's logs, and its statistics.

One row per trial and skill (:class:`SkillRow`): the paper's per-skill duration and accumulated
deviation (sum of per-sample fixture force / torque norms, :mod:`twinscope.app.analysis.paper_metrics`), the
deviation normalised as in paper 001 Section 4.2.1 (divided by a maximum per skill, pick and place
sharing one), and the trial's workload rating. The skills of a benchmark are those of the paper's
evaluation: benchmark one pick and place (its ``carry`` states are not evaluated, as in the paper),
benchmark two pick, follow_path and place. A skill a trial never reached (a log that ends early, a
simulated trial that hit its time limit) is missing data (NaN), not zero.

Normalisation maxima: the paper's fixed ones (the study facts file, ``assets/studies/dlr.toml``) for the human logs; for a
trial store, the same method with the maxima taken from the data (the largest accumulated value
over all subjects, trials and both benchmarks; pick and place together, follow_path alone).

Statistics: group mean and population standard deviation (``ddof=0``) per trial; two-sided related
t-tests (``scipy.stats.ttest_rel``) of the first against the last trial per benchmark, group, skill
and quantity (translational: force sums, rotational: torque sums), one for every cell of the
paper's table.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy import stats

from twinscope.app.analysis.dlr_logs import LogFormatError, LoggedTrial, find_trial_folders, read_trial, study_facts, study_file
from twinscope.app.analysis.failures import FailureCounts, logged_failures, stored_failures
from twinscope.app.analysis.motion import MotionMetrics, logged_motion, stored_motion
from twinscope.app.analysis.paper_metrics import human_trial_metrics
from twinscope.app.trials.store import DATABASE_NAME, StoredRating, TrialRecord, TrialStore
from twinscope.app.trials.workload_scales import TlxRating
from twinscope.twin.errors import TwinscopeError, UnknownNameError
from twinscope.twin.scene import load_scene

__all__ = [
    "BENCHMARK_SKILLS",
    "GROUPS",
    "FailureRow",
    "GroupStatistic",
    "MotionRow",
    "PublishedTTest",
    "ReportData",
    "ReportError",
    "SessionChoice",
    "SessionKind",
    "SkillRow",
    "StepRow",
    "TTest",
    "TlxRow",
    "WorkloadRating",
    "choose_session",
    "group_statistics",
    "is_sweep_trial",
    "load_source",
    "mean_sd",
    "published_ttests",
    "ttests",
]

Group = Literal["test", "control"]
SessionKind = Literal["study", "sweep", "policies"]
Quantity = Literal["translational", "rotational"]
GROUPS: tuple[Group, ...] = ("test", "control")
BENCHMARK_SKILLS = {1: ("pick", "place"), 2: ("pick", "follow_path", "place")}
QUANTITIES: tuple[Quantity, ...] = ("translational", "rotational")
FIRST_TRIAL, LAST_TRIAL = 1, 5
WORKLOAD_FILE = "workload.csv"
LOG_SCENE = "dlr"  # the scene in the logs' robot frame: its goal pin is the logs' goal region


class ReportError(TwinscopeError):
    """A report cannot be made from what was given (no trial store, no logs, no study in the store)."""


@dataclass(frozen=True, kw_only=True)
class SkillRow:
    """One trial's figures for one skill; NaN where not known."""

    subject: str
    group: Group
    benchmark: int
    trial_index: int  # 1..5 in protocol order
    assist: bool  # fixtures rendered
    skill: str
    duration_s: float
    force_sum: float  # [N], sum of per-sample norms
    torque_sum: float  # [N m]
    force_norm: float  # [-]
    torque_norm: float  # [-]
    workload: float  # OWS 0..20
    outcome: str  # placed | timeout | invalid (simulated); logged (human)
    seed: int | None  # simulated trials
    log_folder: str  # human logs, relative to the log root


@dataclass(frozen=True, kw_only=True)
class StepRow:
    """One step of a simulated trial (one ring moved) for one skill; the step's failures repeat on each of its skill rows."""

    subject: str
    group: Group
    benchmark: int
    trial_index: int
    assist: bool
    step: int  # 1-based, in the task's order
    ring: str
    goal_pin: str
    placed: bool  # the step's ring came to rest on its goal pin
    skill: str
    duration_s: float  # NaN: never reached
    force_sum: float  # [N]
    torque_sum: float  # [N m]
    grasp_failure: int
    drop_en_route: int
    dropoff_failure: int
    pad_collisions: int


@dataclass(frozen=True, kw_only=True)
class MotionRow:
    """One trial's motion (paper 003) over one segment: the whole trial or a skill; None: not recorded."""

    trial: str  # trial id (store) or log folder
    subject: str  # the subject, or the trial's operator outside a study
    group: str  # test | control; "" outside a study
    benchmark: int
    trial_index: int | None
    assist: bool
    segment: str  # trial | pick | follow_path | place
    duration_s: float
    handle_path_m: float | None
    handle_speed_mps: float | None
    tcp_path_m: float
    tcp_speed_mps: float
    clutch_count: int | None


@dataclass(frozen=True, kw_only=True)
class FailureRow:
    """One trial's grasp attempts and failures after paper 004 (:mod:`twinscope.app.analysis.failures`)."""

    trial: str
    subject: str
    group: str
    benchmark: int
    trial_index: int | None
    assist: bool
    outcome: str
    attempts: int
    grasp_failure: int
    pickup_failure: int
    drop_en_route: int
    dropoff_failure: int
    failure_times_s: str  # "kind@t" of each, t from the trial's first sample


@dataclass(frozen=True, kw_only=True)
class WorkloadRating:
    subject: str
    group: Group
    benchmark: int
    trial_index: int
    rating: float  # OWS 0..20


@dataclass(frozen=True, kw_only=True)
class TlxRow:
    """One trial's NASA-TLX rating: six subscales 0..100 (performance 0 perfect), raw and weighted TLX.

    `weighted` is NaN without the pairwise comparisons; `synthetic`: modelled (rater ``model``), not a person's.
    """

    trial_id: int
    subject: str
    group: Group
    benchmark: int
    trial_index: int
    assist: bool
    mental_demand: int
    physical_demand: int
    temporal_demand: int
    performance: int
    effort: int
    frustration: int
    raw: float
    weighted: float
    synthetic: bool
    rater: str


@dataclass(frozen=True, kw_only=True)
class ReportData:
    kind: Literal["simulated", "human_log"]
    source: Path
    title: str
    rows: tuple[SkillRow, ...]
    workload: tuple[WorkloadRating, ...]  # what Figure 8 shows
    maxima: dict[str, tuple[float, float]]  # skill -> (force, torque) the sums were divided by
    maxima_from_data: bool
    problems: tuple[str, ...]
    notes: tuple[str, ...]
    subjects: tuple[dict[str, Any], ...]  # name, group and (simulated) preset and parameters
    cohort_model: dict[str, Any] | None = None  # the learning model of a simulated study
    synthetic: bool = False  # every trial is a scripted trainee's, every workload rating a model's
    steps: tuple[StepRow, ...] = ()  # simulated trials: per ring moved and skill
    motion: tuple[MotionRow, ...] = ()  # per trial and segment
    failures: tuple[FailureRow, ...] = ()  # per trial
    study: bool = True  # False: a session without study trials; `holdings` says what it holds
    holdings: tuple[str, ...] = ()
    tlx: tuple[TlxRow, ...] = ()  # trials rated on NASA-TLX (a store session whose scale is nasa-tlx)


# --- reading -------------------------------------------------------------------------------------


def load_source(source: Path, *, session_id: int | None = None) -> ReportData:
    """Read a trial store folder (with ``trials.sqlite``) or a folder of the original study's logs."""
    source = Path(source)
    if not source.is_dir():
        raise ReportError(f"report source {source} is not a folder")
    if (source / DATABASE_NAME).is_file():
        return _from_store(source, session_id)
    if session_id is not None:
        raise ReportError(f"--session applies to a trial store; {source} has no {DATABASE_NAME}")
    try:
        folders = find_trial_folders(source)
    except LogFormatError:
        raise ReportError(
            f"{source} is neither a trial store (no {DATABASE_NAME}) nor a folder of the study's logs "
            "(no VP<n>/VP<n>_[spline_]with|without_<k> folders)"
        ) from None
    return _from_logs(source, folders)


def _nan_if_unreached(value: float, reached: bool) -> float:
    return float(value) if reached else math.nan


def _normalised(raw: list[dict[str, Any]], maxima: dict[str, tuple[float, float]]) -> tuple[SkillRow, ...]:
    rows = []
    for item in raw:
        force_max, torque_max = maxima[item["skill"]]
        rows.append(
            SkillRow(
                **item,
                force_norm=item["force_sum"] / force_max if force_max > 0 else math.nan,
                torque_norm=item["torque_sum"] / torque_max if torque_max > 0 else math.nan,
            )
        )
    order = {skill: i for i, skill in enumerate(("pick", "follow_path", "place"))}
    return tuple(sorted(rows, key=lambda r: (r.benchmark, GROUPS.index(r.group), r.subject, r.trial_index, order[r.skill])))


def _data_maxima(raw: list[dict[str, Any]]) -> dict[str, tuple[float, float]]:
    """Largest sums over all trials of both benchmarks; pick and place share theirs (paper 001, 4.2.1)."""

    def largest(skills: set[str], key: str) -> float:
        values = [item[key] for item in raw if item["skill"] in skills and math.isfinite(item[key])]
        return max(values, default=0.0)

    shared = {"pick", "place"}
    pick_place = (largest(shared, "force_sum"), largest(shared, "torque_sum"))
    path = (largest({"follow_path"}, "force_sum"), largest({"follow_path"}, "torque_sum"))
    return {"pick": pick_place, "place": pick_place, "follow_path": path}


@dataclass(frozen=True, kw_only=True)
class SessionChoice:
    session_id: int
    kind: SessionKind


def is_sweep_trial(record: TrialRecord) -> bool:
    """A trial of a sweep (``twinscope sweep``): its summary carries ``sweep``."""
    return "sweep" in (record.summary or {})


def choose_session(store: TrialStore, session_id: int | None) -> SessionChoice:
    """The store session to report and what it is.

    `session_id` if given, else the latest session holding a study's or a sweep's trials. A session is a
    sweep when any of its trials is (:func:`is_sweep_trial`), else a study (its trials with a subject
    and a trial index are the study's).
    """
    policies = {session.session_id for session in store.sessions() if (session.spec or {}).get("protocol") == "policies"}
    if session_id is not None:
        store.subjects(session_id)  # raises StoreError naming a session that does not exist
        sweep = any(is_sweep_trial(record) for record in store.trials(session_id=session_id, status=None))
        return SessionChoice(session_id=session_id, kind="sweep" if sweep else "policies" if session_id in policies else "study")
    records = store.trials(status=None)
    sweeps = {record.session_id for record in records if is_sweep_trial(record)}
    studies = {record.session_id for record in records if record.subject_id is not None and record.trial_index is not None}
    if not sweeps | studies:
        raise ReportError(
            f"the trial store {store.folder} holds no study trials (trials with a subject and a trial index) and no sweep "
            "trials; run `twinscope study` or `twinscope sweep` first"
        )
    latest = max(sweeps | studies)
    return SessionChoice(session_id=latest, kind="sweep" if latest in sweeps else "policies" if latest in policies else "study")


def _from_store(folder: Path, session_id: int | None) -> ReportData:
    problems: list[str] = []
    with TrialStore.open(folder) as store:
        choice = choose_session(store, session_id)
        if choice.kind == "sweep":
            raise ReportError(f"session {choice.session_id} of {folder} is a sweep; its report is sweep_report.build_sweep_report's")
        session_id = choice.session_id
        session = next(s for s in store.sessions() if s.session_id == session_id)
        subjects = store.subjects(session_id)
        records = store.trials(session_id=session_id, status=None)
        stored_ratings = store.workload_ratings(session_id)
    by_cell: dict[tuple[str, int, int], TrialRecord] = {}
    outside = 0
    for record in records:
        where = f"trial {record.trial_id} ({record.subject_name}, benchmark {record.benchmark}, trial {record.trial_index})"
        if record.subject_name is None or record.trial_index is None:
            outside += 1
            continue
        if record.group is None:
            problems.append(f"{where}: subject {record.subject_name} has no group; left out")
            continue
        if record.status == "failed":  # a trial that could not run (an error in a sweep's worker): no results
            problems.append(f"{where} failed ({record.status_note}); left out")
            continue
        if record.status != "complete":
            problems.append(f"{where} is {record.status}: {record.status_note or 'no note'}; left out")
            continue
        if record.outcome == "aborted":  # an e-stop, a stall, a stop signal: the cell's trial is the one run again
            reason = (record.summary or {}).get("abort_reason") or "no reason"
            problems.append(f"{where} was aborted ({reason}); left out")
            continue
        key = (record.subject_name, record.benchmark, record.trial_index)
        if key in by_cell:
            problems.append(f"{where}: a second complete trial for this cell (trial {by_cell[key].trial_id} is used)")
            continue
        by_cell[key] = record
    benchmarks = sorted({record.benchmark for record in by_cell.values()})  # the session's tasks
    for subject in subjects:
        for benchmark in benchmarks:
            for trial_index in range(FIRST_TRIAL, LAST_TRIAL + 1):
                if subject.group is not None and (subject.name, benchmark, trial_index) not in by_cell:
                    problems.append(f"{subject.name} benchmark {benchmark} trial {trial_index}: no complete trial in the store")
    raw: list[dict[str, Any]] = []
    outcomes: dict[str, int] = {}
    for (name, benchmark, trial_index), record in sorted(by_cell.items()):
        summary = record.summary or {}
        outcomes[record.outcome or "?"] = outcomes.get(record.outcome or "?", 0) + 1
        skills = summary.get("skills", {})
        workload = _ows_workload(summary)
        for skill in BENCHMARK_SKILLS[benchmark]:
            values = skills.get(skill)
            if values is None:
                problems.append(f"trial {record.trial_id}: its summary has no skill {skill!r}")
                continue
            reached = values["duration_s"] > 0
            raw.append(
                {
                    "subject": name,
                    "group": record.group,
                    "benchmark": benchmark,
                    "trial_index": trial_index,
                    "assist": record.assist,
                    "skill": skill,
                    "duration_s": _nan_if_unreached(values["duration_s"], reached),
                    "force_sum": _nan_if_unreached(values["force_sum"], reached),
                    "torque_sum": _nan_if_unreached(values["torque_sum"], reached),
                    "workload": math.nan if workload is None else float(workload),
                    "outcome": record.outcome or "",
                    "seed": record.seed,
                    "log_folder": "",
                }
            )
    maxima = _data_maxima(raw)
    rows = _normalised(raw, maxima)
    step_rows = tuple(row for key, record in sorted(by_cell.items()) for row in _step_rows(key, record))
    ratings = tuple(
        WorkloadRating(subject=name, group=record.group, benchmark=benchmark, trial_index=trial_index, rating=ows)
        for (name, benchmark, trial_index), record in sorted(by_cell.items())
        if record.group is not None and (ows := _ows_workload(record.summary or {})) is not None
    )
    tlx = tuple(
        _tlx_row(record, stored)
        for record in sorted(by_cell.values(), key=lambda r: r.trial_id)
        if (stored := stored_ratings.get(record.trial_id)) is not None and isinstance(stored.rating, TlxRating)
    )
    synthetic = bool(by_cell) and all(record.synthetic for record in by_cell.values())
    notes = [f"{count} trials {outcome}" for outcome, count in sorted(outcomes.items())]
    not_placed = sorted(
        f"{name} b{benchmark} t{trial_index} ({record.outcome})"
        for (name, benchmark, trial_index), record in by_cell.items()
        if record.outcome != "placed"
    )
    if not_placed:
        notes.append(
            "trials that did not place the ring are reported up to their end; skills they never reached are missing data: "
            + ", ".join(not_placed)
        )
    unreached = [f"{r.subject} b{r.benchmark} t{r.trial_index} {r.skill}" for r in rows if math.isnan(r.duration_s)]
    if unreached:
        notes.append("skills never reached (missing data): " + ", ".join(unreached))
    if outside:
        notes.append(f"{outside} trials of this session without subject or trial index are not part of the study and left out")
    cohort = next((s.parameters.get("cohort_model") for s in subjects if "cohort_model" in s.parameters), None)
    study = bool(by_cell) or any(s.group is not None for s in subjects)
    tabled = sorted(by_cell.values(), key=lambda r: r.trial_id) if study else [r for r in records if r.status == "complete"]
    with TrialStore.open(folder) as store:
        motion, failures = _store_tables(store, tabled, problems)
    return ReportData(
        kind="simulated",
        source=folder,
        title=f"session {session_id}: {session.label}",
        rows=rows,
        workload=ratings,
        tlx=tlx,
        maxima=maxima,
        maxima_from_data=True,
        problems=tuple(problems),
        notes=tuple(notes),
        subjects=tuple(
            {"name": s.name, "group": s.group, **{k: s.parameters[k] for k in ("preset", "parameters") if k in s.parameters}}
            for s in subjects
        ),
        cohort_model=cohort,
        synthetic=synthetic,
        steps=step_rows,
        motion=motion,
        failures=failures,
        study=study,
        holdings=() if study else _holdings(records),
    )


def _holdings(records: Sequence[TrialRecord]) -> tuple[str, ...]:
    """What a session without study trials holds, in words: its trials, operators, benchmarks, outcomes."""

    def counted(values: Iterable[object]) -> str:
        tally: dict[str, int] = {}
        for value in values:
            tally[str(value)] = tally.get(str(value), 0) + 1
        return ", ".join(f"{name} ({count})" for name, count in sorted(tally.items())) or "none"

    return (
        f"{len(records)} trials, none of a study (no subject in a group with a trial index)",
        "operators / trainees: " + counted(r.subject_name or r.trainee for r in records),
        "benchmarks: " + counted(r.benchmark for r in records),
        "status: " + counted(r.status for r in records),
        "outcomes: " + counted(r.outcome or "none" for r in records if r.status == "complete"),
    )


def _motion_rows(where: dict[str, Any], metrics: dict[str, MotionMetrics]) -> list[MotionRow]:
    return [
        MotionRow(
            **where,
            segment=segment,
            duration_s=m.duration_s,
            handle_path_m=m.handle_path_m,
            handle_speed_mps=m.handle_speed_mps,
            tcp_path_m=m.tcp_path_m,
            tcp_speed_mps=m.tcp_speed_mps,
            clutch_count=m.clutch_count,
        )
        for segment, m in metrics.items()
    ]


def _failure_row(where: dict[str, Any], outcome: str, counts: FailureCounts) -> FailureRow:
    return FailureRow(
        **where,
        outcome=outcome,
        attempts=counts.attempts,
        grasp_failure=counts.grasp_failure,
        pickup_failure=counts.pickup_failure,
        drop_en_route=counts.drop_en_route,
        dropoff_failure=counts.dropoff_failure,
        failure_times_s=" ".join(f"{kind}@{t:.2f}" for kind, t in counts.times_s),
    )


def _store_tables(
    store: TrialStore, records: Sequence[TrialRecord], problems: list[str]
) -> tuple[tuple[MotionRow, ...], tuple[FailureRow, ...]]:
    """Motion per trial and segment, failures per trial, of complete stored trials (one without the columns: a problem)."""
    motion: list[MotionRow] = []
    failures: list[FailureRow] = []
    for record in records:
        where = {
            "trial": str(record.trial_id),
            "subject": record.subject_name or record.trainee,
            "group": record.group or "",
            "benchmark": record.benchmark,
            "trial_index": record.trial_index,
            "assist": record.assist,
        }
        try:
            trial_motion, trial_failures = stored_motion(store, record.trial_id), stored_failures(store, record.trial_id)
        except UnknownNameError as exc:
            problems.append(f"trial {record.trial_id}: no motion or failure figures ({exc})")
            continue
        motion += _motion_rows(where, trial_motion)
        failures.append(_failure_row(where, record.outcome or "", trial_failures))
    return tuple(motion), tuple(failures)


def _log_tables(trial: LoggedTrial, where: str) -> tuple[list[MotionRow], list[FailureRow]]:
    """Motion and failures of a human log with states, TCP and jaws; none without them."""
    if not trial.has("sct_data", "gripper_pos", "gripper_angle"):
        return [], []
    row = {
        "trial": where,
        "subject": trial.participant,
        "group": trial.group or "",
        "benchmark": trial.benchmark,
        "trial_index": trial.trial_index,
        "assist": trial.assist,
    }
    scene = load_scene(LOG_SCENE)
    return _motion_rows(row, logged_motion(trial)), [_failure_row(row, "logged", logged_failures(trial, scene))]


def _step_rows(key: tuple[str, int, int], record: TrialRecord) -> list[StepRow]:
    """A stored trial's rows per step (ring moved) and skill of its benchmark, from its summary's ``steps``."""
    name, benchmark, trial_index = key
    out = []
    for index, step in enumerate((record.summary or {}).get("steps", []), start=1):
        failures = step["failures"]
        for skill in BENCHMARK_SKILLS[benchmark]:
            values = step["skills"][skill]
            reached = values["duration_s"] > 0
            out.append(
                StepRow(
                    subject=name,
                    group=record.group,  # type: ignore[arg-type]  # checked by the caller
                    benchmark=benchmark,
                    trial_index=trial_index,
                    assist=record.assist,
                    step=index,
                    ring=step["ring"],
                    goal_pin=step["goal_pin"],
                    placed=step["placed_s"] is not None,
                    skill=skill,
                    duration_s=_nan_if_unreached(values["duration_s"], reached),
                    force_sum=_nan_if_unreached(values["force_sum"], reached),
                    torque_sum=_nan_if_unreached(values["torque_sum"], reached),
                    **{kind: int(failures[kind]) for kind in ("grasp_failure", "drop_en_route", "dropoff_failure", "pad_collisions")},
                )
            )
    return out


def _ows_workload(summary: dict[str, Any]) -> float | None:
    """A trial summary's OWS rating (0..20), None when unrated or rated on another scale (its ``workload`` is then that scale's)."""
    workload = summary.get("workload")
    return None if workload is None or summary.get("workload_scale", "ows") != "ows" else float(workload)


def _tlx_row(record: TrialRecord, stored: StoredRating) -> TlxRow:
    rating = stored.rating
    assert isinstance(rating, TlxRating) and record.subject_name is not None and record.group is not None  # a study cell's rated trial
    assert record.trial_index is not None
    return TlxRow(
        trial_id=record.trial_id,
        subject=record.subject_name,
        group=record.group,
        benchmark=record.benchmark,
        trial_index=record.trial_index,
        assist=record.assist,
        **rating.subscales(),
        raw=rating.raw,
        weighted=math.nan if rating.weighted is None else rating.weighted,
        synthetic=stored.synthetic,
        rater=stored.rater,
    )


def _read_workload_csv(path: Path, problems: list[str]) -> dict[tuple[str, int, int], float]:
    """(participant, benchmark, trial_index) -> OWS rating from the log root's workload.csv."""
    if not path.is_file():
        problems.append(f"{path.name}: not found in the log folder; no workload ratings")
        return {}
    ratings = {}
    try:
        with path.open(newline="") as stream:
            for line, row in enumerate(csv.DictReader(stream), start=2):
                try:
                    key = (row["participant"].strip(), int(row["benchmark"]), int(row["trial_index"]))
                    ratings[key] = float(row["overall_workload_0_20"])
                except (KeyError, TypeError, ValueError, AttributeError):
                    problems.append(f"{path.name} line {line}: not participant,benchmark,...,trial_index,overall_workload_0_20; skipped")
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        problems.append(f"{path.name}: cannot be read ({exc}); no workload ratings")
        return {}
    return ratings


def _from_logs(root: Path, folders: Sequence[Path]) -> ReportData:
    facts = study_facts()
    problems: list[str] = []
    workload = _read_workload_csv(root / WORKLOAD_FILE, problems)
    raw: list[dict[str, Any]] = []
    motion: list[MotionRow] = []
    failures: list[FailureRow] = []
    seen: dict[str, str] = {}
    for folder in folders:
        where = folder.relative_to(root).as_posix() if folder != root else folder.name
        try:
            trial = read_trial(folder)
            if not trial.streams:
                problems.append(f"{where}: empty folder (no log files); left out")
                continue
            if trial.group is None:
                problems.append(
                    f"{where}: participant {trial.participant} is in no group of the study facts (assets/studies/dlr.toml); left out"
                )
                continue
            if trial.has("sct_data") and trial.streams["sct_data"].times.size == 0:
                problems.append(f"{where}: sct_data.p holds no whole record: no states, nothing to report")
                continue
            metrics = human_trial_metrics(trial)
        except (LogFormatError, OSError) as exc:
            problems.append(f"{where}: unreadable ({exc}); left out")
            continue
        problems.extend(f"{where}: {problem}" for problem in metrics.problems)
        if not metrics.skills:
            continue
        trial_motion, trial_failures = _log_tables(trial, where)
        motion += trial_motion
        failures += trial_failures
        seen[trial.participant] = trial.group
        for skill in BENCHMARK_SKILLS[trial.benchmark]:
            values = metrics.skills[skill]
            reached = values.samples > 0
            if not reached:
                problems.append(f"{where}: no samples in {skill} (the log ends before it); missing data")
            raw.append(
                {
                    "subject": trial.participant,
                    "group": trial.group,
                    "benchmark": trial.benchmark,
                    "trial_index": trial.trial_index,
                    "assist": trial.assist,
                    "skill": skill,
                    "duration_s": _nan_if_unreached(values.duration_s, reached),
                    "force_sum": _nan_if_unreached(values.force_sum, reached),
                    "torque_sum": _nan_if_unreached(values.torque_sum, reached),
                    "workload": workload.get((trial.participant, trial.benchmark, trial.trial_index), math.nan),
                    "outcome": "logged",
                    "seed": None,
                    "log_folder": where,
                }
            )
    maxima = dict(facts.normalisation)
    ratings = tuple(
        WorkloadRating(subject=participant, group=facts.groups[participant], benchmark=benchmark, trial_index=trial_index, rating=rating)
        for (participant, benchmark, trial_index), rating in sorted(
            workload.items(), key=lambda item: (_vp_number(item[0][0]), item[0][1:])
        )
        if participant in facts.groups
    )
    rated = sorted({r.subject for r in ratings}, key=_vp_number)
    unrated = sorted({p for p, _, _ in workload} - set(facts.groups), key=_vp_number)
    notes = [
        f"Figure 8 shows the {WORKLOAD_FILE} ratings of every participant of the study's groups ({', '.join(rated) or 'none'}), "
        "also those whose logs are not in this folder" + (f"; {', '.join(unrated)} belong to no group and are left out" if unrated else ""),
        "motion and failures: the handle pose and the clutch are not in the logs (their columns are empty); no ring pose is "
        "logged, so failures are read from the jaws, the TCP and the logged states (docs/calibration.md, Failure taxonomy)",
    ]
    return ReportData(
        kind="human_log",
        source=root,
        title=f"human logs in {root}",
        rows=_normalised(raw, maxima),
        workload=ratings,
        maxima=maxima,
        maxima_from_data=False,
        problems=tuple(problems),
        notes=tuple(notes),
        subjects=tuple({"name": name, "group": group} for name, group in sorted(seen.items(), key=lambda item: _vp_number(item[0]))),
        motion=tuple(motion),
        failures=tuple(failures),
    )


def _vp_number(participant: str) -> int:
    digits = participant.removeprefix("VP")
    return int(digits) if digits.isdigit() else 0


# --- statistics ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class PublishedTTest:
    benchmark: int
    group: Group
    skill: str
    p: dict[Quantity, float]  # NaN where the paper has '-'


@cache
def published_ttests() -> tuple[PublishedTTest, ...]:
    """The paper's table of p-values (the study facts file, ``assets/studies/dlr.toml``): the cells every report fills."""
    return tuple(
        PublishedTTest(
            benchmark=row.benchmark, group=row.group, skill=row.skill, p={quantity: getattr(row, quantity) for quantity in QUANTITIES}
        )
        for row in study_file().published_ttest
    )


@dataclass(frozen=True, kw_only=True)
class TTest:
    benchmark: int
    group: Group
    skill: str
    quantity: Quantity
    t: float
    p: float
    n: int  # pairs (subjects with a first and a last trial)
    p_paper: float
    note: str


_QUANTITY_FIELD = {"translational": "force_sum", "rotational": "torque_sum"}


def ttests(rows: Iterable[SkillRow]) -> tuple[TTest, ...]:
    """Two-sided related t-tests, first vs last trial, for every cell of the paper's table."""
    rows = tuple(rows)
    results = []
    for cell in published_ttests():
        for quantity in QUANTITIES:
            key = _QUANTITY_FIELD[quantity]
            chosen = [r for r in rows if (r.benchmark, r.group, r.skill) == (cell.benchmark, cell.group, cell.skill)]
            first = {r.subject: getattr(r, key) for r in chosen if r.trial_index == FIRST_TRIAL and math.isfinite(getattr(r, key))}
            last = {r.subject: getattr(r, key) for r in chosen if r.trial_index == LAST_TRIAL and math.isfinite(getattr(r, key))}
            pairs = sorted(first.keys() & last.keys())
            a = np.array([first[s] for s in pairs])
            b = np.array([last[s] for s in pairs])
            t = p = math.nan
            if cell.skill == "follow_path" and quantity == "rotational":
                note = "'-' in the paper: the path fixture renders no torque, so follow_path has no rotational deviation to test"
            elif len(pairs) < 2:
                note = f"{len(pairs)} subject(s) with a first and a last trial; a related t-test needs at least 2"
            elif not (a.any() or b.any()):
                note = f"every {key} of these trials is 0 (no {quantity} fixture wrench): t is undefined"
            elif np.ptp(a - b) == 0.0:
                note = "the first-minus-last differences have no spread: t is undefined"
            else:
                result = stats.ttest_rel(a, b)
                t, p = float(result.statistic), float(result.pvalue)
                note = ""
            results.append(
                TTest(
                    benchmark=cell.benchmark,
                    group=cell.group,
                    skill=cell.skill,
                    quantity=quantity,
                    t=t,
                    p=p,
                    n=len(pairs),
                    p_paper=cell.p[quantity],
                    note=note,
                )
            )
    return tuple(results)


@dataclass(frozen=True, kw_only=True)
class GroupStatistic:
    benchmark: int
    group: Group
    trial_index: int
    skill: str  # "all" for workload
    quantity: str  # force_norm | torque_norm | duration_s | workload (OWS) | workload_tlx_raw | workload_tlx_weighted
    mean: float
    sd: float  # population standard deviation (ddof=0)
    n: int


def mean_sd(values: Iterable[float]) -> tuple[float, float, int]:
    """Mean, population sd and count of the finite values (NaN, NaN, 0 when there are none)."""
    finite = np.array([v for v in values if math.isfinite(v)], dtype=float)
    if finite.size == 0:
        return math.nan, math.nan, 0
    return float(finite.mean()), float(finite.std()), int(finite.size)


def group_statistics(data: ReportData) -> tuple[GroupStatistic, ...]:
    """Mean and sd over subjects per benchmark, group, trial and skill (and workload per trial: OWS; NASA-TLX raw and weighted when rated so)."""
    out = []
    for benchmark, skills in BENCHMARK_SKILLS.items():
        for group in GROUPS:
            for trial_index in range(FIRST_TRIAL, LAST_TRIAL + 1):
                cell = [r for r in data.rows if (r.benchmark, r.group, r.trial_index) == (benchmark, group, trial_index)]
                for skill in skills:
                    for quantity in ("force_norm", "torque_norm", "duration_s"):
                        mean, sd, n = mean_sd(getattr(r, quantity) for r in cell if r.skill == skill)
                        out.append(
                            GroupStatistic(
                                benchmark=benchmark,
                                group=group,
                                trial_index=trial_index,
                                skill=skill,
                                quantity=quantity,
                                mean=mean,
                                sd=sd,
                                n=n,
                            )
                        )
                ratings = [w.rating for w in data.workload if (w.benchmark, w.group, w.trial_index) == (benchmark, group, trial_index)]
                mean, sd, n = mean_sd(ratings)
                out.append(
                    GroupStatistic(
                        benchmark=benchmark, group=group, trial_index=trial_index, skill="all", quantity="workload", mean=mean, sd=sd, n=n
                    )
                )
                tlx = [t for t in data.tlx if (t.benchmark, t.group, t.trial_index) == (benchmark, group, trial_index)]
                for quantity in ("raw", "weighted") if data.tlx else ():
                    mean, sd, n = mean_sd(getattr(t, quantity) for t in tlx)
                    stat = GroupStatistic(
                        benchmark=benchmark,
                        group=group,
                        trial_index=trial_index,
                        skill="all",
                        quantity=f"workload_tlx_{quantity}",
                        mean=mean,
                        sd=sd,
                        n=n,
                    )
                    out.append(stat)
    return tuple(out)
