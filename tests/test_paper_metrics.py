"""The paper's per-skill metrics on the human logs, checked against an independent computation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.dlr_logs import read_stream, read_trial
from twinscope.app.analysis.paper_metrics import accumulate, human_trial_metrics

PICK = {
    "init_state",
    "init_state_here",
    "start_state",
    "start_state_here",
    "close_to_ring",
    "close_to_ring_pick",
    "x_y_perfectly over ring",
    "x_y_perfectly_over_ring",
    "valid_grasp_position",
}
FOLLOW = {"ring_grasped", "transition_with_spline", "goal_state"}
PLACE = {"enter_place", "start_place", "close_to_pin_place", "over_pin", "valid_release_position", "placed"}


def _by_the_readme(folder: Path, path_file: str | None) -> dict[str, tuple[float, float, float]]:
    """The README's method, written out sample by sample with no project code but the file reader."""
    sct = read_stream(folder / "sct_data.p")
    info1 = read_stream(folder / "fixture_forces_info1.p").payloads
    info2 = read_stream(folder / f"{path_file}.p").payloads if path_file else None
    names = [str(p).strip() for p in sct.payloads]
    result = {}
    for skill, members in (("pick", PICK), ("follow_path", FOLLOW), ("place", PLACE)):
        force = torque = duration = 0.0
        for i, name in enumerate(names):
            if name not in members:
                continue
            row = info2[i] if (info2 is not None and ("transition" in name or "grasped" in name)) else info1[i]
            values = [float(v) for v in np.asarray(row).ravel()]
            force += math.sqrt(sum(v * v for v in values[0:3]))
            torque += math.sqrt(sum(v * v for v in values[3:6]))
            first_of_visit = i == 0 or names[i - 1] != name
            last_of_visit = i == len(names) - 1 or names[i + 1] != name
            if first_of_visit:
                entered = sct.times[i]
            if last_of_visit:
                duration += sct.times[i] - entered
        result[skill] = (force, torque, duration)
    return result


@pytest.mark.parametrize(
    ("folder", "path_file"),
    [
        ("VP9/VP9_with_1", None),
        ("VP3/VP3_with_2", None),
        ("VP9/VP9_spline_with_2", "fixture_forces_info2"),
        ("VP3/VP3_spline_without_2", "calculated_spline_forces_for_gripper_pos"),
    ],
)
def test_skill_sums_and_durations_match_the_published_method(dlr_dataset: Path, folder: str, path_file: str | None) -> None:
    metrics = human_trial_metrics(read_trial(dlr_dataset / folder))
    assert metrics.problems == ()
    expected = _by_the_readme(dlr_dataset / folder, path_file)
    for skill, (force, torque, duration) in expected.items():
        got = metrics.skills[skill]
        assert got.force_sum == pytest.approx(force, rel=1e-6, abs=1e-9)
        assert got.torque_sum == pytest.approx(torque, rel=1e-6, abs=1e-9)
        assert got.duration_s == pytest.approx(duration, rel=1e-6, abs=1e-9)
    assert metrics.skills["pick"].force_sum > 0 and metrics.skills["place"].duration_s > 0


def test_missing_and_truncated_files_are_named_and_what_is_whole_is_kept(dlr_dataset: Path) -> None:
    no_forces = human_trial_metrics(read_trial(dlr_dataset / "VP3" / "VP3_without_1"))
    assert any("missing fixture_forces_info1.p" in p for p in no_forces.problems)
    assert math.isnan(no_forces.skills["pick"].force_sum) and no_forces.skills["pick"].duration_s > 1.0
    cut = human_trial_metrics(read_trial(dlr_dataset / "VP9" / "VP9_with_3"))
    assert any("sct_data.p is truncated" in p for p in cut.problems)
    assert cut.skills["pick"].force_sum > 0


def test_a_visit_lasts_from_its_first_to_its_last_sample() -> None:
    times = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    states = ["start_state", "start_state", "ring_grasped", "start_state", "start_state", "placed"]
    skills = accumulate(times, states, np.ones(6), np.zeros(6))
    assert skills["pick"].duration_s == pytest.approx(2.0)  # 0..1 and 3..4
    assert skills["follow_path"].duration_s == 0.0  # one sample
    assert skills["pick"].force_sum == 4.0 and skills["place"].samples == 1
