"""The replay's figures over every logged trial of the study's logs (issue 19), with and without leaving each participant out."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from twinscope.app.analysis.replay import replay_all


@pytest.fixture(scope="module")
def pooled(dlr_dataset: Path) -> dict[str, Any]:
    return replay_all(dlr_dataset)


def test_every_replayable_trial_keeps_its_skills_its_timing_and_ends_on_the_pin(pooled: dict[str, Any]) -> None:
    assert pooled["trials"] >= 13
    assert pooled["skill_order_fraction"] == 1.0
    assert pooled["transition_timing_fraction"] >= 0.85
    assert pooled["ring_on_pin_fraction"] == 1.0


def test_the_replayed_fixture_forces_follow_the_logged_ones(pooled: dict[str, Any]) -> None:
    correlation, ratio = pooled["force_correlation_median"], pooled["force_ratio_median"]
    assert correlation["follow_path"] >= 0.6 and 0.7 <= ratio["follow_path"] <= 1.4
    assert correlation["pick"] >= 0.8
    assert correlation["place"] >= 0.7
    # benchmark two's path force is the path fixture's own, on the session's curve
    benchmark_two = [r["force_correlation"]["follow_path"] for r in pooled["per_trial"] if r["benchmark"] == 2]
    assert benchmark_two and min(benchmark_two) >= 0.75


def test_leaving_each_participant_out_keeps_skills_rings_and_timings(dlr_dataset: Path) -> None:
    folds = replay_all(dlr_dataset, leave_one_participant_out=True)
    assert set(folds["per_participant"]) == {"VP3", "VP9"}
    assert folds["skill_order_fraction"] >= 0.9
    assert folds["ring_on_pin_fraction"] >= 0.9
    assert folds["transition_timing_fraction"] >= 0.8
