"""Trial matrix: scripted trainees over many seeds, every benchmark of the scene's SCT set, assistance on and off.

For every (trainee, benchmark, assistance, seed) one whole trial runs headless (worker processes,
one trial each; results do not depend on the worker count), on the scene given (``--scene``,
default dlr; ``--sct``). Prints the outcomes, the assistance
effect (novice, benchmark two: follow_path force integral, assistance on against off over the same
seeds; and over the seeds placed both ways, which one trial stuck until the time limit cannot swing), the durations against the study's human range, the TCP's bounding box against the volume
the people's TCP used in the logs (with --logs), the largest RCM error and rendered force. All of it
is synthetic: scripted trainees, not people.

Per benchmark, ``novice_b<N>_carry_force_sum_on`` / ``_off``: the novice's fixture deviation while
carrying the rings (the follow_path skill's force sum, summed over the task's steps), mean over the
seeds, and ``novice_b<N>_carry_lower_with_assist`` whether it is lower with assistance on.

Each figure named in the scene's bands file (:data:`BANDS_FILES`: `trials_bands.toml` for dlr) is
checked against its band there (each band with its reason); a scene without one reports figures only: ``band.<figure>`` gives the figure's value, the band and whether it holds, ``bands_hold``
whether all do, ``band_violations`` the ones that do not (figures that need --logs are listed in
``bands_not_measured`` without it).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np

from twinscope.twin.config import check_ranges, parameter, read_file
from twinscope.twin.errors import ParameterError, TwinscopeError

TRAINEES = ("novice", "intermediate")
HUMAN_DURATION_S = (25.0, 113.0)  # the study's trials (../shared/dlr-dataset README)
BANDS_FILES = {"dlr": "trials_bands.toml", "peg_transfer": "trials_bands_peg_transfer.toml"}  # scene name -> bands, beside this module
BANDS_FILE = BANDS_FILES["dlr"]
LOGS_FIGURES = ("human_trials_for_volume", "human_tcp_box_mm", "trials_inside_human_volume", "worst_excess_outside_human_volume_mm")


@dataclass(frozen=True, kw_only=True)
class Band:
    """The range a figure of the matrix must stay within: low <= figure <= high (a side left out is open).

    A figure "a/b" (a count of b trials) is compared as the fraction a/b, a list of trials by its
    length; with ``per_seed`` a count is divided by the number of seeds first (so a band on
    successes per cell holds for any seed range).
    """

    low: float | None = parameter("-", default=None)
    high: float | None = parameter("-", default=None)
    per_seed: bool
    reason: str  # why the band is where it is (the evidence)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.low is None and self.high is None:
            raise ParameterError("needs low, high or both", owner="Band", field="low")
        if self.low is not None and self.high is not None and self.low > self.high:
            raise ParameterError(f"{self.low!r} is above high {self.high!r}", owner="Band", field="low")

    def holds(self, value: float) -> bool:
        return (self.low is None or value >= self.low) and (self.high is None or value <= self.high)

    def describe(self) -> str:
        if self.high is None:
            return f">= {self.low:g}"
        if self.low is None:
            return f"<= {self.high:g}"
        return f"{self.low:g}..{self.high:g}"


def load_bands(path: Path | None = None) -> dict[str, Band]:
    """Figure name -> band, from `trials_bands.toml` beside this module (or the file at `path`)."""
    path = Path(str(files("twinscope.app.bench") / BANDS_FILE)) if path is None else path
    return read_file(dict[str, Band], path, kind="trial-matrix bands")


def _compared(figure: Any) -> float:
    """A figure as the number its band is compared with ("a/b": the fraction a/b; a list of trials: how many)."""
    if isinstance(figure, str):
        count, _, total = figure.partition("/")
        return int(count) / int(total)
    if isinstance(figure, list):
        return float(len(figure))
    return float(figure)


def check_bands(figures: Mapping[str, Any], bands: Mapping[str, Band], n_seeds: int, source: str = BANDS_FILE) -> dict[str, Any]:
    """``band.<figure>``: value, band, holds; ``bands_hold``; ``band_violations``; ``bands_not_measured``."""
    checked: dict[str, Any] = {}
    violations, not_measured = [], []
    for name, band in bands.items():
        if name not in figures:
            if name in LOGS_FIGURES:
                not_measured.append(name)
                continue
            raise ParameterError(f"{source} [{name}]: the trial matrix has no figure {name!r}; its figures are: {', '.join(figures)}")
        if figures[name] is None:  # e.g. the median duration of a cell where no trial placed the ring
            checked[f"band.{name}"] = {"value": None, "band": band.describe(), "holds": False}
            violations.append(f"{name} has no value (no trial to measure it on), band {band.describe()}")
            continue
        value = _compared(figures[name]) / (n_seeds if band.per_seed else 1)
        holds = band.holds(value)
        checked[f"band.{name}"] = {"value": value, "band": band.describe(), "holds": holds}
        if not holds:
            violations.append(f"{name} = {value:.4g}, band {band.describe()}")
    return checked | {"bands_hold": not violations, "band_violations": violations, "bands_not_measured": not_measured}


Job = tuple[str, int, bool, int, str, str | None]  # trainee, benchmark, assistance, seed, scene, SCT set


def one_trial(job: Job) -> dict[str, Any]:
    from twinscope.app.trials.trial import TrialLoop, TrialSpec

    trainee, benchmark, assist, seed, scene, sct = job
    summary = TrialLoop(TrialSpec(benchmark=benchmark, assist=assist, trainee=trainee, seed=seed, scene=scene, sct=sct)).run()
    keep = ("trainee", "benchmark", "assist", "seed", "outcome", "invalid_reason", "duration_s", "failures",
            "rcm_error_max_mm", "max_rendered_force_N", "tcp_box_m", "wall_time_s", "clutch_count", "workload")  # fmt: skip
    carry = summary["skills"]["follow_path"]
    return {key: summary[key] for key in keep} | {
        "follow_path_force_integral_Ns": carry["force_integral_Ns"],
        "carry_force_sum": carry["force_sum"],
    }


def human_tcp_volume(logs: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """The box [m] (lowest and highest x, y, z) that the people's TCP used in every readable logged trial."""
    from twinscope.app.analysis.dlr_logs import find_trial_folders, read_trial

    low, high, trials = np.full(3, np.inf), np.full(3, -np.inf), 0
    for folder in find_trial_folders(logs):
        try:
            logged = read_trial(folder)
            if not logged.has("gripper_pos"):
                continue
            _, poses = logged.tcp_poses()
        except TwinscopeError:  # an unreadable trial is left out of the volume, as the report does
            continue
        positions = poses[:, :3, 3]
        low, high, trials = np.minimum(low, positions.min(axis=0)), np.maximum(high, positions.max(axis=0)), trials + 1
    return low, high, trials


def _label(result: dict[str, Any]) -> list[Any]:
    """Which trial of the matrix: trainee, benchmark, assistance, seed."""
    return [result["trainee"], result["benchmark"], result["assist"], result["seed"]]


def jobs(seeds: range, scene: str = "dlr", sct: str | None = None) -> list[Job]:
    """(trainee, benchmark, assistance, seed, scene, SCT set) of every trial of the matrix."""
    from twinscope.scope.sct import load_benchmarks
    from twinscope.twin.scene import load_scene

    benchmarks = sorted(load_benchmarks(sct if sct is not None else load_scene(scene).info.sct))
    return [(t, b, a, s, scene, sct) for t in TRAINEES for b in benchmarks for a in (True, False) for s in seeds]


def run(
    seeds: range = range(20), workers: int | None = None, logs: Path | None = None, scene: str = "dlr", sct: str | None = None
) -> dict[str, Any]:
    from twinscope.twin.scene import load_scene

    name = load_scene(scene).name
    matrix = jobs(seeds, scene, sct)
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        results = list(pool.map(one_trial, matrix))
    figures = {"scene": name} | summarise(results, seeds, logs)
    if name not in BANDS_FILES or sct is not None:
        return figures | {
            "bands_hold": None,
            "band_violations": [],
            "bands_not_measured": [f"no bands for scene {name!r} with this SCT set"],
        }
    path = Path(str(files("twinscope.app.bench") / BANDS_FILES[name]))
    return figures | check_bands(figures, load_bands(path), len(seeds), source=path.name)


def summarise(results: list[dict[str, Any]], seeds: range, logs: Path | None = None) -> dict[str, Any]:
    """The figures of a finished matrix (see the module docstring)."""
    figures: dict[str, Any] = {"seeds": f"{seeds.start}-{seeds.stop - 1}", "trials": len(results), "synthetic": True}
    benchmarks = sorted({r["benchmark"] for r in results})
    for trainee in TRAINEES:
        for benchmark in benchmarks:
            for assist in (True, False):
                group = _cell(results, trainee, benchmark, assist)
                key = f"{trainee}_b{benchmark}_assist_{'on' if assist else 'off'}"
                figures[f"{key}_placed"] = sum(r["outcome"] == "placed" for r in group)
                durations = [r["duration_s"] for r in group if r["outcome"] == "placed"]
                figures[f"{key}_duration_s_median"] = float(np.median(durations)) if durations else None
        placed = [r["duration_s"] for r in results if r["trainee"] == trainee and r["outcome"] == "placed"]
        figures[f"{trainee}_duration_s_range"] = [min(placed), max(placed)] if placed else None
        inside = [HUMAN_DURATION_S[0] <= d <= HUMAN_DURATION_S[1] for d in placed]
        figures[f"{trainee}_durations_in_human_range"] = f"{sum(inside)}/{len(inside)}"
    figures["durations_outside_human_range_s"] = [
        [*_label(r), r["duration_s"]]
        for r in results
        if r["outcome"] == "placed" and not HUMAN_DURATION_S[0] <= r["duration_s"] <= HUMAN_DURATION_S[1]
    ]
    for benchmark in benchmarks:  # the novice's fixture deviation while carrying, assistance on against off
        carried = {
            assist: float(np.mean([r["carry_force_sum"] for r in _cell(results, "novice", benchmark, assist)])) for assist in (True, False)
        }
        figures[f"novice_b{benchmark}_carry_force_sum_on"] = carried[True]
        figures[f"novice_b{benchmark}_carry_force_sum_off"] = carried[False]
        figures[f"novice_b{benchmark}_carry_lower_with_assist"] = carried[True] < carried[False]
    if 2 in benchmarks:
        figures |= _path_effect(results, seeds)
    worst_rcm = max(results, key=lambda r: r["rcm_error_max_mm"])
    figures["rcm_error_max_mm"] = worst_rcm["rcm_error_max_mm"]
    figures["rcm_error_max_trial"] = _label(worst_rcm)
    figures["max_rendered_force_N"] = max(r["max_rendered_force_N"] for r in results)
    extents = np.array([np.subtract(*r["tcp_box_m"][::-1]) for r in results])
    figures["tcp_extent_mm_max"] = (extents.max(axis=0) * 1e3).tolist()
    if logs is not None:
        low, high, logged = human_tcp_volume(logs)
        figures["human_trials_for_volume"] = logged
        figures["human_tcp_box_mm"] = [(low * 1e3).tolist(), (high * 1e3).tolist()]
        excess = [
            max(0.0, float(np.max(low - np.asarray(r["tcp_box_m"][0]))), float(np.max(np.asarray(r["tcp_box_m"][1]) - high)))
            for r in results
        ]
        figures["trials_inside_human_volume"] = f"{sum(e == 0.0 for e in excess)}/{len(excess)}"
        figures["worst_excess_outside_human_volume_mm"] = max(excess) * 1e3
        figures["outside_human_volume_mm"] = [[*_label(r), round(e * 1e3, 1)] for r, e in zip(results, excess, strict=True) if e > 0.0]
    figures["invalid"] = [[*_label(r), r["invalid_reason"]] for r in results if r["outcome"] == "invalid"]
    figures["failed"] = [[*_label(r), r["outcome"], r["failures"]] for r in results if r["outcome"] != "placed"]
    figures["wall_time_s_per_trial_median"] = float(np.median([r["wall_time_s"] for r in results]))
    return figures


def _cell(results: list[dict[str, Any]], trainee: str, benchmark: int, assist: bool) -> list[dict[str, Any]]:
    """The matrix's trials of one trainee, benchmark and assistance."""
    return [r for r in results if (r["trainee"], r["benchmark"], r["assist"]) == (trainee, benchmark, assist)]


def _path_effect(results: list[dict[str, Any]], seeds: range) -> dict[str, Any]:
    """Benchmark two: the novice's follow_path force integral, assistance on against off (all seeds, and the seeds placed both ways)."""
    figures: dict[str, Any] = {}
    on = {r["seed"]: r for r in _cell(results, "novice", 2, True)}
    off = {r["seed"]: r for r in _cell(results, "novice", 2, False)}
    integral_on = float(np.mean([on[s]["follow_path_force_integral_Ns"] for s in seeds]))
    integral_off = float(np.mean([off[s]["follow_path_force_integral_Ns"] for s in seeds]))
    figures["novice_b2_follow_path_force_integral_Ns_on"] = integral_on
    figures["novice_b2_follow_path_force_integral_Ns_off"] = integral_off
    figures["novice_b2_follow_path_reduction_percent"] = 100.0 * (1.0 - integral_on / integral_off)
    # the same over the seeds placed with and without assistance: one trial stuck until the time limit
    # (its follow_path integral tens of times the others) cannot swing it
    pairs = [s for s in seeds if on[s]["outcome"] == off[s]["outcome"] == "placed"]
    figures["novice_b2_seeds_placed_on_and_off"] = len(pairs)
    if pairs:
        paired_on = float(np.mean([on[s]["follow_path_force_integral_Ns"] for s in pairs]))
        paired_off = float(np.mean([off[s]["follow_path_force_integral_Ns"] for s in pairs]))
        figures["novice_b2_follow_path_reduction_percent_placed_pairs"] = 100.0 * (1.0 - paired_on / paired_off)
    else:
        figures["novice_b2_follow_path_reduction_percent_placed_pairs"] = None
    return figures
