"""The report's figures, after paper 001 Section 4.2 (matplotlib, Agg canvas, no pyplot state).

- Figure 6: normalised translational and rotational deviation per skill and trial, test and
  control group side by side (group mean and standard deviation; assisted trials shaded).
- Figure 7: skill durations per trial, both benchmarks and groups.
- Figure 8: Overall Workload Scale ratings per trial (0..20).
- Learning curves: per subject, task duration, summed normalised translational deviation and
  workload over the five trials of each benchmark.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from twinscope.app.analysis.report_data import BENCHMARK_SKILLS, FIRST_TRIAL, GROUPS, LAST_TRIAL, ReportData, SkillRow, mean_sd

__all__ = ["FigureFile", "make_figures", "save_figure"]

TRIALS = np.arange(FIRST_TRIAL, LAST_TRIAL + 1)
SKILL_COLOURS = {"pick": "#4c72b0", "follow_path": "#55a868", "place": "#c44e52"}
GROUP_COLOURS = {"test": "#1f77b4", "control": "#ff7f0e"}
ASSIST_SHADE = "#dde8f6"
PNG_DPI = 110


@dataclass(frozen=True, kw_only=True)
class FigureFile:
    stem: str
    caption: str
    png: Path
    svg: Path
    png_bytes: bytes


def _new_figure(rows: int, cols: int, height_per_row: float = 2.8) -> tuple[Figure, np.ndarray]:
    figure = Figure(figsize=(5.2 * cols, height_per_row * rows + 0.8), layout="constrained")
    FigureCanvasAgg(figure)
    axes = np.asarray(figure.subplots(rows, cols, squeeze=False))
    return figure, axes


def _assisted_trials(rows: Sequence[SkillRow], benchmark: int, group: str) -> set[int]:
    return {r.trial_index for r in rows if r.benchmark == benchmark and r.group == group and r.assist}


def _shade_assisted(ax: Axes, trials: set[int]) -> None:
    for trial in sorted(trials):
        ax.axvspan(trial - 0.5, trial + 0.5, color=ASSIST_SHADE, zorder=0, lw=0)


def _bars_per_skill(ax: Axes, rows: Sequence[SkillRow], skills: Sequence[str], quantity: str) -> bool:
    """Grouped bars (mean, sd error bar) per trial and skill; False when there is nothing to draw."""
    width = 0.8 / len(skills)
    drew = False
    for k, skill in enumerate(skills):
        stats = [mean_sd(getattr(r, quantity) for r in rows if r.skill == skill and r.trial_index == trial) for trial in TRIALS]
        means, sds = np.array([s[0] for s in stats]), np.array([s[1] for s in stats])
        offset = (k - (len(skills) - 1) / 2) * width
        ax.bar(TRIALS + offset, means, width, yerr=sds, capsize=2, color=SKILL_COLOURS[skill], label=skill, zorder=2)
        drew = drew or bool(np.isfinite(means).any())
    ax.set_xticks(TRIALS)
    ax.set_xlim(FIRST_TRIAL - 0.5, LAST_TRIAL + 0.5)
    ax.set_xlabel("trial")
    ax.grid(axis="y", alpha=0.3, zorder=1)
    return drew


def _no_data(ax: Axes, text: str) -> None:
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.35", wrap=True)


def _legend_with_assist(figure: Figure, skills: Sequence[str]) -> None:
    handles = [Patch(color=SKILL_COLOURS[s], label=s) for s in skills] + [Patch(color=ASSIST_SHADE, label="assisted (fixtures rendered)")]
    figure.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=9, frameon=False)


def deviation_figure(data: ReportData, benchmark: int) -> Figure:
    skills = BENCHMARK_SKILLS[benchmark]
    figure, axes = _new_figure(2, 2)
    rows = [r for r in data.rows if r.benchmark == benchmark]
    for i, (quantity, label, column) in enumerate((("force_norm", "translational", 0), ("torque_norm", "rotational", 1))):
        for j, group in enumerate(GROUPS):
            ax = axes[i, j]
            chosen = [r for r in rows if r.group == group]
            _shade_assisted(ax, _assisted_trials(rows, benchmark, group))
            if not _bars_per_skill(ax, chosen, skills, quantity):
                undefined = all(data.maxima[s][column] <= 0 for s in skills)
                _no_data(ax, f"no {label} deviation: every sum is 0" if undefined and chosen else "no data")
            ax.set_title(f"{group} group, {label}", fontsize=10)
            ax.set_ylabel(f"normalised {label} deviation [-]")
    figure.suptitle(f"Figure 6: deviation, benchmark {benchmark} (mean ± sd over subjects)", fontsize=11)
    _legend_with_assist(figure, skills)
    return figure


def duration_figure(data: ReportData) -> Figure:
    figure, axes = _new_figure(2, 2)
    for i, (benchmark, skills) in enumerate(BENCHMARK_SKILLS.items()):
        rows = [r for r in data.rows if r.benchmark == benchmark]
        for j, group in enumerate(GROUPS):
            ax = axes[i, j]
            _shade_assisted(ax, _assisted_trials(rows, benchmark, group))
            if not _bars_per_skill(ax, [r for r in rows if r.group == group], skills, "duration_s"):
                _no_data(ax, "no data")
            ax.set_title(f"benchmark {benchmark}, {group} group", fontsize=10)
            ax.set_ylabel("duration [s]")
    figure.suptitle("Figure 7: skill durations (mean ± sd over subjects)", fontsize=11)
    _legend_with_assist(figure, ("pick", "follow_path", "place"))
    return figure


def workload_figure(data: ReportData) -> Figure:
    figure, axes = _new_figure(1, 2, height_per_row=3.2)
    width = 0.38
    for j, benchmark in enumerate(BENCHMARK_SKILLS):
        ax = axes[0, j]
        drew = False
        for k, group in enumerate(GROUPS):
            stats = [
                mean_sd(w.rating for w in data.workload if (w.benchmark, w.group, w.trial_index) == (benchmark, group, t)) for t in TRIALS
            ]
            means, sds = np.array([s[0] for s in stats]), np.array([s[1] for s in stats])
            offset = (k - 0.5) * width
            ax.bar(TRIALS + offset, means, width, yerr=sds, capsize=2, color=GROUP_COLOURS[group], label=f"{group} group", zorder=2)
            drew = drew or bool(np.isfinite(means).any())
        if not drew:
            _no_data(ax, "no workload ratings")
        ax.set_xticks(TRIALS)
        ax.set_ylim(0, 20)
        ax.set_xlabel("trial")
        ax.set_ylabel("OWS rating (0 very low .. 20 very high)", fontsize=9)
        ax.set_title(f"benchmark {benchmark}", fontsize=10)
        ax.grid(axis="y", alpha=0.3, zorder=1)
        ax.legend(fontsize=8, loc="upper right")
    label = "SYNTHETIC ratings (workload model)" if data.kind == "simulated" else "ratings of the study's participants"
    figure.suptitle(f"Figure 8: workload, {label} (mean ± sd over subjects; test group assisted in trials 2-4)", fontsize=11)
    return figure


def learning_curves_figure(data: ReportData) -> Figure:
    figure, axes = _new_figure(3, 2, height_per_row=2.5)
    subjects = sorted({(r.group, r.subject) for r in data.rows}, key=lambda item: (GROUPS.index(item[0]), item[1]))
    for j, benchmark in enumerate(BENCHMARK_SKILLS):
        skills = BENCHMARK_SKILLS[benchmark]
        for group, subject in subjects:
            rows = [r for r in data.rows if r.subject == subject and r.benchmark == benchmark]
            if not rows:
                continue
            by_trial = {t: [r for r in rows if r.trial_index == t] for t in TRIALS}
            duration = [sum(r.duration_s for r in by_trial[t]) if len(by_trial[t]) == len(skills) else math.nan for t in TRIALS]
            deviation = [sum(r.force_norm for r in by_trial[t]) if len(by_trial[t]) == len(skills) else math.nan for t in TRIALS]
            workload = [by_trial[t][0].workload if by_trial[t] else math.nan for t in TRIALS]
            style = {"color": GROUP_COLOURS[group], "ls": "-" if group == "test" else "--", "marker": "o", "ms": 3, "lw": 1.2}
            for i, values in enumerate((duration, deviation, workload)):
                ax = axes[i, j]
                ax.plot(TRIALS, values, **style)
                finite = [(t, v) for t, v in zip(TRIALS, values, strict=True) if math.isfinite(v)]
                if finite:
                    ax.annotate(
                        subject, finite[-1], xytext=(3, 0), textcoords="offset points", fontsize=7, color=style["color"], va="center"
                    )
        for i, label in enumerate(("task duration [s]", "translational deviation,\nsum over skills [-]", "workload (OWS)")):
            ax = axes[i, j]
            ax.set_xticks(TRIALS)
            ax.set_xlim(FIRST_TRIAL - 0.3, LAST_TRIAL + 0.6)
            ax.set_ylabel(label, fontsize=9)
            ax.grid(alpha=0.3)
            if not ax.lines or not any(np.isfinite(line.get_ydata()).any() for line in ax.lines):
                _no_data(ax, "no data")
        axes[0, j].set_title(f"benchmark {benchmark}", fontsize=10)
        axes[2, j].set_xlabel("trial")
    handles = [Patch(color=GROUP_COLOURS[g], label=f"{g} group") for g in GROUPS]
    figure.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=9, frameon=False)
    figure.suptitle("Learning curves per subject (sums over the benchmark's skills)", fontsize=11)
    return figure


def make_figures(data: ReportData) -> list[tuple[str, str, Figure]]:
    """(file stem, caption, figure) of every figure of the report."""
    synthetic = " Simulated trainees: SYNTHETIC." if data.kind == "simulated" else ""
    norm = "maxima from the data" if data.maxima_from_data else "the paper's fixed maxima"
    workload = "SYNTHETIC ratings of the workload model" if data.kind == "simulated" else "the participants' ratings (workload.csv)"
    figures = [
        (
            f"fig6_deviation_benchmark{b}",
            f"Figure 6, benchmark {b}: accumulated fixture force (translational) and torque (rotational) deviation per "
            f"skill and trial, normalised by {norm}; group mean ± sd; assisted trials shaded.{synthetic}",
            deviation_figure(data, b),
        )
        for b in BENCHMARK_SKILLS
    ]
    figures.append(("fig7_duration", f"Figure 7: time spent in each skill per trial; group mean ± sd.{synthetic}", duration_figure(data)))
    figures.append(
        ("fig8_workload", f"Figure 8: Overall Workload Scale per trial, {workload}; group mean ± sd.{synthetic}", workload_figure(data))
    )
    figures.append(
        (
            "learning_curves",
            f"Learning curves: per subject and benchmark, task duration, normalised translational deviation and workload over the five trials.{synthetic}",
            learning_curves_figure(data),
        )
    )
    return figures


def save_figure(stem: str, caption: str, figure: Figure, out: Path) -> FigureFile:
    """Write `stem`.png and `stem`.svg into `out` (SVG without a date, so reruns give the same file)."""
    png, svg = out / f"{stem}.png", out / f"{stem}.svg"
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=PNG_DPI)
    png.write_bytes(buffer.getvalue())
    with matplotlib.rc_context({"svg.hashsalt": stem}):
        figure.savefig(svg, format="svg", metadata={"Date": None})
    return FigureFile(stem=stem, caption=caption, png=png, svg=svg, png_bytes=buffer.getvalue())
