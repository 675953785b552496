"""`twinscope report SOURCE --out DIR`: the paper's figures and statistics of a study.

SOURCE is a trial store (a simulated study, :mod:`twinscope.app.trials.study`) or a folder of the original
study's logs; what is read and how it is computed is in :mod:`twinscope.app.analysis.report_data`. Written
into DIR:

- ``report.html``: self-contained (figures embedded as PNG data, no external address), opens offline;
- every figure as ``<name>.png`` and ``<name>.svg``;
- ``trials.csv``: one row per trial and skill (:class:`~twinscope.app.analysis.report_data.SkillRow` fields);
- ``ttests.csv``: the first-vs-last related t-tests, one row per cell of the paper's table;
- ``group_stats.csv``: group mean and sd per benchmark, trial, skill and quantity;
- ``steps.csv``: simulated trials, one row per ring moved (step of the task) and skill, with the
  step's failures (:class:`~twinscope.app.analysis.report_data.StepRow` fields).

Empty numbers (NaN) are written as empty CSV fields. Problems with the input (missing, truncated or
empty log files, incomplete or failed trials) are listed in the report; everything whole is still reported.
"""

from __future__ import annotations

import base64
import csv
import dataclasses
import html
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twinscope.app.analysis.report_data import (
    GROUPS,
    GroupStatistic,
    ReportData,
    ReportError,
    SkillRow,
    StepRow,
    TTest,
    group_statistics,
    load_source,
    ttests,
)
from twinscope.app.analysis.report_figures import FigureFile, make_figures, save_figure

__all__ = ["TRIAL_COLUMNS", "TTEST_COLUMNS", "ReportFiles", "build_report"]

TRIAL_COLUMNS = tuple(f.name for f in dataclasses.fields(SkillRow))
TTEST_COLUMNS = ("benchmark", "group", "skill", "quantity", "t", "p", "n", "p_paper", "note")
STAT_COLUMNS = tuple(f.name for f in dataclasses.fields(GroupStatistic))
STEP_COLUMNS = tuple(f.name for f in dataclasses.fields(StepRow))
FAILURES = ("grasp_failure", "drop_en_route", "dropoff_failure", "pad_collisions")  # paper 004's taxonomy, plus pad touches


@dataclass(frozen=True, kw_only=True)
class ReportFiles:
    html: Path
    trials_csv: Path
    ttests_csv: Path
    group_stats_csv: Path
    steps_csv: Path
    figures: tuple[FigureFile, ...]
    trial_rows: int
    problems: tuple[str, ...]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def _write_csv(path: Path, columns: Sequence[str], records: Iterable[Any]) -> None:
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow(columns)
        for record in records:
            writer.writerow([_cell(getattr(record, column)) for column in columns])


def build_report(source: Path, out: Path, *, session_id: int | None = None) -> ReportFiles:
    """Read SOURCE and write the report files into `out` (created if needed)."""
    data = load_source(source, session_id=session_id)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create the report folder {out}: {exc.strerror}") from exc
    tests = ttests(data.rows)
    statistics = group_statistics(data)
    trials_csv, ttests_csv, stats_csv = out / "trials.csv", out / "ttests.csv", out / "group_stats.csv"
    _write_csv(trials_csv, TRIAL_COLUMNS, data.rows)
    _write_csv(ttests_csv, TTEST_COLUMNS, tests)
    _write_csv(stats_csv, STAT_COLUMNS, statistics)
    steps_csv = out / "steps.csv"
    _write_csv(steps_csv, STEP_COLUMNS, data.steps)
    figures = tuple(save_figure(stem, caption, figure, out) for stem, caption, figure in make_figures(data))
    page = out / "report.html"
    page.write_text(_html(data, tests, statistics, figures))
    return ReportFiles(
        html=page,
        trials_csv=trials_csv,
        ttests_csv=ttests_csv,
        group_stats_csv=stats_csv,
        steps_csv=steps_csv,
        figures=figures,
        trial_rows=len(data.rows),
        problems=data.problems,
    )


# --- HTML ----------------------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 72em; margin: 1em auto; padding: 0 1em; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #444; }
.synthetic { background: #fff3cd; border: 1px solid #e0c060; padding: 0.5em 0.8em; }
.problems li { color: #8a1c1c; }
code { font-size: 0.9em; }
"""


def _e(value: object) -> str:
    return html.escape(str(value))


def _number(value: float, digits: int = 4) -> str:
    return "" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.{digits}g}"


def _table(header: Sequence[str], rows: Iterable[Sequence[str]], numeric: Sequence[bool] | None = None) -> str:
    numeric = numeric or [False] * len(header)
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join(
        "<tr>" + "".join(f'<td class="num">{c}</td>' if num else f"<td>{c}</td>" for c, num in zip(row, numeric, strict=True)) + "</tr>"
        for row in rows
    )
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _what_it_is(data: ReportData) -> str:
    parts = [f"<p>Source: <code>{_e(data.source)}</code> ({_e(data.title)}).</p>"]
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
        + "; ".join(f"{g} group {len(names)} ({_e(', '.join(names)) or 'none'})" for g, names in counts.items())
        + f". Trials: {len({(r.subject, r.benchmark, r.trial_index) for r in data.rows})}, "
        f"rows (trial x skill): {len(data.rows)}.</p>"
    )
    if data.notes:
        parts.append("<ul>" + "".join(f"<li>{_e(note)}</li>" for note in data.notes) + "</ul>")
    return "\n".join(parts)


def _problems(data: ReportData) -> str:
    if not data.problems:
        return "<p>None: every input was whole.</p>"
    return (
        f"<p>{len(data.problems)} problems; everything else is reported.</p>"
        '<ul class="problems">' + "".join(f"<li>{_e(p)}</li>" for p in data.problems) + "</ul>"
    )


def _normalisation(data: ReportData) -> str:
    if data.maxima_from_data:
        how = (
            "Simulated study: the paper's method with the maxima taken from the data, the largest accumulated value "
            "over all subjects, trials and both benchmarks (pick and place share one maximum, follow_path has its own)."
        )
    else:
        how = "Human logs: the paper's fixed maxima (its published evaluation script)."
    rows = [(_e(skill), _number(force, 6), _number(torque, 6)) for skill, (force, torque) in data.maxima.items()]
    return (
        f"<p>{_e(how)} A maximum of 0 leaves the normalised value empty. Accumulated deviation = sum of the per-sample "
        "norms of the computed fixture force (translational) or torque (rotational) over the samples of a skill.</p>"
        + _table(("skill", "force maximum [N]", "torque maximum [N m]"), rows, (False, True, True))
    )


def _learning_model(data: ReportData) -> str:
    if data.kind != "simulated":
        return ""
    model = data.cohort_model
    if model is None:
        return "<h2>Learning model</h2><p>No learning model is stored with this session.</p>"
    gain, sigma = model.get("gain", {}), model.get("jitter_sigma", {})
    gains = [(_e(name), _number(value), _number(sigma.get(name, 0.0))) for name, value in sorted(gain.items())]
    gains += [(_e(name), "0", _number(value)) for name, value in sorted(sigma.items()) if name not in gain]
    subjects = [
        (
            _e(s["name"]),
            _e(s["group"]),
            _e(s.get("preset", "")),
            _e(", ".join(f"{k} = {v:.4g}" for k, v in sorted(s.get("parameters", {}).items()))),
        )
        for s in data.subjects
    ]
    return (
        "<h2>Cohort and learning model (an assumption)</h2>"
        f"<p>Subjects: {_e(model.get('subject_model', 'model not stored'))}; presets "
        f"{_e(', '.join(model.get('presets', [])))} with weights {_e(', '.join(_number(w) for w in model.get('weights', [])))}.</p>"
        f"<p>Learning: {_e(model.get('learning_model', 'model not stored.'))} tau_trials = {_number(model.get('tau_trials', math.nan))}, "
        f"assisted_bonus = {_number(model.get('assisted_bonus', math.nan))}.</p>"
        + _table(("trainee parameter", "gain at full practice [-]", "jitter sigma [-]"), gains, (False, True, True))
        + "<p>Each subject's own parameter values before practice (SI units):</p>"
        + _table(("subject", "group", "preset", "parameters"), subjects)
    )


def _figures(figures: Sequence[FigureFile]) -> str:
    blocks = []
    for f in figures:
        data_uri = "data:image/png;base64," + base64.b64encode(f.png_bytes).decode("ascii")
        blocks.append(
            f'<figure id="{_e(f.stem)}"><img src="{data_uri}" alt="{_e(f.caption)}">'
            f'<figcaption>{_e(f.caption)} Files: <a href="{_e(f.png.name)}">{_e(f.png.name)}</a>, '
            f'<a href="{_e(f.svg.name)}">{_e(f.svg.name)}</a>.</figcaption></figure>'
        )
    return "\n".join(blocks)


def _ttests(tests: Sequence[TTest]) -> str:
    rows = [
        (
            str(t.benchmark),
            _e(t.group),
            _e(t.skill),
            _e(t.quantity),
            _number(t.t),
            _number(t.p, 3),
            str(t.n),
            _number(t.p_paper, 3) or "-",
            _e(t.note),
        )
        for t in tests
    ]
    return (
        "<p>Two-sided related t-tests (<code>scipy.stats.ttest_rel</code>), first against last trial, per benchmark, "
        "group and skill; translational on the force sums, rotational on the torque sums (normalising does not change "
        "t). p &lt; 0.05 counts as significant in the paper. The last columns are the paper's p-values (all six "
        "participants) and why a cell is empty.</p>"
        + _table(
            ("benchmark", "group", "skill", "quantity", "t", "p", "n", "p (paper)", "note"),
            rows,
            (True, False, False, False, True, True, True, True, False),
        )
    )


def _statistics(statistics: Sequence[GroupStatistic]) -> str:
    rows = [
        (str(s.benchmark), _e(s.group), str(s.trial_index), _e(s.skill), _e(s.quantity), _number(s.mean), _number(s.sd), str(s.n))
        for s in statistics
    ]
    return (
        "<details><summary>Group mean and population standard deviation per trial (also in group_stats.csv)</summary>"
        + _table(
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
            cells += [_number(sum(durations) / len(durations)) if durations else "-", _number(sum(forces) / len(forces)) if forces else "-"]
        cells += [str(sum(getattr(r, kind) for r in once)) for kind in FAILURES]
        rows.append(cells)
    header = ["benchmark", "step", "ring", "goal pin", "assistance", "trials", "placed"]
    header += [f"{skill} {what}" for skill in skills for what in ("mean duration [s]", "mean force sum [N]")]
    header += list(FAILURES)
    numeric = [False] * 5 + [True] * (len(header) - 5)
    return "<p>One row per ring moved (step of the task) and assistance; failures summed over the trials (also in steps.csv).</p>" + _table(
        header, rows, numeric
    )


def _html(data: ReportData, tests: Sequence[TTest], statistics: Sequence[GroupStatistic], figures: Sequence[FigureFile]) -> str:
    title = "twinscope report" + (" (SYNTHETIC)" if data.synthetic else " (human logs)" if data.kind == "human_log" else "")
    files = ", ".join(f'<a href="{name}">{name}</a>' for name in ("trials.csv", "steps.csv", "ttests.csv", "group_stats.csv"))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{_e(title)}</title><style>{_STYLE}</style></head>
<body>
<h1>{_e(title)}</h1>
{_what_it_is(data)}
<h2>Problems with the input</h2>
{_problems(data)}
<h2>Normalisation</h2>
{_normalisation(data)}
{_learning_model(data)}
<h2>Figures</h2>
{_figures(figures)}
<h2>Learning effect: t-tests</h2>
{_ttests(tests)}
<h2>Group statistics</h2>
{_statistics(statistics)}
<h2>Per ring moved</h2>
{_per_ring(data)}
<h2>Files</h2>
<p>{files}; every figure as PNG and SVG.</p>
</body></html>
"""
