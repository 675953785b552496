"""`twinscope report SOURCE --out DIR`: the paper's figures and statistics of a study, or a sweep's.

SOURCE is a trial store (a simulated study, :mod:`twinscope.app.trials.study`) or a folder of the original
study's logs; what is read and how it is computed is in :mod:`twinscope.app.analysis.report_data`. A store
session that is a sweep (``twinscope sweep``) gets the sweep report instead
(:mod:`twinscope.app.analysis.sweep_report`), a policy comparison (``twinscope study --protocol policies``)
the policy report (:mod:`twinscope.app.analysis.policy_report`). A study's report, written into DIR:

- ``report.html``: self-contained (figures embedded as PNG data, no external address), opens offline;
- every figure as ``<name>.png`` and ``<name>.svg``;
- ``trials.csv``: one row per trial and skill (:class:`~twinscope.app.analysis.report_data.SkillRow` fields);
- ``ttests.csv``: the first-vs-last related t-tests, one row per cell of the paper's table;
- ``group_stats.csv``: group mean and sd per benchmark, trial, skill and quantity;
- ``steps.csv``: simulated trials, one row per ring moved (step of the task) and skill, with the
  step's failures (:class:`~twinscope.app.analysis.report_data.StepRow` fields);
- ``motion.csv``: paper 003's motion metrics, one row per trial and segment (the whole trial, each skill;
  :class:`~twinscope.app.analysis.report_data.MotionRow` fields);
- ``failures.csv``: paper 004's failure taxonomy, one row per trial
  (:class:`~twinscope.app.analysis.report_data.FailureRow` fields).

A store session without study trials (``twinscope trial`` runs, a served station's) gets a page that
says what the session holds and its motion and failure tables, no figures and no statistics.
- ``workload_tlx.csv``: one row per trial rated on NASA-TLX, its subscales, raw and weighted TLX and
  whether it is synthetic (:class:`~twinscope.app.analysis.report_data.TlxRow` fields). Figure 8 and
  the ``workload`` statistics are the Overall Workload Scale's, as in the paper.

Empty numbers (NaN) are written as empty CSV fields. Problems with the input (missing, truncated or
empty log files, incomplete or failed trials) are listed in the report; everything whole is still reported.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinscope.app.analysis.failures import FAILURE_KINDS
from twinscope.app.analysis.policy_report import PolicyReportFiles, build_policy_report
from twinscope.app.analysis.report_data import (
    GROUPS,
    FailureRow,
    GroupStatistic,
    MotionRow,
    ReportData,
    SkillRow,
    StepRow,
    TlxRow,
    TTest,
    choose_session,
    group_statistics,
    load_source,
    ttests,
)
from twinscope.app.analysis.report_figures import FigureFile, make_figures, save_figure
from twinscope.app.analysis.report_page import STYLE, escape, figures_html, listed, make_folder, number, table, write_csv
from twinscope.app.analysis.sweep_report import SweepReportFiles, build_sweep_report
from twinscope.app.trials.store import DATABASE_NAME, TrialStore
from twinscope.app.trials.workload_scales import SUBSCALES

__all__ = ["TRIAL_COLUMNS", "TTEST_COLUMNS", "ReportFiles", "build_report"]

TRIAL_COLUMNS = tuple(f.name for f in dataclasses.fields(SkillRow))
TTEST_COLUMNS = ("benchmark", "group", "skill", "quantity", "t", "p", "n", "p_paper", "note")
STAT_COLUMNS = tuple(f.name for f in dataclasses.fields(GroupStatistic))
STEP_COLUMNS = tuple(f.name for f in dataclasses.fields(StepRow))
MOTION_COLUMNS = tuple(f.name for f in dataclasses.fields(MotionRow))
FAILURE_COLUMNS = tuple(f.name for f in dataclasses.fields(FailureRow))
TLX_COLUMNS = tuple(f.name for f in dataclasses.fields(TlxRow))
FAILURES = ("grasp_failure", "drop_en_route", "dropoff_failure", "pad_collisions")  # paper 004's taxonomy, plus pad touches


@dataclass(frozen=True, kw_only=True)
class ReportFiles:
    html: Path
    trials_csv: Path
    ttests_csv: Path
    group_stats_csv: Path
    steps_csv: Path
    motion_csv: Path
    failures_csv: Path
    workload_tlx_csv: Path
    figures: tuple[FigureFile, ...]
    trial_rows: int
    problems: tuple[str, ...]
    holdings: tuple[str, ...] = ()  # a session without study trials: what it holds


def _write_records(path: Path, columns: Sequence[str], records: Iterable[Any]) -> None:
    write_csv(path, columns, ([getattr(record, column) for column in columns] for record in records))


def build_report(source: Path, out: Path, *, session_id: int | None = None) -> ReportFiles | SweepReportFiles | PolicyReportFiles:
    """Read SOURCE and write the report files into `out` (created if needed).

    In a trial store, the session `session_id`, else the latest session holding a study's or a sweep's
    trials (:func:`~twinscope.app.analysis.report_data.choose_session`); a sweep's report is
    :func:`~twinscope.app.analysis.sweep_report.build_sweep_report`'s.
    """
    source = Path(source)
    if (source / DATABASE_NAME).is_file():
        with TrialStore.open(source) as store:
            choice = choose_session(store, session_id)
        if choice.kind == "sweep":
            return build_sweep_report(source, out, session_id=choice.session_id)
        if choice.kind == "policies":
            return build_policy_report(source, out, session_id=choice.session_id)
        session_id = choice.session_id
    data = load_source(source, session_id=session_id)
    make_folder(out)
    tests = ttests(data.rows)
    statistics = group_statistics(data)
    trials_csv, ttests_csv, stats_csv = out / "trials.csv", out / "ttests.csv", out / "group_stats.csv"
    _write_records(trials_csv, TRIAL_COLUMNS, data.rows)
    _write_records(ttests_csv, TTEST_COLUMNS, tests)
    _write_records(stats_csv, STAT_COLUMNS, statistics)
    steps_csv = out / "steps.csv"
    _write_records(steps_csv, STEP_COLUMNS, data.steps)
    motion_csv, failures_csv = out / "motion.csv", out / "failures.csv"
    _write_records(motion_csv, MOTION_COLUMNS, data.motion)
    _write_records(failures_csv, FAILURE_COLUMNS, data.failures)
    tlx_csv = out / "workload_tlx.csv"
    _write_records(tlx_csv, TLX_COLUMNS, data.tlx)
    figures = tuple(save_figure(stem, caption, figure, out) for stem, caption, figure in make_figures(data)) if data.study else ()
    page = out / "report.html"
    page.write_text(_html(data, tests, statistics, figures) if data.study else _holdings_html(data))
    return ReportFiles(
        html=page,
        trials_csv=trials_csv,
        ttests_csv=ttests_csv,
        group_stats_csv=stats_csv,
        steps_csv=steps_csv,
        motion_csv=motion_csv,
        failures_csv=failures_csv,
        workload_tlx_csv=tlx_csv,
        figures=figures,
        trial_rows=len(data.rows),
        problems=data.problems,
        holdings=data.holdings,
    )


# --- HTML ----------------------------------------------------------------------------------------


def _what_it_is(data: ReportData) -> str:
    parts = [f"<p>Source: <code>{escape(data.source)}</code> ({escape(data.title)}).</p>"]
    if data.kind == "simulated" and data.synthetic:
        parts.append(
            '<p class="synthetic"><strong>SYNTHETIC results.</strong> These trials are simulated trainees (scripted, '
            "parameters sampled per subject), not people; their workload ratings are SYNTHETIC, from the workload model "
            "(<code>assets/workload/dlr.toml</code>), not answers of people. The learning model below is an assumption.</p>"
        )
    elif data.kind == "simulated":
        parts.append("<p>Trials from a trial store, not all of them scripted; workload ratings as the trials stored them.</p>")
    else:
        parts.append("<p>Recorded human trials of the DLR pilot study (paper 001) and the participants' own workload ratings.</p>")
    counts = {g: sorted({r.subject for r in data.rows if r.group == g}) for g in GROUPS}
    parts.append(
        "<p>Subjects: "
        + "; ".join(f"{g} group {len(names)} ({escape(', '.join(names)) or 'none'})" for g, names in counts.items())
        + f". Trials: {len({(r.subject, r.benchmark, r.trial_index) for r in data.rows})}, "
        f"rows (trial x skill): {len(data.rows)}.</p>"
    )
    if data.notes:
        parts.append("<ul>" + "".join(f"<li>{escape(note)}</li>" for note in data.notes) + "</ul>")
    return "\n".join(parts)


def _problems(data: ReportData) -> str:
    return listed(data.problems, f"{len(data.problems)} problems; everything else is reported.", "None: every input was whole.")


def _normalisation(data: ReportData) -> str:
    if data.maxima_from_data:
        how = (
            "Simulated study: the paper's method with the maxima taken from the data, the largest accumulated value "
            "over all subjects, trials and both benchmarks (pick and place share one maximum, follow_path has its own)."
        )
    else:
        how = "Human logs: the paper's fixed maxima (its published evaluation script)."
    rows = [(escape(skill), number(force, 6), number(torque, 6)) for skill, (force, torque) in data.maxima.items()]
    return (
        f"<p>{escape(how)} A maximum of 0 leaves the normalised value empty. Accumulated deviation = sum of the per-sample "
        "norms of the computed fixture force (translational) or torque (rotational) over the samples of a skill.</p>"
        + table(("skill", "force maximum [N]", "torque maximum [N m]"), rows, (False, True, True))
    )


def _learning_model(data: ReportData) -> str:
    if data.kind != "simulated":
        return ""
    model = data.cohort_model
    if model is None:
        return "<h2>Learning model</h2><p>No learning model is stored with this session.</p>"
    gain, sigma = model.get("gain", {}), model.get("jitter_sigma", {})
    gains = [(escape(name), number(value), number(sigma.get(name, 0.0))) for name, value in sorted(gain.items())]
    gains += [(escape(name), "0", number(value)) for name, value in sorted(sigma.items()) if name not in gain]
    subjects = [
        (
            escape(s["name"]),
            escape(s["group"]),
            escape(s.get("preset", "")),
            escape(", ".join(f"{k} = {v:.4g}" for k, v in sorted(s.get("parameters", {}).items()))),
        )
        for s in data.subjects
    ]
    return (
        "<h2>Cohort and learning model (an assumption)</h2>"
        f"<p>Subjects: {escape(model.get('subject_model', 'model not stored'))}; presets "
        f"{escape(', '.join(model.get('presets', [])))} with weights {escape(', '.join(number(w) for w in model.get('weights', [])))}.</p>"
        f"<p>Learning: {escape(model.get('learning_model', 'model not stored.'))} tau_trials = {number(model.get('tau_trials', math.nan))}, "
        f"guidance_transfer = {number(model.get('guidance_transfer', model.get('assisted_bonus', math.nan)))}.</p>"
        + table(("trainee parameter", "gain at full practice [-]", "jitter sigma [-]"), gains, (False, True, True))
        + "<p>Each subject's own parameter values before practice (SI units):</p>"
        + table(("subject", "group", "preset", "parameters"), subjects)
    )


def _ttests(tests: Sequence[TTest]) -> str:
    rows = [
        (
            str(t.benchmark),
            escape(t.group),
            escape(t.skill),
            escape(t.quantity),
            number(t.t),
            number(t.p, 3),
            str(t.n),
            number(t.p_paper, 3) or "-",
            escape(t.note),
        )
        for t in tests
    ]
    return (
        "<p>Two-sided related t-tests (<code>scipy.stats.ttest_rel</code>), first against last trial, per benchmark, "
        "group and skill; translational on the force sums, rotational on the torque sums (normalising does not change "
        "t). p &lt; 0.05 counts as significant in the paper. The last columns are the paper's p-values (all six "
        "participants) and why a cell is empty.</p>"
        + table(
            ("benchmark", "group", "skill", "quantity", "t", "p", "n", "p (paper)", "note"),
            rows,
            (True, False, False, False, True, True, True, True, False),
        )
    )


def _statistics(statistics: Sequence[GroupStatistic]) -> str:
    rows = [
        (str(s.benchmark), escape(s.group), str(s.trial_index), escape(s.skill), escape(s.quantity), number(s.mean), number(s.sd), str(s.n))
        for s in statistics
    ]
    return (
        "<details><summary>Group mean and population standard deviation per trial (also in group_stats.csv)</summary>"
        + table(
            ("benchmark", "group", "trial", "skill", "quantity", "mean", "sd", "n"),
            rows,
            (True, False, True, False, False, True, True, True),
        )
        + "</details>"
    )


def _per_ring(data: ReportData) -> str:
    """Per ring moved (step of the task): trials, how many placed it, mean skill durations and force sums, failures."""
    if not data.steps:
        return "<p>No per-ring records (human logs move one ring; their figures are above).</p>"
    keys = sorted({(r.benchmark, r.step, r.ring, r.goal_pin, r.assist) for r in data.steps})
    skills = sorted({r.skill for r in data.steps}, key=("pick", "follow_path", "place").index)
    rows = []
    for benchmark, step, ring, goal_pin, assist in keys:
        chosen = [r for r in data.steps if (r.benchmark, r.step, r.ring, r.goal_pin, r.assist) == (benchmark, step, ring, goal_pin, assist)]
        once = {(r.subject, r.trial_index): r for r in chosen}.values()  # failures and outcome: once per trial, not per skill
        cells = [str(benchmark), str(step), ring, goal_pin, "on" if assist else "off", str(len(once)), str(sum(r.placed for r in once))]
        for skill in skills:
            durations = [r.duration_s for r in chosen if r.skill == skill and math.isfinite(r.duration_s)]
            forces = [r.force_sum for r in chosen if r.skill == skill and math.isfinite(r.force_sum)]
            cells += [number(sum(durations) / len(durations)) if durations else "-", number(sum(forces) / len(forces)) if forces else "-"]
        cells += [str(sum(getattr(r, kind) for r in once)) for kind in FAILURES]
        rows.append(cells)
    header = ["benchmark", "step", "ring", "goal pin", "assistance", "trials", "placed"]
    header += [f"{skill} {what}" for skill in skills for what in ("mean duration [s]", "mean force sum [N]")]
    header += list(FAILURES)
    numeric = [False] * 5 + [True] * (len(header) - 5)
    return "<p>One row per ring moved (step of the task) and assistance; failures summed over the trials (also in steps.csv).</p>" + table(
        header, rows, numeric
    )


def _mean(values: Iterable[float | int | None]) -> str:
    finite = [float(v) for v in values if v is not None and math.isfinite(v)]
    return number(sum(finite) / len(finite)) if finite else ""


def _motion(data: ReportData) -> str:
    """Paper 003's metrics: group means per benchmark, assistance and segment; every trial's in a table below."""
    if not data.motion:
        return "<p>No trial with a series (or logged TCP and states) to measure.</p>"
    absent = "not in the logs" if data.kind == "human_log" else "not recorded"
    keys = sorted(
        {(r.benchmark, r.group, r.assist, r.segment) for r in data.motion}, key=lambda k: (k[0], k[1], k[2], _SEGMENTS.index(k[3]))
    )
    rows = []
    for benchmark, group, assist, segment in keys:
        chosen = [r for r in data.motion if (r.benchmark, r.group, r.assist, r.segment) == (benchmark, group, assist, segment)]
        handle = [r.handle_path_m for r in chosen]
        clutches = [r.clutch_count for r in chosen]
        rows.append(
            (
                str(benchmark),
                escape(group or "-"),
                "on" if assist else "off",
                escape(segment),
                str(len(chosen)),
                _mean(r.duration_s for r in chosen),
                _mean(handle) if any(h is not None for h in handle) else absent,
                _mean(r.handle_speed_mps for r in chosen) if any(h is not None for h in handle) else absent,
                _mean(r.tcp_path_m for r in chosen),
                _mean(r.tcp_speed_mps for r in chosen),
                _mean(clutches) if any(c is not None for c in clutches) else absent,
            )
        )
    header = (
        "benchmark",
        "group",
        "assistance",
        "segment",
        "trials",
        "mean time [s]",
        "mean handle path [m]",
        "mean handle speed [m/s]",
        "mean TCP path [m]",
        "mean TCP speed [m/s]",
        "mean clutch count",
    )
    per_trial = [
        (
            escape(r.trial),
            escape(r.subject),
            str(r.benchmark),
            str(r.trial_index or "-"),
            escape(r.segment),
            number(r.duration_s),
            number(r.handle_path_m) if r.handle_path_m is not None else absent,
            number(r.handle_speed_mps) if r.handle_speed_mps is not None else absent,
            number(r.tcp_path_m),
            number(r.tcp_speed_mps),
            str(r.clutch_count) if r.clutch_count is not None else absent,
        )
        for r in data.motion
    ]
    return (
        "<p>Paper 003's metrics (Section III-D): handle (master) path length M, time T, mean speed (paper 003's A is the "
        "instrument's, the TCP's), clutch count C; per skill (the samples in its SCT states) and the whole trial. "
        "Means over the trials of a group (also in motion.csv).</p>"
        + table(header, rows, (False,) * 4 + (True,) * 7)
        + "<details><summary>Every trial (also in motion.csv)</summary>"
        + table(("trial", "subject / operator", "benchmark", "trial index", "segment") + header[5:], per_trial, (False,) * 5 + (True,) * 6)
        + "</details>"
    )


_SEGMENTS = ("trial", "pick", "follow_path", "place")


def _failures(data: ReportData) -> str:
    """Paper 004's taxonomy: counts per trial and rates per attempt per group."""
    if not data.failures:
        return "<p>No trial with a series (or logged jaws, TCP and states) to classify.</p>"
    keys = sorted({(r.benchmark, r.group, r.assist) for r in data.failures})
    rows = []
    for benchmark, group, assist in keys:
        chosen = [r for r in data.failures if (r.benchmark, r.group, r.assist) == (benchmark, group, assist)]
        attempts = sum(r.attempts for r in chosen)
        cells = [str(benchmark), escape(group or "-"), "on" if assist else "off", str(len(chosen)), str(attempts)]
        for kind in FAILURE_KINDS:
            count = sum(getattr(r, kind) for r in chosen)
            cells.append(f"{count} ({number(count / attempts, 2)})" if attempts else str(count))
        rows.append(cells)
    per_trial = [
        [escape(r.trial), escape(r.subject), str(r.benchmark), str(r.trial_index or "-"), escape(r.outcome), str(r.attempts)]
        + [str(getattr(r, kind)) for kind in FAILURE_KINDS]
        + [escape(r.failure_times_s)]
        for r in data.failures
    ]
    kinds = [kind.replace("_", " ") for kind in FAILURE_KINDS]
    return (
        "<p>Paper 004's failure modes (Section III-B) for a ring and its goal pin: grasp failure (the jaws closed on no "
        "ring), pickup failure (held, lost before it was lifted clear), drop en route (lost after lifting, before the goal "
        "region), dropoff failure (released at the goal, not on the goal pin). Per group: count (failures per grasp "
        "attempt). How each is detected: <code>twinscope.app.analysis.failures</code>.</p>"
        + table(["benchmark", "group", "assistance", "trials", "attempts", *kinds], rows, [False] * 3 + [True] * 6)
        + table(
            ["trial", "subject / operator", "benchmark", "trial index", "outcome", "attempts", *kinds, "when [s]"],
            per_trial,
            [False] * 3 + [True] + [False] + [True] * 5 + [False],
        )
    )


def _nasa_tlx(data: ReportData, statistics: Sequence[GroupStatistic]) -> str:
    """NASA-TLX beside the OWS: raw and weighted per benchmark, group and trial, then every rated trial."""
    if not data.tlx:
        return "<p>No trial of this session is rated on NASA-TLX; its workload is the Overall Workload Scale's (Figure 8).</p>"
    synthetic = sum(t.synthetic for t in data.tlx)
    told = (
        f"<p>{len(data.tlx)} trials rated on NASA-TLX (six subscales 0-100, performance 0 perfect; raw = their mean, "
        "weighted = sum(weight x rating) / 15 with the weights of the 15 pairwise comparisons, empty without them). "
        f"<strong>{synthetic} of them SYNTHETIC</strong>: modelled from the trial's duration, failures, clutches, hand force and "
        f"path (<code>twinscope.app.trials.workload.TlxModel</code>), not answers of people; {len(data.tlx) - synthetic} "
        "rated by people in the station. Figure 8 and the workload statistics above stay the Overall Workload Scale's.</p>"
    )
    by_cell = {(s.benchmark, s.group, s.trial_index, s.quantity): s for s in statistics if s.quantity.startswith("workload_tlx_")}
    cells = sorted({(t.benchmark, t.group, t.trial_index) for t in data.tlx}, key=lambda c: (c[0], GROUPS.index(c[1]), c[2]))
    groups = []
    for benchmark, group, trial_index in cells:
        raw, weighted = (by_cell[(benchmark, group, trial_index, f"workload_tlx_{q}")] for q in ("raw", "weighted"))
        n_synthetic = sum(t.synthetic for t in data.tlx if (t.benchmark, t.group, t.trial_index) == (benchmark, group, trial_index))
        groups.append(
            (str(benchmark), escape(group), str(trial_index), number(raw.mean), number(raw.sd), str(raw.n), number(weighted.mean),
             number(weighted.sd), str(weighted.n), str(n_synthetic))
        )  # fmt: skip
    trials = [
        (str(t.trial_id), escape(t.subject), escape(t.group), str(t.benchmark), str(t.trial_index), "on" if t.assist else "off",
         *(str(getattr(t, name)) for name in SUBSCALES), number(t.raw), number(t.weighted) or "-",
         "SYNTHETIC (model)" if t.synthetic else f"person ({escape(t.rater)})")
        for t in data.tlx
    ]  # fmt: skip
    return (
        told
        + table(
            ("benchmark", "group", "trial", "raw mean", "raw sd", "n", "weighted mean", "weighted sd", "n", "synthetic"),
            groups,
            (True, False, True, True, True, True, True, True, True, True),
        )
        + "<p>Every rated trial (also in workload_tlx.csv):</p>"
        + table(
            (
                "trial",
                "subject",
                "group",
                "benchmark",
                "trial #",
                "assistance",
                *(name.replace("_", " ") for name in SUBSCALES),
                "raw TLX",
                "weighted TLX",
                "rated by",
            ),
            trials,
            (True, False, False, True, True, False, *([True] * (len(SUBSCALES) + 2)), False),
        )
    )


def _holdings_html(data: ReportData) -> str:
    """The page of a session without study trials: what it holds, its motion and failures."""
    title = "twinscope report: a session without study trials"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title><style>{STYLE}</style></head>
<body>
<h1>{escape(title)}</h1>
<p>Source: <code>{escape(data.source)}</code> ({escape(data.title)}). The paper's figures and statistics need study
trials (subjects in a group, trial indices 1..5): this session has none, so none are drawn.</p>
<h2>What the session holds</h2>
<ul>{"".join(f"<li>{escape(line)}</li>" for line in data.holdings)}</ul>
<h2>Problems with the input</h2>
{_problems(data)}
<h2>Motion per skill</h2>
{_motion(data)}
<h2>Failures</h2>
{_failures(data)}
<h2>Files</h2>
<p><a href="motion.csv">motion.csv</a>, <a href="failures.csv">failures.csv</a>.</p>
</body></html>
"""


def _html(data: ReportData, tests: Sequence[TTest], statistics: Sequence[GroupStatistic], figures: Sequence[FigureFile]) -> str:
    title = "twinscope report" + (" (SYNTHETIC)" if data.synthetic else " (human logs)" if data.kind == "human_log" else "")
    names = ("trials.csv", "steps.csv", "ttests.csv", "group_stats.csv", "workload_tlx.csv", "motion.csv", "failures.csv")
    files = ", ".join(f'<a href="{name}">{name}</a>' for name in names)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title><style>{STYLE}</style></head>
<body>
<h1>{escape(title)}</h1>
{_what_it_is(data)}
<h2>Problems with the input</h2>
{_problems(data)}
<h2>Normalisation</h2>
{_normalisation(data)}
{_learning_model(data)}
<h2>Figures</h2>
{figures_html(figures)}
<h2>Learning effect: t-tests</h2>
{_ttests(tests)}
<h2>Group statistics</h2>
{_statistics(statistics)}
<h2>Per ring moved</h2>
{_per_ring(data)}
<h2>Motion per skill</h2>
{_motion(data)}
<h2>Failures</h2>
{_failures(data)}
<h2>Workload: NASA-TLX</h2>
{_nasa_tlx(data, statistics)}
<h2>Files</h2>
<p>{files}; every figure as PNG and SVG.</p>
</body></html>
"""
