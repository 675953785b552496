"""`twinscope report` on a parameter sweep: every metric against every swept parameter, 95 % intervals, per preset.

A sweep's trials (``twinscope sweep``, one store session) carry ``sweep`` in their summary::

    {"name": "path-stiffness", "swept": ["follow_path.path_guide.stiffness", "assist"],
     "parameters": {"follow_path.path_guide.stiffness": 1500.0, "assist": true},
     "preset": "novice", "subject": null, "seed_index": 3, "cell": 7}

``swept`` lists the swept parameters in the spec's order, ``parameters`` the cell's values (numbers, or
booleans and strings such as ``assist``), ``preset`` the trainee preset (a cohort subject's, when
``subject`` names one), ``cell`` the grid cell's index. Written into OUT by :func:`build_sweep_report`:

- ``sweep_cells.csv``: one row per (cell, preset): ``cell``, each swept parameter's value, ``preset``,
  ``n`` trials, and per metric ``<metric>_mean``, ``_ci_low``, ``_ci_high`` and ``_n`` (the trials it
  is computed over);
- ``sweep_trials.csv``: one row per trial reported: its cell, swept values, preset, subject, seed
  index, seed, outcome and raw metrics (a skill never reached: empty force sum);
- ``sweep_<metric>_vs_<parameter>.png`` (and ``.svg``) per metric and numeric swept parameter: a panel
  per value of the non-numeric swept parameters, one line per preset, mean and 95 % interval as error
  bars; each point pools the trials of every value of the other numeric parameters (averaged over them);
- ``report.html``: what the sweep is, the figures, the cells, the trials left out and why.

Metrics (:func:`sweep_metrics`): ``success_rate``, placed / trials, with the Wilson score interval;
``duration_s`` of the placed trials; ``<skill>_force_sum`` per skill of the benchmark (the paper's
accumulated deviation, over the trials that reached the skill); ``workload`` (the trial's Overall
Workload Scale rating); ``max_rendered_force_N``; these with Student-t intervals (sample sd, n - 1
degrees of freedom). With fewer than 2 values the interval is empty (NaN), never made up. Trials
aborted (an e-stop, a stall, a stop signal) or not complete (failed, incomplete) are left out and named.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, assert_never

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats

from twinscope.app.analysis.report_data import BENCHMARK_SKILLS, ReportError, is_sweep_trial
from twinscope.app.analysis.report_figures import FigureFile, save_figure
from twinscope.app.analysis.report_page import STYLE, escape, figures_html, listed, make_folder, number, table, write_csv
from twinscope.app.trials.store import TrialRecord, TrialStore

__all__ = [
    "CONFIDENCE",
    "Estimate",
    "Metric",
    "SweepData",
    "SweepReportFiles",
    "SweepTrial",
    "build_sweep_report",
    "estimate",
    "load_sweep",
    "sweep_metrics",
    "t_interval",
    "wilson_interval",
]

CONFIDENCE = 0.95
SKILL_ORDER = ("pick", "follow_path", "place")
Interval = Literal["wilson", "t"]
ParameterValue = bool | int | float | str
PRESET_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b")
LINE_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"))


# --- statistics ----------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Estimate:
    """A metric over some trials: its mean and interval (NaN: no values; the interval NaN when n < 2)."""

    mean: float
    ci_low: float
    ci_high: float
    n: int


def t_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> Estimate:
    """Mean of the finite values and its Student-t interval: mean ± t(1 - alpha/2, n - 1) s / sqrt(n), s the sample sd."""
    finite = np.array([v for v in values if math.isfinite(v)], dtype=float)
    n = int(finite.size)
    mean = float(finite.mean()) if n else math.nan
    if n < 2:
        return Estimate(mean=mean, ci_low=math.nan, ci_high=math.nan, n=n)
    half = float(stats.t.ppf(0.5 + confidence / 2.0, n - 1)) * float(finite.std(ddof=1)) / math.sqrt(n)
    return Estimate(mean=mean, ci_low=mean - half, ci_high=mean + half, n=n)


def wilson_interval(successes: int, n: int, confidence: float = CONFIDENCE) -> Estimate:
    """Success rate `successes` / `n` and its Wilson score interval (z the normal quantile of 1 - alpha/2)."""
    rate = successes / n if n else math.nan
    if n < 2:
        return Estimate(mean=rate, ci_low=math.nan, ci_high=math.nan, n=n)
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    denominator = 1.0 + z * z / n
    centre = (rate + z * z / (2.0 * n)) / denominator
    half = z * math.sqrt(rate * (1.0 - rate) / n + z * z / (4.0 * n * n)) / denominator
    # the rate lies inside the interval and it inside [0, 1]; min and max keep rounding from moving an end across them
    return Estimate(mean=rate, ci_low=min(rate, max(0.0, centre - half)), ci_high=max(rate, min(1.0, centre + half)), n=n)


# --- what is read --------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SweepTrial:
    """One reported trial of a sweep and its raw metrics."""

    trial_id: int
    cell: int
    parameters: Mapping[str, ParameterValue]  # swept parameter -> the cell's value
    preset: str
    subject: str | None  # a cohort subject's name
    seed_index: int
    seed: int | None
    outcome: str  # placed | timeout | invalid
    success: bool  # placed
    duration_s: float  # the whole trial [s]
    force_sum: Mapping[str, float]  # per skill [N], sum of per-sample fixture force norms; NaN: never reached
    workload: float  # Overall Workload Scale 0..20
    max_rendered_force_N: float


@dataclass(frozen=True, kw_only=True)
class Metric:
    """A figure computed per cell: `value` of each trial (NaN: not counted), with a Wilson or Student-t interval."""

    name: str  # CSV column stem and file name part
    label: str  # axis label, with its unit
    interval: Interval
    over: str  # which trials count, for captions
    value: Callable[[SweepTrial], float]


def sweep_metrics(skills: Sequence[str]) -> tuple[Metric, ...]:
    """The metrics of a sweep report, `skills` those of the sweep's benchmark."""

    def force_sum(skill: str) -> Callable[[SweepTrial], float]:
        return lambda trial: trial.force_sum[skill]

    return (
        Metric(
            name="success_rate",
            label="success rate (placed / trials) [-]",
            interval="wilson",
            over="all trials",
            value=lambda t: float(t.success),
        ),
        Metric(
            name="duration_s",
            label="task duration [s]",
            interval="t",
            over="the placed trials",
            value=lambda t: t.duration_s if t.success else math.nan,
        ),
        *(
            Metric(
                name=f"{skill}_force_sum",
                label=f"{skill} deviation (fixture force sum) [N]",
                interval="t",
                over=f"the trials that reached {skill}",
                value=force_sum(skill),
            )
            for skill in skills
        ),
        Metric(name="workload", label="workload (OWS, 0..20)", interval="t", over="all trials", value=lambda t: t.workload),
        Metric(
            name="max_rendered_force_N",
            label="largest rendered force [N]",
            interval="t",
            over="all trials",
            value=lambda t: t.max_rendered_force_N,
        ),
    )


def estimate(metric: Metric, trials: Sequence[SweepTrial]) -> Estimate:
    """`metric` over `trials` (those where its value is a number)."""
    values = [metric.value(trial) for trial in trials]
    match metric.interval:
        case "wilson":
            return wilson_interval(int(sum(values)), len(values))
        case "t":
            return t_interval(values)
        case _:
            assert_never(metric.interval)


@dataclass(frozen=True, kw_only=True)
class SweepData:
    source: Path
    session_id: int
    session_label: str
    name: str
    swept: tuple[str, ...]  # in the spec's order
    skills: tuple[str, ...]  # of the sweep's benchmarks
    trials: tuple[SweepTrial, ...]  # reported, by cell, preset, subject and seed index
    left_out: tuple[str, ...]  # trials not reported, each with why
    synthetic: bool  # every reported trial is a scripted trainee's

    def numeric(self) -> tuple[str, ...]:
        """The swept parameters whose every value is a number (not a boolean or a string)."""
        return tuple(
            p
            for p in self.swept
            if all(isinstance(t.parameters[p], int | float) and not isinstance(t.parameters[p], bool) for t in self.trials)
        )

    def values(self, parameter: str) -> list[ParameterValue]:
        return sorted({t.parameters[parameter] for t in self.trials}, key=_order)


def _order(value: ParameterValue) -> tuple[int, float, str]:
    """Numbers by value, then booleans, then strings."""
    if isinstance(value, bool):
        return (1, float(value), "")
    if isinstance(value, int | float):
        return (0, float(value), "")
    return (2, 0.0, str(value))


def _where(record: TrialRecord) -> str:
    sweep = (record.summary or {}).get("sweep")
    if not isinstance(sweep, dict):
        return f"trial {record.trial_id} ({record.trainee}, seed {record.seed})"
    who = f"{sweep.get('preset', record.trainee)}" + (f" {sweep['subject']}" if sweep.get("subject") else "")
    return f"trial {record.trial_id} (cell {sweep.get('cell')}, {who}, seed index {sweep.get('seed_index')}, seed {record.seed})"


def _trial(record: TrialRecord, swept: tuple[str, ...], skills: Sequence[str]) -> SweepTrial:
    summary = record.summary or {}
    sweep = summary["sweep"]
    try:
        parameters = {p: sweep["parameters"][p] for p in swept}
        skill_figures = {skill: summary["skills"][skill] for skill in skills}
        return SweepTrial(
            trial_id=record.trial_id,
            cell=int(sweep["cell"]),
            parameters=parameters,
            preset=str(sweep["preset"]),
            subject=sweep["subject"],
            seed_index=int(sweep["seed_index"]),
            seed=record.seed,
            outcome=str(record.outcome),
            success=record.outcome == "placed",
            duration_s=float(summary["duration_s"]),
            force_sum={
                skill: float(values["force_sum"]) if values["duration_s"] > 0 else math.nan for skill, values in skill_figures.items()
            },
            workload=math.nan if summary["workload"] is None else float(summary["workload"]),
            max_rendered_force_N=float(summary["max_rendered_force_N"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ReportError(f"{_where(record)}: its summary's sweep record or metrics are not what a sweep stores ({exc!r})") from None


def load_sweep(folder: Path, session_id: int) -> SweepData:
    """The sweep in session `session_id` of the trial store in `folder`."""
    with TrialStore.open(folder) as store:
        store.subjects(session_id)  # raises StoreError naming a session that does not exist
        label = next(s.label for s in store.sessions() if s.session_id == session_id)
        records = store.trials(session_id=session_id, status=None)
    first = next((record for record in records if is_sweep_trial(record)), None)
    if first is None:
        raise ReportError(f"session {session_id} of {folder} holds no sweep trials (none carries 'sweep' in its summary)")
    name, swept = str(first.summary["sweep"]["name"]), tuple(first.summary["sweep"]["swept"])  # type: ignore[index]
    kept: list[TrialRecord] = []
    dropped: list[tuple[TrialRecord, str]] = []  # (trial, why it is left out)
    seen: dict[tuple[Any, ...], int] = {}
    for record in records:
        where = _where(record)
        sweep = (record.summary or {}).get("sweep")
        if record.status == "failed":  # could not run (an error in a worker): no results
            dropped.append((record, f"{where} failed ({record.status_note})"))
        elif record.status != "complete":
            dropped.append((record, f"{where} is {record.status}: {record.status_note or 'no note'}"))
        elif record.outcome == "aborted":
            dropped.append((record, f"{where} was aborted ({(record.summary or {}).get('abort_reason') or 'no reason'})"))
        elif not isinstance(sweep, dict):
            dropped.append((record, f"{where} carries no sweep record: not a trial of the sweep"))
        elif (sweep.get("name"), tuple(sweep.get("swept", ()))) != (name, swept):
            dropped.append(
                (record, f"{where} is of sweep {sweep.get('name')!r} over {sweep.get('swept')}, not {name!r} over {list(swept)}")
            )
        elif (key := (sweep.get("cell"), sweep.get("preset"), sweep.get("subject"), sweep.get("seed_index"))) in seen:
            dropped.append((record, f"{where}: a second complete trial of this cell, preset and seed (trial {seen[key]} is used)"))
        else:
            seen[key] = record.trial_id
            kept.append(record)
    run_again = {record.trial_key: record.trial_id for record in kept if record.trial_key is not None}  # a resume ran the key again
    left_out = [
        f"{why}; left out" + (f", run again as trial {run_again[record.trial_key]}" if record.trial_key in run_again else "")
        for record, why in dropped
    ]
    benchmarks = {record.benchmark for record in kept}
    skills = tuple(s for s in SKILL_ORDER if any(s in BENCHMARK_SKILLS.get(b, SKILL_ORDER) for b in benchmarks))
    trials = sorted((_trial(record, swept, skills) for record in kept), key=lambda t: (t.cell, t.preset, t.subject or "", t.seed_index))
    return SweepData(
        source=folder,
        session_id=session_id,
        session_label=label,
        name=name,
        swept=swept,
        skills=skills,
        trials=tuple(trials),
        left_out=tuple(left_out),
        synthetic=bool(kept) and all(record.synthetic for record in kept),
    )


# --- figures -------------------------------------------------------------------------------------


def _file_part(parameter: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]", "_", parameter)


def _interval_name(metric: Metric) -> str:
    return {"wilson": "Wilson score", "t": "Student-t"}[metric.interval]


def _metric_figure(data: SweepData, metric: Metric, parameter: str) -> tuple[str, str, Figure]:
    """`metric` against the numeric `parameter`: a panel per value of the non-numeric swept parameters, a line per preset."""
    numeric = data.numeric()
    others = [p for p in numeric if p != parameter]
    categorical = [p for p in data.swept if p not in numeric]
    presets = sorted({t.preset for t in data.trials})
    combos = sorted({tuple(t.parameters[p] for p in categorical) for t in data.trials}, key=lambda c: tuple(map(_order, c))) or [()]
    figure = Figure(figsize=(1.0 + 4.6 * len(combos), 4.4), layout="constrained")
    FigureCanvasAgg(figure)
    axes = np.asarray(figure.subplots(1, len(combos), squeeze=False, sharex=True, sharey=True))[0]
    for ax, combo in zip(axes, combos, strict=True):
        drew = False
        for i, preset in enumerate(presets):
            line = [t for t in data.trials if t.preset == preset and tuple(t.parameters[p] for p in categorical) == combo]
            xs = sorted({float(t.parameters[parameter]) for t in line})
            if not xs:
                continue
            found = [estimate(metric, [t for t in line if float(t.parameters[parameter]) == x]) for x in xs]
            means = np.array([e.mean for e in found])
            below = np.array([e.mean - e.ci_low for e in found])
            above = np.array([e.ci_high - e.mean for e in found])
            style, marker = LINE_STYLES[i % len(LINE_STYLES)]
            ax.errorbar(
                xs, means, yerr=np.vstack([below, above]), color=PRESET_COLOURS[i % len(PRESET_COLOURS)], ls=style, marker=marker,
                ms=4, capsize=3, lw=1.3, label=preset,
            )  # fmt: skip
            drew = drew or bool(np.isfinite(means).any())
        if not drew:
            ax.text(0.5, 0.5, f"no data: no value over\n{metric.over}", transform=ax.transAxes, ha="center", va="center", color="0.35")
        if metric.interval == "wilson":
            ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(parameter)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
        if categorical:
            ax.set_title(", ".join(f"{p} = {v}" for p, v in zip(categorical, combo, strict=True)), fontsize=10)
    axes[0].set_ylabel(metric.label)
    figure.suptitle(f"{data.name}: {metric.name} against {parameter} (mean and 95 % interval)", fontsize=11)
    caption = (
        f"{metric.label} against {parameter}: mean and 95 % {_interval_name(metric)} interval over {metric.over}, "
        + (f"a panel per value of {', '.join(categorical)}, " if categorical else "")
        + "one line per preset"
        + "; a point of fewer than 2 trials has no interval."
    )
    if others:
        caption += (
            f" Averaged over {', '.join(others)}: each point pools the trials of every value of "
            f"{'it' if len(others) == 1 else 'them'} (sweep_cells.csv keeps every cell)."
        )
    if data.synthetic:
        caption += " SYNTHETIC: scripted trainees."
    return f"sweep_{metric.name}_vs_{_file_part(parameter)}", caption, figure


# --- files ---------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SweepReportFiles:
    html: Path
    cells_csv: Path
    trials_csv: Path
    figures: tuple[FigureFile, ...]
    cell_rows: int  # rows of sweep_cells.csv: (cell, preset) pairs
    trial_rows: int  # rows of sweep_trials.csv: one per trial reported
    problems: tuple[str, ...]  # the trials left out, each with why


def _cells(data: SweepData) -> list[tuple[SweepTrial, list[SweepTrial]]]:
    """(first trial, trials) per (cell, preset), in that order."""
    groups: dict[tuple[int, str], list[SweepTrial]] = {}
    for trial in data.trials:
        groups.setdefault((trial.cell, trial.preset), []).append(trial)
    return [(trials[0], trials) for _, trials in sorted(groups.items())]


def _unique(columns: list[str], what: str) -> list[str]:
    """`columns`, refused when a swept parameter has the name of another column."""
    twice = sorted({c for c in columns if columns.count(c) > 1})
    if twice:
        raise ReportError(f"swept parameter {twice[0]!r} has the name of a column of {what}; its columns are: {', '.join(columns)}")
    return columns


def build_sweep_report(source: Path, out: Path, *, session_id: int) -> SweepReportFiles:
    """Read the sweep in session `session_id` of the trial store `source` and write its report into `out`."""
    data = load_sweep(Path(source), session_id)
    metrics = sweep_metrics(data.skills)
    cell_columns = _unique(
        ["cell", *data.swept, "preset", "n", *(f"{m.name}_{part}" for m in metrics for part in ("mean", "ci_low", "ci_high", "n"))],
        "sweep_cells.csv",
    )
    trial_columns = _unique(
        ["trial_id", "cell", *data.swept, "preset", "subject", "seed_index", "seed", "outcome", "success", "duration_s"]
        + [*(f"{s}_force_sum" for s in data.skills), "workload", "max_rendered_force_N"],
        "sweep_trials.csv",
    )
    make_folder(out)
    cells = _cells(data)
    cells_csv, trials_csv = out / "sweep_cells.csv", out / "sweep_trials.csv"
    cell_rows = []
    for first, trials in cells:
        row: list[Any] = [first.cell, *(first.parameters[p] for p in data.swept), first.preset, len(trials)]
        for metric in metrics:
            found = estimate(metric, trials)
            row += [found.mean, found.ci_low, found.ci_high, found.n]
        cell_rows.append(row)
    write_csv(cells_csv, cell_columns, cell_rows)
    write_csv(
        trials_csv,
        trial_columns,
        (
            [t.trial_id, t.cell, *(t.parameters[p] for p in data.swept), t.preset, t.subject, t.seed_index, t.seed, t.outcome, t.success]
            + [t.duration_s, *(t.force_sum[s] for s in data.skills), t.workload, t.max_rendered_force_N]
            for t in data.trials
        ),
    )
    figures = tuple(save_figure(*_metric_figure(data, metric, parameter), out) for parameter in data.numeric() for metric in metrics)
    page = out / "report.html"
    page.write_text(_html(data, metrics, cells, figures))
    return SweepReportFiles(
        html=page,
        cells_csv=cells_csv,
        trials_csv=trials_csv,
        figures=figures,
        cell_rows=len(cell_rows),
        trial_rows=len(data.trials),
        problems=data.left_out,
    )


def _shown(value: ParameterValue) -> str:
    return number(value) if isinstance(value, float) else escape(value)


def _what_it_is(data: SweepData) -> str:
    presets = sorted({t.preset for t in data.trials})
    subjects = sorted({t.subject for t in data.trials if t.subject})
    seeds = {(t.cell, t.preset): 0 for t in data.trials}
    for t in data.trials:
        seeds[(t.cell, t.preset)] += 1
    parts = [
        f"<p>Sweep <strong>{escape(data.name)}</strong>, session {data.session_id} ({escape(data.session_label)}) of the trial store "
        f"<code>{escape(data.source)}</code>: {len(data.trials)} trials reported in {len({t.cell for t in data.trials})} cells, "
        f"{len(data.left_out)} left out. Presets: {escape(', '.join(presets)) or 'none'}"
        + (f"; cohort subjects: {escape(', '.join(subjects))}" if subjects else "")
        + f". Trials per cell and preset: {min(seeds.values(), default=0)} to {max(seeds.values(), default=0)}.</p>"
    ]
    if data.synthetic:
        parts.append(
            '<p class="synthetic"><strong>SYNTHETIC results.</strong> These trials are scripted trainees (simulated, their '
            "motion a model's), not people; their workload ratings are SYNTHETIC, from the workload model "
            "(<code>assets/workload/dlr.toml</code>). Use them to choose what to test with people, not as findings about people.</p>"
        )
    else:
        parts.append("<p>Trials from a trial store, not all of them scripted; workload ratings as the trials stored them.</p>")
    rows = [(escape(p), "number" if p in data.numeric() else "choice", ", ".join(_shown(v) for v in data.values(p))) for p in data.swept]
    parts.append("<p>Swept parameters, in the spec's order:</p>" + table(("parameter", "kind", "values"), rows))
    return "\n".join(parts)


def _left_out(data: SweepData) -> str:
    return listed(
        data.left_out, f"{len(data.left_out)} trials are not in the figures and tables:", "None: every trial of the session is reported."
    )


def _method(metrics: Sequence[Metric]) -> str:
    rows = [(escape(m.name), escape(m.label), _interval_name(m), escape(m.over)) for m in metrics]
    return (
        "<p>Per cell and preset, each metric's mean and 95 % interval: the Wilson score interval for the success rate, the "
        "Student-t interval (sample standard deviation, n - 1 degrees of freedom) for the others. With fewer than 2 values the "
        "interval is left empty. A skill's force sum is the paper's accumulated deviation (sum of the per-sample norms of the "
        "computed fixture force over the skill's samples); a trial that never reached the skill does not count for it.</p>"
        + table(("metric", "what", "interval", "over"), rows)
    )


def _cells_table(data: SweepData, metrics: Sequence[Metric], cells: Sequence[tuple[SweepTrial, list[SweepTrial]]]) -> str:
    def shown(found: Estimate) -> str:
        if found.n == 0:
            return "-"
        interval = f" [{number(found.ci_low)}, {number(found.ci_high)}]" if math.isfinite(found.ci_low) else ""
        return f"{number(found.mean)}{interval} (n {found.n})"

    rows = [
        [str(first.cell), *(_shown(first.parameters[p]) for p in data.swept), escape(first.preset), str(len(trials))]
        + [shown(estimate(m, trials)) for m in metrics]
        for first, trials in cells
    ]
    header = ["cell", *data.swept, "preset", "trials", *(m.name for m in metrics)]
    return (
        "<details><summary>Every cell and preset: mean [95 % interval] (n), also in sweep_cells.csv</summary>"
        + table(header, rows, [True] + [False] * (len(data.swept) + 1) + [True] * (len(metrics) + 1))
        + "</details>"
    )


def _html(
    data: SweepData, metrics: Sequence[Metric], cells: Sequence[tuple[SweepTrial, list[SweepTrial]]], figures: Sequence[FigureFile]
) -> str:
    title = f"twinscope sweep report: {data.name}" + (" (SYNTHETIC)" if data.synthetic else "")
    files = ", ".join(f'<a href="{name}">{name}</a>' for name in ("sweep_cells.csv", "sweep_trials.csv"))
    shown_figures = (
        figures_html(figures)
        if figures
        else "<p>No numeric swept parameter: nothing to plot against; sweep_cells.csv holds every cell's metrics.</p>"
    )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{escape(title)}</title><style>{STYLE}</style></head>
<body>
<h1>{escape(title)}</h1>
{_what_it_is(data)}
<h2>Trials left out</h2>
{_left_out(data)}
<h2>Metrics and intervals</h2>
{_method(metrics)}
<h2>Figures</h2>
{shown_figures}
<h2>Cells</h2>
{_cells_table(data, metrics, cells)}
<h2>Files</h2>
<p>{files}; every figure as PNG and SVG.</p>
</body></html>
"""
