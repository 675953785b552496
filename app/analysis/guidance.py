"""What logs in the DLR layout say about the guidance hypothesis: `twinscope guidance-evidence LOGS [--json]`.

The cohort model (``assets/cohorts/dlr.toml``) counts a trial under assistance of level a as
1 + guidance_transfer * a trials of practice. The one comparison the study's protocol allows: trial 5
is unassisted in both groups, and the test group felt the fixtures in trials 2-4 of both benchmarks,
the control group never. Per benchmark and skill, the ratio of the groups' mean deviations in trial 5
(the paper's metric: the fixture force summed over the skill's samples) is compared with what the
cohort model predicts for subjects of equal starting skill, D(P_test) / D(P_control), where
D(P) = 1 + gain * (1 - exp(-P / tau_trials)) with the cohort's drift gain (the model's spatial error)
and P the practice before trial 5; the guidance_transfer that makes them equal is that cell's estimate
(bisection in [-1, 1]; a ratio beyond what the model can reach is reported at the bound, flagged).

With few participants per group this mixes the effect with how the participants differed to begin
with: the result says how many participants each cell rests on, and is evidence, not a fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinscope.app.analysis.dlr_logs import find_trial_folders, read_trial
from twinscope.app.analysis.paper_metrics import human_trial_metrics
from twinscope.app.analysis.report_data import BENCHMARK_SKILLS
from twinscope.app.trials.study import ASSISTED_TRIALS, TRIALS_PER_BENCHMARK, CohortModel, load_cohort

__all__ = ["GuidanceCell", "GuidanceEvidence", "guidance_evidence"]

PROBE_TRIAL = 5  # unassisted in both groups
SPATIAL_GAIN = "drift_amplitude"  # the learning gain the model's path error follows


@dataclass(frozen=True, kw_only=True)
class GuidanceCell:
    benchmark: int
    skill: str
    test: tuple[str, ...]  # participants with a finite trial-5 deviation
    control: tuple[str, ...]
    ratio: float  # mean test / mean control deviation in trial 5
    transfer: float  # the guidance_transfer that the model needs for that ratio
    at_bound: bool  # the ratio lies beyond what the model reaches in [-1, 1]


@dataclass(frozen=True, kw_only=True)
class GuidanceEvidence:
    cells: tuple[GuidanceCell, ...]
    median_transfer: float
    participants: dict[str, tuple[str, ...]]  # group -> participants read
    problems: tuple[str, ...]


def _practice_before_probe(benchmark: int, transfer: float, tested: bool) -> float:
    """Practice before trial 5 of `benchmark` (1 or 2): every earlier trial, the assisted ones at level 1 for the test group."""
    trials = (benchmark - 1) * TRIALS_PER_BENCHMARK + PROBE_TRIAL - 1
    assisted = benchmark * len(ASSISTED_TRIALS) if tested else 0
    return trials + transfer * assisted


def _predicted_ratio(cohort: CohortModel, benchmark: int, transfer: float) -> float:
    def spatial(practice: float) -> float:
        return cohort.learning_factor(SPATIAL_GAIN, practice)

    return spatial(_practice_before_probe(benchmark, transfer, True)) / spatial(_practice_before_probe(benchmark, 0.0, False))


def _transfer_for(cohort: CohortModel, benchmark: int, ratio: float) -> tuple[float, bool]:
    """The transfer in [-1, 1] whose predicted ratio is `ratio` (the model's ratio falls as transfer grows); at a bound if beyond."""
    low, high = -1.0, 1.0
    if ratio >= _predicted_ratio(cohort, benchmark, low):
        return low, True
    if ratio <= _predicted_ratio(cohort, benchmark, high):
        return high, True
    for _ in range(60):
        middle = 0.5 * (low + high)
        if _predicted_ratio(cohort, benchmark, middle) > ratio:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high), False


def guidance_evidence(root: Path, cohort: CohortModel | None = None) -> GuidanceEvidence:
    """The trial-5 comparison of the groups per benchmark and skill, from every trial folder under `root`."""
    cohort = cohort or load_cohort()
    deviations: dict[tuple[int, str, str], dict[str, float]] = {}  # (benchmark, skill, group) -> participant -> deviation
    participants: dict[str, set[str]] = {"test": set(), "control": set()}
    problems = []
    for folder in find_trial_folders(Path(root)):
        trial = read_trial(folder)
        if trial.group is None:
            problems.append(f"{folder.name}: participant {trial.participant} is in no group of the study facts, left out")
            continue
        participants[trial.group].add(trial.participant)
        if trial.trial_index != PROBE_TRIAL:
            continue
        metrics = human_trial_metrics(trial)
        problems += [f"{folder.name}: {problem}" for problem in metrics.problems]
        for skill, figures in metrics.skills.items():
            if skill in BENCHMARK_SKILLS[trial.benchmark] and figures.duration_s > 0.0 and math.isfinite(figures.force_sum):
                deviations.setdefault((trial.benchmark, skill, trial.group), {})[trial.participant] = figures.force_sum
    cells = []
    for benchmark, skill in sorted({(b, s) for b, s, _ in deviations}):
        test, control = deviations.get((benchmark, skill, "test"), {}), deviations.get((benchmark, skill, "control"), {})
        if not test or not control:
            continue
        ratio = float(np.mean(list(test.values())) / np.mean(list(control.values())))
        transfer, at_bound = _transfer_for(cohort, benchmark, ratio)
        cells.append(
            GuidanceCell(
                benchmark=benchmark,
                skill=skill,
                test=tuple(sorted(test)),
                control=tuple(sorted(control)),
                ratio=ratio,
                transfer=transfer,
                at_bound=at_bound,
            )
        )
    return GuidanceEvidence(
        cells=tuple(cells),
        median_transfer=float(np.median([c.transfer for c in cells])) if cells else math.nan,
        participants={group: tuple(sorted(names)) for group, names in participants.items()},
        problems=tuple(problems),
    )
