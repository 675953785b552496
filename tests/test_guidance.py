"""The guidance-hypothesis evidence from the logs: the model's ratio inverted, and what the logs give."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from twinscope.app.analysis.guidance import _predicted_ratio, _transfer_for, guidance_evidence
from twinscope.app.trials.study import load_cohort


@pytest.mark.parametrize("benchmark", [1, 2])
def test_the_transfer_that_predicts_a_ratio_is_found_again(benchmark: int) -> None:
    cohort = load_cohort()
    for transfer in (-0.9, -0.4, 0.0, 0.3, 0.8):
        found, at_bound = _transfer_for(cohort, benchmark, _predicted_ratio(cohort, benchmark, transfer))
        assert found == pytest.approx(transfer, abs=1e-9) and not at_bound
    # reliance (transfer < 0) leaves the guided group with more practice to make up: a larger trial-5 deviation
    assert _predicted_ratio(cohort, benchmark, -0.5) > 1.0 > _predicted_ratio(cohort, benchmark, 0.5)
    assert _transfer_for(cohort, benchmark, 10.0) == (-1.0, True)


def test_the_logs_give_one_cell_per_benchmark_and_skill_each_consistent_with_the_model(dlr_dataset: Path) -> None:
    cohort = load_cohort()
    evidence = guidance_evidence(dlr_dataset)
    assert evidence.participants == {"test": ("VP3",), "control": ("VP9",)}
    cells = {(c.benchmark, c.skill): c for c in evidence.cells}
    assert {(1, "pick"), (1, "place"), (2, "pick"), (2, "follow_path")} <= set(cells)  # VP9's trial-5 place log is cut: no place
    for cell in cells.values():
        assert cell.test == ("VP3",) and cell.control == ("VP9",)
        if not cell.at_bound:
            assert _predicted_ratio(cohort, cell.benchmark, cell.transfer) == pytest.approx(cell.ratio, rel=1e-9)
    assert math.isfinite(evidence.median_transfer)


def test_one_group_alone_gives_no_cell(dlr_dataset: Path, tmp_path: Path) -> None:
    (tmp_path / "VP9").mkdir()
    for trial in (dlr_dataset / "VP9").iterdir():
        (tmp_path / "VP9" / trial.name).symlink_to(trial)
    evidence = guidance_evidence(tmp_path)
    assert evidence.cells == () and math.isnan(evidence.median_transfer)
    assert evidence.participants == {"test": (), "control": ("VP9",)}
