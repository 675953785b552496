"""The trial matrix's summary names the trials behind its worst figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twinscope.app.bench import trials as bench_trials


def _result(
    trainee: str, benchmark: int, assist: bool, seed: int, *, rcm_mm: float, box_m: list[list[float]], duration_s: float = 40.0
) -> dict:
    return {
        "trainee": trainee, "benchmark": benchmark, "assist": assist, "seed": seed, "outcome": "placed",
        "invalid_reason": "", "duration_s": duration_s, "failures": {}, "rcm_error_max_mm": rcm_mm,
        "max_rendered_force_N": 1.0, "tcp_box_m": box_m, "wall_time_s": 10.0, "clutch_count": 0, "workload": 5,
        "follow_path_force_integral_Ns": 2.0 if assist else 4.0,
    }  # fmt: skip


def test_summary_names_the_worst_rcm_trial_and_the_trials_outside_the_human_ranges(monkeypatch: pytest.MonkeyPatch) -> None:
    inside = [[0.33, -0.39, 0.18], [0.40, -0.35, 0.22]]
    above = [[0.33, -0.39, 0.18], [0.40, -0.35, 0.2421]]  # 11.1 mm over the top
    results = [
        _result(trainee, benchmark, assist, 0, rcm_mm=0.001, box_m=inside)
        for trainee in bench_trials.TRAINEES for benchmark in (1, 2) for assist in (True, False)
    ]  # fmt: skip
    results[3] = _result("novice", 2, False, 0, rcm_mm=0.04, box_m=above)
    results[5] = _result("intermediate", 1, False, 0, rcm_mm=0.001, box_m=inside, duration_s=120.5)
    human_box = (np.array([0.323, -0.405, 0.176]), np.array([0.411, -0.338, 0.231]), 16)
    monkeypatch.setattr(bench_trials, "human_tcp_volume", lambda logs: human_box)
    figures = bench_trials.summarise(results, range(1), logs=Path("logs"))
    assert figures["rcm_error_max_mm"] == 0.04
    assert figures["rcm_error_max_trial"] == ["novice", 2, False, 0]
    assert figures["trials_inside_human_volume"] == "7/8"
    assert figures["outside_human_volume_mm"] == [["novice", 2, False, 0, 11.1]]
    assert figures["intermediate_durations_in_human_range"] == "3/4"
    assert figures["durations_outside_human_range_s"] == [["intermediate", 1, False, 0, 120.5]]
