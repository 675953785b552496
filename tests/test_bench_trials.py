"""The trial matrix's summary names the trials behind its worst figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twinscope.app.bench import trials as bench_trials
from twinscope.twin.errors import ConfigError, ParameterError


def _result(
    trainee: str, benchmark: int, assist: bool, seed: int, *, rcm_mm: float, box_m: list[list[float]], duration_s: float = 40.0
) -> dict:
    return {
        "trainee": trainee, "benchmark": benchmark, "assist": assist, "seed": seed, "outcome": "placed",
        "invalid_reason": "", "duration_s": duration_s, "failures": {}, "rcm_error_max_mm": rcm_mm,
        "max_rendered_force_N": 1.0, "tcp_box_m": box_m, "wall_time_s": 10.0, "clutch_count": 0, "workload": 5,
        "follow_path_force_integral_Ns": 2.0 if assist else 4.0, "carry_force_sum": 200.0 if assist else 400.0,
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


# --- bands -------------------------------------------------------------------------------------

INSIDE_BOX = [[0.33, -0.39, 0.18], [0.40, -0.35, 0.22]]
HUMAN_BOX = (np.array([0.323, -0.405, 0.176]), np.array([0.411, -0.338, 0.231]), 16)
TYPICAL_DURATION_S = {("novice", 1): 46.0, ("novice", 2): 66.0, ("intermediate", 1): 29.5, ("intermediate", 2): 40.0}


def _matrix(seeds: range = range(20)) -> list[dict]:
    """A whole matrix as the bit-identical code ran it, in round numbers: every trial placed, effect 84.6 %."""
    results = []
    for trainee, benchmark, assist, seed, _, _ in bench_trials.jobs(seeds):
        result = _result(trainee, benchmark, assist, seed, rcm_mm=0.0006, box_m=INSIDE_BOX)
        result["duration_s"] = TYPICAL_DURATION_S[trainee, benchmark] + 0.1 * (seed % 3)
        result["follow_path_force_integral_Ns"] = 40.0 if assist else 260.0
        results.append(result)
    return results


def _find(results: list[dict], trainee: str, benchmark: int, assist: bool, seed: int) -> dict:
    return next(r for r in results if (r["trainee"], r["benchmark"], r["assist"], r["seed"]) == (trainee, benchmark, assist, seed))


def _checked(results: list[dict], monkeypatch: pytest.MonkeyPatch | None = None) -> dict:
    logs = None
    if monkeypatch is not None:
        monkeypatch.setattr(bench_trials, "human_tcp_volume", lambda logs: HUMAN_BOX)
        logs = Path("logs")
    figures = bench_trials.summarise(results, range(20), logs=logs)
    return figures | bench_trials.check_bands(figures, bench_trials.load_bands(), 20)


def test_a_matrix_like_the_bit_identical_one_holds_every_band(monkeypatch: pytest.MonkeyPatch) -> None:
    without_logs = _checked(_matrix())
    assert without_logs["bands_hold"] is True and without_logs["band_violations"] == []
    assert without_logs["bands_not_measured"] == ["trials_inside_human_volume"]
    checked = _checked(_matrix(), monkeypatch)
    assert checked["bands_hold"] is True and checked["bands_not_measured"] == []
    assert {key.removeprefix("band.") for key in checked if key.startswith("band.")} == set(bench_trials.load_bands())
    assert checked["band.novice_b1_assist_on_placed"] == {"value": 1.0, "band": "0.75..1", "holds": True}
    assert checked["band.trials_inside_human_volume"] == {"value": 1.0, "band": "0.9..1", "holds": True}
    assert checked["band.invalid"] == {"value": 0.0, "band": "0..0", "holds": True}
    assert checked["band.novice_b2_follow_path_reduction_percent"]["value"] == pytest.approx(100.0 * (1.0 - 40.0 / 260.0))
    assert checked["band.novice_b2_follow_path_reduction_percent"]["band"] == ">= 40"
    assert checked["band.intermediate_b2_assist_on_duration_s_median"]["value"] == pytest.approx(40.1)  # 40.0, 40.1, 40.2, ...


def test_placed_per_cell_holds_at_its_floor_and_fails_below_it() -> None:
    results = _matrix()
    for seed in range(5):  # 15 of 20 placed: the floor, inclusive
        _find(results, "novice", 1, True, seed)["outcome"] = "timeout"
    assert _checked(results)["band.novice_b1_assist_on_placed"] == {"value": 0.75, "band": "0.75..1", "holds": True}
    _find(results, "novice", 1, True, 5)["outcome"] = "timeout"
    _find(results, "intermediate", 2, False, 0)["outcome"] = "timeout"
    _find(results, "intermediate", 2, False, 1)["outcome"] = "timeout"
    _find(results, "intermediate", 2, False, 2)["outcome"] = "timeout"
    checked = _checked(results)
    assert checked["bands_hold"] is False
    assert checked["band_violations"] == [
        "novice_b1_assist_on_placed = 0.7, band 0.75..1",
        "intermediate_b2_assist_off_placed = 0.85, band 0.9..1",
    ]


def test_one_trial_stuck_until_the_time_limit_fails_the_mean_effect_and_the_rcm_band_but_not_the_placed_pairs() -> None:
    results = _matrix()
    stuck = _find(results, "novice", 2, True, 4)
    stuck |= {"outcome": "timeout", "duration_s": 180.0, "follow_path_force_integral_Ns": 3645.0, "rcm_error_max_mm": 0.585}
    checked = _checked(results)
    mean_on = (19 * 40.0 + 3645.0) / 20
    assert checked["band.novice_b2_follow_path_reduction_percent"]["value"] == pytest.approx(100.0 * (1.0 - mean_on / 260.0))
    assert checked["band_violations"] == [
        f"novice_b2_follow_path_reduction_percent = {100.0 * (1.0 - mean_on / 260.0):.4g}, band >= 40",
        "rcm_error_max_mm = 0.585, band 0..0.05",
    ]
    assert checked["novice_b2_seeds_placed_on_and_off"] == 19
    assert checked["band.novice_b2_follow_path_reduction_percent_placed_pairs"]["holds"] is True


def test_an_invalid_trial_a_slow_cell_and_durations_outside_the_human_range_are_violations() -> None:
    results = _matrix()
    _find(results, "intermediate", 1, True, 3).update(outcome="invalid", invalid_reason="physics blow-up: ring")
    for seed in range(20):
        _find(results, "intermediate", 2, True, seed)["duration_s"] = 44.0 if seed < 15 else 120.0
    checked = _checked(results)
    assert checked["band_violations"] == [
        "invalid = 1, band 0..0",
        "intermediate_b2_assist_on_duration_s_median = 44, band 37.5..43",
        f"intermediate_durations_in_human_range = {74 / 79:.4g}, band 0.95..1",
    ]


def test_a_cell_without_a_placed_trial_fails_its_median_band() -> None:
    results = _matrix()
    for seed in range(20):
        _find(results, "novice", 1, False, seed)["outcome"] = "timeout"
    checked = _checked(results)
    assert checked["band.novice_b1_assist_off_duration_s_median"] == {"value": None, "band": "36.5..59.5", "holds": False}
    assert "novice_b1_assist_off_duration_s_median has no value (no trial to measure it on), band 36.5..59.5" in checked["band_violations"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[invalid]\nlow = 0\nhigh = 0\nper_seed = false\nreason = 'x'\nhihg = 1\n",
            "bands.toml: [invalid.hihg] is not a known key; valid keys are: low, high, per_seed, reason",
        ),
        ("[invalid]\nlow = 0\nhigh = 0\nper_seed = false\n", "bands.toml: [invalid.reason] is missing"),
        ("[invalid]\nlow = 1\nhigh = 0\nper_seed = false\nreason = 'x'\n", "bands.toml: [invalid.low] 1.0 is above high 0.0"),
        ("[invalid]\nper_seed = false\nreason = 'x'\n", "bands.toml: [invalid.low] needs low, high or both"),
        ("[invalid]\nlow = 0\nhigh = 'none'\nper_seed = false\nreason = 'x'\n", "bands.toml: [invalid.high] must be a finite number"),
        ("[invalid]\nlow = 0\nhigh = 0\nper_seed = 1\nreason = 'x'\n", "bands.toml: [invalid.per_seed] must be true or false, got 1"),
        ("[invalid]\nlow = 0\nhigh = 0\nper_seed = false\nreason = ''\n", "bands.toml: [invalid.reason] must be a non-empty string"),
        ("invalid = 0\n", "bands.toml: [invalid] must be a table"),
        ("[invalid\n", "bands.toml is not valid TOML"),
    ],
)
def test_a_malformed_band_file_is_refused_naming_the_file_and_band(text: str, message: str, tmp_path: Path) -> None:
    path = tmp_path / "bands.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as refused:
        bench_trials.load_bands(path)
    assert str(refused.value).startswith(message)


def test_a_band_on_a_figure_the_matrix_does_not_have_names_the_figures(tmp_path: Path) -> None:
    path = tmp_path / "bands.toml"
    path.write_text("[novice_placed]\nlow = 0.5\nhigh = 1.0\nper_seed = true\nreason = 'x'\n")
    bands = bench_trials.load_bands(path)
    figures = bench_trials.summarise(_matrix(), range(20))
    with pytest.raises(
        ParameterError, match=r"bands.toml \[novice_placed\]: the trial matrix has no figure 'novice_placed'; its figures are: seeds, "
    ):
        bench_trials.check_bands(figures, bands, 20, source="bands.toml")
