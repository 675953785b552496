"""A trainee's progress across sessions: learning curves per benchmark and skill, personal bests, the last trial against an expert's.

:func:`trainee_progress` reads a person's trials from the trial store (every session,
:func:`~twinscope.app.trials.trainees.trainee_trials`); :func:`progress_markdown` and
:func:`learning_curves_image` show it (the station's Progress tab). A skill's time is the summary's
``skills[skill]["duration_s"]`` [s] for the skills of the trial's benchmark, as the report reads them
(:data:`~twinscope.app.analysis.report_data.BENCHMARK_SKILLS`); a skill the trial never reached has none.
The expert is a stored scripted trial of preset ``expert`` on the same scene and benchmark
(:func:`expert_trial`); :func:`record_expert_trial` runs one headless and stores it (synthetic).
"""

from __future__ import annotations

import datetime
import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from twinscope.app.analysis.paper_metrics import SKILLS
from twinscope.app.analysis.report_data import BENCHMARK_SKILLS
from twinscope.app.trials.store import TrialRecord, TrialStore
from twinscope.app.trials.trainees import trainee_trials
from twinscope.app.trials.trial import TrialSpec, run_and_store
from twinscope.twin import assets

__all__ = [
    "EXPERT",
    "PersonalBest",
    "Progress",
    "ProgressTrial",
    "expert_trial",
    "learning_curves_image",
    "progress_markdown",
    "record_expert_trial",
    "trainee_progress",
]

EXPERT = "expert"  # the scripted preset the last trial is compared with
EXPERT_SESSION_LABEL = "expert trial for the progress view"
SKILL_COLORS = {"pick": "tab:blue", "follow_path": "tab:green", "place": "tab:orange"}


def skills_of(benchmark: int) -> tuple[str, ...]:
    """The skills a benchmark's report reads (every skill for a benchmark the report does not name)."""
    return BENCHMARK_SKILLS.get(benchmark, SKILLS)


@dataclass(frozen=True)
class ProgressTrial:
    """One stored trial as the progress view shows it."""

    trial_id: int
    session_id: int
    started_unix_s: float
    scene: str
    sct: str | None  # the SCT set it ran (None: the scene's)
    benchmark: int
    assist: bool
    outcome: str
    duration_s: float  # [s]
    skill_s: Mapping[str, float]  # skill -> its time [s]; NaN: never reached
    path_deviation_mm: float | None  # rms TCP distance from the path fixture's curve [mm]; None: no follow_path
    synthetic: bool

    @classmethod
    def of(cls, record: TrialRecord) -> ProgressTrial:
        summary = record.summary or {}
        skills = summary.get("skills", {})
        times = {}
        for skill in skills_of(record.benchmark):
            duration = float(skills.get(skill, {}).get("duration_s", 0.0))
            times[skill] = duration if duration > 0 else math.nan
        return cls(
            trial_id=record.trial_id,
            session_id=record.session_id,
            started_unix_s=record.started_unix_s,
            scene=record.scene,
            sct=summary.get("sct"),
            benchmark=record.benchmark,
            assist=record.assist,
            outcome=record.outcome or record.status,
            duration_s=float(summary.get("duration_s", math.nan)),
            skill_s=times,
            path_deviation_mm=summary.get("path_deviation_rms_mm"),
            synthetic=record.synthetic,
        )

    @property
    def placed(self) -> bool:
        return self.outcome == "placed"


@dataclass(frozen=True)
class PersonalBest:
    """A benchmark's bests: the fastest placed trial and the one with the lowest path deviation (None: no such trial)."""

    benchmark: int
    fastest: ProgressTrial | None
    lowest_deviation: ProgressTrial | None


@dataclass(frozen=True)
class Progress:
    """A trainee's trials across sessions (by trial id), bests per benchmark, and the expert's trial to compare the last with."""

    name: str
    trials: tuple[ProgressTrial, ...]
    bests: tuple[PersonalBest, ...]
    expert: ProgressTrial | None  # of the last trial's scene and benchmark

    @property
    def last(self) -> ProgressTrial | None:
        return self.trials[-1] if self.trials else None

    @property
    def sessions(self) -> tuple[int, ...]:
        return tuple(sorted({t.session_id for t in self.trials}))


def personal_bests(trials: Sequence[ProgressTrial]) -> tuple[PersonalBest, ...]:
    """Per benchmark: the fastest complete placed trial, and the placed trial of lowest path deviation."""
    bests = []
    for benchmark in sorted({t.benchmark for t in trials}):
        placed = [t for t in trials if t.benchmark == benchmark and t.placed]
        deviated = [t for t in placed if t.path_deviation_mm is not None]
        bests.append(
            PersonalBest(
                benchmark=benchmark,
                fastest=min(placed, key=lambda t: t.duration_s, default=None),
                lowest_deviation=min(deviated, key=lambda t: t.path_deviation_mm or 0.0, default=None),
            )
        )
    return tuple(bests)


def expert_trial(store: TrialStore, scene: str, benchmark: int, assist: bool) -> TrialRecord | None:
    """The newest complete scripted ``expert`` trial of this scene and benchmark, one with the same assistance first."""
    found = [
        r
        for r in store.trials(benchmark=benchmark)
        if r.trainee == EXPERT
        and (r.summary or {}).get("operator", "scripted") == "scripted"
        and r.scene == scene
        and r.outcome == "placed"
    ]
    same = [r for r in found if r.assist == assist]
    chosen = same or found
    return chosen[-1] if chosen else None


def trainee_progress(store_dir: Path, name: str) -> Progress:
    """The progress of the trainee `name` (case-insensitive) in the store at `store_dir`."""
    with TrialStore.open(store_dir) as store:
        records = trainee_trials(store, name)
        trials = tuple(ProgressTrial.of(r) for r in records)
        last = trials[-1] if trials else None
        expert = expert_trial(store, last.scene, last.benchmark, last.assist) if last is not None else None
    shown = records[-1].trainee if records else name
    return Progress(
        name=shown, trials=trials, bests=personal_bests(trials), expert=ProgressTrial.of(expert) if expert is not None else None
    )


def record_expert_trial(store_dir: Path, scene: str, benchmark: int, assist: bool, sct: str | None = None, seed: int = 0) -> int:
    """Run one scripted ``expert`` trial headless, store it (synthetic) in a session of its own; its trial id."""
    spec = TrialSpec(benchmark=benchmark, assist=assist, trainee=EXPERT, seed=seed, scene=scene, sct=sct)
    with TrialStore.open(store_dir) as store:
        summary = run_and_store(store, store.create_session(EXPERT_SESSION_LABEL, "simulated"), None, spec)
    return int(summary["trial_id"])


def _seconds(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.1f}"


def _date(unix_s: float) -> str:
    return datetime.datetime.fromtimestamp(unix_s).strftime("%Y-%m-%d %H:%M")


def _scene(name: str) -> str:
    return html.escape(Path(assets.shown("scene", name)).stem)


def _task(t: ProgressTrial) -> str:
    """The task in a few characters: benchmark and assistance."""
    return f"b{t.benchmark} {'on' if t.assist else 'off'}"


def _where(t: ProgressTrial) -> str:
    """The task with its scene."""
    return f"{_scene(t.scene)} {_task(t)}"


def progress_markdown(progress: Progress) -> str:
    """The trials (with session and date), the personal bests and the last trial against the expert's, as markdown."""
    name = html.escape(progress.name)
    if not progress.trials:
        return f"No stored trials of **{name}** yet: a person's trial under this name appears here when it has ended."
    skills = tuple(skill for skill in SKILLS if any(skill in t.skill_s for t in progress.trials))
    scenes = {t.scene for t in progress.trials}
    on = f" on {_scene(next(iter(scenes)))}" if len(scenes) == 1 else ""  # else each trial's task names its scene
    lines = [
        f"**{name}**: {len(progress.trials)} trials in {len(progress.sessions)} sessions "
        f"({', '.join(str(s) for s in progress.sessions)}){on}; times [s], path deviation [mm]",
        "",
        "| trial | session | date | task | outcome | time | " + " | ".join(skills) + " | deviation |",
        "|---" * (6 + len(skills) + 1) + "|",
    ]
    for t in progress.trials:
        times = " | ".join(_seconds(t.skill_s.get(s, math.nan)) for s in skills)
        deviation = "-" if t.path_deviation_mm is None else f"{t.path_deviation_mm:.2f}"
        lines.append(
            f"| {t.trial_id} | {t.session_id} | {_date(t.started_unix_s)} | {_task(t) if on else _where(t)} | {t.outcome} | "
            f"{_seconds(t.duration_s)} | {times} | {deviation} |"
        )
    lines += ["", "**Personal bests**", ""]
    for best in progress.bests:
        fastest = f"{best.fastest.duration_s:.1f} s (trial {best.fastest.trial_id})" if best.fastest else "no placed trial yet"
        low = best.lowest_deviation
        deviation = f" · lowest path deviation {low.path_deviation_mm:.2f} mm (trial {low.trial_id})" if low else ""
        lines.append(f"- benchmark {best.benchmark}: fastest placed {fastest}{deviation}")
    last, expert = progress.last, progress.expert
    assert last is not None
    lines += ["", f"**Last trial ({last.trial_id}) against an expert's**", ""]
    if expert is None:
        lines.append(f"No stored expert trial of {_where(last)}: record one with the button below.")
        return "\n".join(lines)
    marked = " (scripted, synthetic)" if expert.synthetic else " (scripted)"
    lines += [f"| | trial {last.trial_id} | expert, trial {expert.trial_id}{marked} |", "|---|---|---|"]
    lines.append(f"| time [s] | {_seconds(last.duration_s)} | {_seconds(expert.duration_s)} |")
    for skill in skills_of(last.benchmark):
        lines.append(f"| {skill} [s] | {_seconds(last.skill_s[skill])} | {_seconds(expert.skill_s.get(skill, math.nan))} |")
    if last.path_deviation_mm is not None or expert.path_deviation_mm is not None:

        def shown(value: float | None) -> str:
            return "-" if value is None else f"{value:.2f}"

        lines.append(f"| path deviation [mm] | {shown(last.path_deviation_mm)} | {shown(expert.path_deviation_mm)} |")
    return "\n".join(lines)


def learning_curves_image(progress: Progress, *, width_px: int = 400) -> np.ndarray:
    """RGB pixels (h, w, 3): one panel per benchmark, each skill's time over the trainee's trials of it (x: the n-th trial),
    the expert's dashed."""
    benchmarks = sorted({t.benchmark for t in progress.trials}) or [0]
    dpi = 100
    figure = Figure(figsize=(width_px / dpi, 2.6 * len(benchmarks)), dpi=dpi, layout="constrained")
    canvas = FigureCanvasAgg(figure)
    for axes, benchmark in zip(figure.subplots(len(benchmarks), 1, squeeze=False)[:, 0], benchmarks, strict=True):
        trials = [t for t in progress.trials if t.benchmark == benchmark]
        n = np.arange(1, len(trials) + 1)
        for skill in skills_of(benchmark) if trials else ():
            color = SKILL_COLORS.get(skill)
            axes.plot(n, [t.skill_s[skill] for t in trials], "o-", color=color, label=skill)
            expert = progress.expert
            if expert is not None and expert.benchmark == benchmark and not math.isnan(expert.skill_s.get(skill, math.nan)):
                axes.axhline(expert.skill_s[skill], color=color, linestyle="--", linewidth=0.8)
        axes.set_title(f"benchmark {benchmark}" + (" (dashed: expert)" if progress.expert is not None else ""), fontsize=9)
        axes.set_xlabel("trial of the trainee", fontsize=8)
        axes.set_ylabel("skill time [s]", fontsize=8)
        axes.tick_params(labelsize=7)
        if len(trials):
            axes.set_xticks(n)
            axes.legend(fontsize=7, loc="upper right")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
