"""The report of a policy comparison (`twinscope study --protocol policies`): `twinscope report STORE`.

Per policy, the path deviation (:data:`~twinscope.app.trials.policy_study.COMPARED_BY`, geometric, so
comparable whatever was rendered) of the first and of the last trial, both unassisted; the last one's
mean with its Student-t interval, and its paired difference from the ``none`` policy (the same
subjects and trial seeds: common random numbers). Figures: the last trial's deviation per policy (each
subject a point), and the assistance level of every trial. Every trial and the cohort are synthetic,
and the learning model with its guidance hypothesis is an assumption: the page says so at its top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure

from twinscope.app.analysis.report_figures import FigureFile, save_figure
from twinscope.app.analysis.report_page import STYLE, escape, figures_html, listed, make_folder, number, table, write_csv
from twinscope.app.analysis.sweep_report import Estimate, t_interval
from twinscope.app.trials.policy_study import COMPARED_BY, POLICIES
from twinscope.app.trials.store import TrialStore

__all__ = ["PolicyReportFiles", "PolicyRow", "build_policy_report", "policy_rows"]

TRIAL_COLUMNS = (
    "trial_id",
    "policy",
    "subject",
    "trial_index",
    "assist",
    "assistance_level",
    "outcome",
    "duration_s",
    COMPARED_BY,
    "workload",
)


@dataclass(frozen=True, kw_only=True)
class PolicyRow:
    """One policy's figures over the subjects that finished its last trial."""

    policy: str
    subjects: int  # with a path deviation in the last trial
    first: Estimate  # the first trial's deviation [mm]
    last: Estimate  # the last trial's [mm]
    versus_none: Estimate  # last trial, this policy minus none, paired by subject [mm]
    assistance_mean: float  # over the trials under the policy [-]


@dataclass(frozen=True, kw_only=True)
class PolicyReportFiles:
    html: Path
    trials_csv: Path
    policies_csv: Path
    figures: tuple[FigureFile, ...]
    rows: tuple[PolicyRow, ...]
    trial_rows: int
    problems: tuple[str, ...]


def _trials(folder: Path, session_id: int) -> tuple[dict[str, Any], list[dict[str, Any]], list[str]]:
    with TrialStore.open(folder) as store:
        session = next(s for s in store.sessions() if s.session_id == session_id)
        records = store.trials(session_id=session_id, status=None)
        subjects = store.subjects(session_id)
    trials, problems = [], []
    for record in records:
        summary = record.summary or {}
        if record.status != "complete" or record.outcome == "aborted":
            problems.append(
                f"trial {record.trial_id} ({record.subject_name}, trial {record.trial_index}): {record.outcome or record.status}, left out"
            )
            continue
        trials.append({**summary, "trial_id": record.trial_id, "policy": summary["policy_name"], "subject": summary["subject"]})
    cohort = subjects[0].parameters.get("cohort_model", {}) if subjects else {}
    return {**(session.spec or {}), "cohort_model": cohort}, trials, problems


def policy_rows(trials: Sequence[dict[str, Any]], last_index: int) -> tuple[PolicyRow, ...]:
    """Each policy's row (in :data:`POLICIES` order) from the trials of a policy study whose last trial is `last_index`."""

    def deviation(policy: str, index: int) -> dict[str, float]:
        return {
            t["subject"]: float(t[COMPARED_BY]) if t[COMPARED_BY] is not None else math.nan
            for t in trials
            if t["policy"] == policy and t["trial_index"] == index
        }

    baseline = deviation("none", last_index)
    rows = []
    for policy in [p for p in POLICIES if any(t["policy"] == p for t in trials)]:
        last = deviation(policy, last_index)
        paired = [value - baseline[subject] for subject, value in last.items() if subject in baseline]
        under = [float(t["assistance_level"]) for t in trials if t["policy"] == policy and 1 < t["trial_index"] < last_index]
        rows.append(
            PolicyRow(
                policy=policy,
                subjects=sum(1 for value in last.values() if math.isfinite(value)),
                first=t_interval(list(deviation(policy, 1).values())),
                last=t_interval(list(last.values())),
                versus_none=t_interval(paired),
                assistance_mean=sum(under) / len(under) if under else math.nan,
            )
        )
    return tuple(rows)


def _last_trial_figure(trials: Sequence[dict[str, Any]], rows: Sequence[PolicyRow], last_index: int) -> Figure:
    figure = Figure(figsize=(7.0, 4.0))
    axes = figure.add_subplot()
    for x, row in enumerate(rows):
        values = [
            t[COMPARED_BY] for t in trials if t["policy"] == row.policy and t["trial_index"] == last_index and t[COMPARED_BY] is not None
        ]
        axes.plot([x] * len(values), values, "o", color="0.55", markersize=4, zorder=1)
        if math.isfinite(row.last.ci_low):
            axes.errorbar(
                [x],
                [row.last.mean],
                yerr=[[row.last.mean - row.last.ci_low], [row.last.ci_high - row.last.mean]],
                fmt="s",
                color="C0",
                capsize=5,
                zorder=2,
            )
        else:
            axes.plot([x], [row.last.mean], "s", color="C0", zorder=2)
    axes.set_xticks(range(len(rows)), [row.policy for row in rows])
    axes.set_ylabel(f"path deviation, trial {last_index} (unassisted) [mm rms]")
    axes.set_title("Unassisted deviation in the last trial per policy (synthetic)")
    axes.grid(axis="y", alpha=0.3)
    figure.tight_layout()
    return figure


def _assistance_figure(trials: Sequence[dict[str, Any]], rows: Sequence[PolicyRow], last_index: int) -> Figure:
    figure = Figure(figsize=(7.0, 4.0))
    axes = figure.add_subplot()
    for n, row in enumerate(rows):
        levels = [
            sum(t["assistance_level"] for t in trials if t["policy"] == row.policy and t["trial_index"] == k)
            / max(1, sum(1 for t in trials if t["policy"] == row.policy and t["trial_index"] == k))
            for k in range(1, last_index + 1)
        ]
        axes.plot(range(1, last_index + 1), levels, "o-", color=f"C{n}", label=row.policy)
    axes.set_xlabel("trial")
    axes.set_ylabel("assistance level (path stiffness / paper's), mean over subjects [-]")
    axes.legend()
    axes.grid(alpha=0.3)
    figure.tight_layout()
    return figure


def build_policy_report(source: Path, out: Path, *, session_id: int) -> PolicyReportFiles:
    """Read the policy study in session `session_id` of the trial store `source` and write its report into `out`."""
    spec, trials, problems = _trials(Path(source), session_id)
    last_index = int(spec.get("trials", max((t["trial_index"] for t in trials), default=1)))
    rows = policy_rows(trials, last_index)
    make_folder(out)
    trials_csv, policies_csv = out / "policy_trials.csv", out / "policies.csv"
    write_csv(trials_csv, TRIAL_COLUMNS, ([t.get(c) for c in TRIAL_COLUMNS] for t in trials))
    write_csv(
        policies_csv,
        ("policy", "subjects", "first_mean_mm", "last_mean_mm", "last_ci_low_mm", "last_ci_high_mm", "vs_none_mean_mm", "vs_none_ci_low_mm", "vs_none_ci_high_mm", "assistance_mean"),
        (
            (r.policy, r.subjects, r.first.mean, r.last.mean, r.last.ci_low, r.last.ci_high, r.versus_none.mean, r.versus_none.ci_low, r.versus_none.ci_high, r.assistance_mean)
            for r in rows
        ),
    )  # fmt: skip
    figures = (
        save_figure("policy_last_trial", "Path deviation of the last, unassisted trial per policy; squares: mean and its 95 % interval.", _last_trial_figure(trials, rows, last_index), out),
        save_figure("policy_assistance", "The assistance level of each trial per policy, mean over the subjects.", _assistance_figure(trials, rows, last_index), out),
    )  # fmt: skip
    page = out / "report.html"
    page.write_text(_html(spec, rows, figures, problems, len(trials)))
    return PolicyReportFiles(
        html=page,
        trials_csv=trials_csv,
        policies_csv=policies_csv,
        figures=figures,
        rows=rows,
        trial_rows=len(trials),
        problems=tuple(problems),
    )


def _table(rows: Sequence[PolicyRow]) -> str:
    header = (
        "policy",
        "subjects",
        "trial 1 [mm]",
        "last trial [mm]",
        "95 % interval",
        "minus none [mm]",
        "95 % interval",
        "assistance level",
    )
    cells = [
        (
            escape(r.policy),
            str(r.subjects),
            number(r.first.mean),
            number(r.last.mean),
            f"{number(r.last.ci_low)} to {number(r.last.ci_high)}",
            number(r.versus_none.mean),
            f"{number(r.versus_none.ci_low)} to {number(r.versus_none.ci_high)}",
            number(r.assistance_mean),
        )
        for r in rows
    ]
    return table(header, cells, (False, True, True, True, False, True, False, True))


def _html(spec: dict[str, Any], rows: Sequence[PolicyRow], figures: Sequence[FigureFile], problems: Sequence[str], count: int) -> str:
    cohort = spec.get("cohort_model", {})
    body = [
        f"<h1>Assistance policies compared: {len(rows)} policies, {escape(spec.get('trials', ''))} trials each</h1>",
        '<p class="synthetic"><b>Synthetic.</b> Every trial here is a scripted trainee of a synthetic cohort, not a person. '
        "How the subjects learn is an assumption (the cohort model below), and so is the guidance hypothesis in it: "
        f"practice under assistance of level a counts 1 + guidance_transfer * a trials (guidance_transfer = "
        f"{number(cohort.get('guidance_transfer'))}). The differences between the policies follow from that assumption and "
        "from the fixtures' physics; they are not a finding about people.</p>",
        f"<p>Seed {escape(spec.get('seed', ''))}, {escape(spec.get('subjects', ''))} subjects, scene {escape(spec.get('scene', ''))}, "
        f"SCT set {escape(spec.get('sct', ''))} (learned: {escape(spec.get('learned_sct', ''))}); {count} trials reported. "
        "Trial 1 and the last trial are unassisted; the policies act in between.</p>",
        "<h2>The last trial's deviation per policy</h2>",
        _table(rows),
        figures_html(figures),
        "<h2>Cohort and learning model (an assumption)</h2>",
        f"<p>{escape(cohort.get('learning_model', 'model not stored'))}</p>",
        listed(list(problems), "Trials left out:", "No trial was left out."),
    ]
    return f"<!doctype html><html><head><meta charset='utf-8'><title>Policy comparison</title><style>{STYLE}</style></head><body>{''.join(body)}</body></html>"
