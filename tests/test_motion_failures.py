"""Paper 003's motion metrics and paper 004's failure taxonomy, and the report of a session without study trials."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.failures import GOAL_REGION, LIFT_CLEAR, SETTLE_S, classify
from twinscope.app.analysis.motion import TRIAL, motion_metrics
from twinscope.app.analysis.report import build_report
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialSpec, run_and_store


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


def test_a_straight_handle_path_gives_its_length_speed_and_the_clutch_presses() -> None:
    t = np.arange(201) * 0.01  # 2 s at 100 Hz
    speed = 0.05  # [m/s] along x
    handle = np.column_stack((speed * t, np.zeros_like(t), np.zeros_like(t)))
    tcp = handle / 4.0  # a motion scaling of 1/4
    states = ["close_to_ring"] * 100 + ["over_pin"] * 101  # pick for the first second, place after
    clutch = np.zeros_like(t)
    clutch[20:30] = 1.0  # pressed in pick
    clutch[150:160] = 1.0  # and once in place
    metrics = motion_metrics(t, states, tcp, handle, clutch)
    whole = metrics[TRIAL]
    assert whole.duration_s == pytest.approx(2.0)
    assert whole.handle_path_m == pytest.approx(0.1)
    assert whole.handle_speed_mps == pytest.approx(speed)
    assert whole.tcp_path_m == pytest.approx(0.025)
    assert whole.clutch_count == 2
    assert metrics["pick"].duration_s == pytest.approx(1.0)  # intervals 0..99 begin in pick
    assert metrics["pick"].handle_path_m == pytest.approx(0.05)
    assert (metrics["pick"].clutch_count, metrics["place"].clutch_count) == (1, 1)
    assert metrics["follow_path"].duration_s == 0.0 and math.isnan(metrics["follow_path"].tcp_speed_mps)
    logged = motion_metrics(t, states, tcp)  # a log: no handle, no clutch
    assert logged[TRIAL].handle_path_m is None and logged[TRIAL].clutch_count is None


def _case(events: list[tuple[float, float, bool, bool, float, float, bool]]) -> dict[str, int]:
    """Samples at 10 ms from (duration [s], gripper angle, attempt, held, height, goal distance, on goal) pieces."""
    pieces = [np.full(round(d / 0.01), 0.0) for d, *_ in events]
    columns = [np.concatenate([np.full(p.size, e[k]) for p, e in zip(pieces, events, strict=True)]) for k in range(1, 7)]
    t = np.arange(columns[0].size) * 0.01
    counts = classify(t, columns[0], columns[1].astype(bool), columns[2].astype(bool), columns[3], columns[4], columns[5].astype(bool))
    return {kind: getattr(counts, kind) for kind in ("attempts", "grasp_failure", "pickup_failure", "drop_en_route", "dropoff_failure")}


OPEN, CLOSED = 0.2, 0.01
FAR = 3 * GOAL_REGION
LIFTED = 2 * LIFT_CLEAR


def test_the_failure_classifier_names_each_kind_and_passes_a_clean_trial() -> None:
    approach = (0.5, OPEN, True, False, 0.0, FAR, False)
    grasped = (0.5, CLOSED, True, True, 0.0, FAR, False)
    carried = (0.5, CLOSED, False, True, LIFTED, FAR, False)
    at_goal = (0.5, CLOSED, False, True, LIFTED, 0.0, False)
    settle = SETTLE_S + 0.2
    placed = (settle, OPEN, False, False, 0.0, 0.0, True)
    clean = _case([approach, grasped, carried, at_goal, placed])
    assert clean == {"attempts": 1, "grasp_failure": 0, "pickup_failure": 0, "drop_en_route": 0, "dropoff_failure": 0}
    missed = _case([approach, (0.5, CLOSED, True, False, 0.0, FAR, False), (0.5, OPEN, True, False, 0.0, FAR, False)])
    assert missed["grasp_failure"] == 1 and missed["attempts"] == 1
    slipped = _case([approach, grasped, (0.5, CLOSED, True, False, 0.0, FAR, False)])  # lost from closed jaws, not lifted
    assert slipped["pickup_failure"] == 1 and slipped["grasp_failure"] == 0
    dropped = _case([approach, grasped, carried, (0.5, OPEN, False, False, 0.0, FAR, False)])
    assert dropped["drop_en_route"] == 1 and dropped["pickup_failure"] == 0
    off_pin = _case([approach, grasped, carried, at_goal, (settle, OPEN, False, False, 0.0, 0.0, False)])
    assert off_pin["dropoff_failure"] == 1 and off_pin["drop_en_route"] == 0
    cut = _case([approach, grasped, carried, at_goal, (SETTLE_S / 2, OPEN, False, False, 0.0, 0.0, False)])
    assert cut["dropoff_failure"] == 0  # the data end before the ring's resting place is known


@pytest.fixture(scope="module")
def scripted_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    folder = tmp_path_factory.mktemp("store")
    with TrialStore.open(folder) as store:
        session = store.create_session("twinscope trial", "simulated")
        summary = run_and_store(store, session, None, TrialSpec(benchmark=1, assist=False, trainee="novice", seed=3, time_limit_s=90.0))
    return folder, summary


def test_a_stored_scripted_trial_reports_motion_and_failures_consistent_with_its_summary(
    scripted_store: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    folder, summary = scripted_store
    written = build_report(folder, tmp_path, session_id=1)
    motion = {row["segment"]: row for row in _rows(tmp_path / "motion.csv")}
    whole = motion["trial"]
    assert float(whole["tcp_path_m"]) == pytest.approx(summary["tcp_path_length_m"], rel=0.01)
    assert int(whole["clutch_count"]) == summary["clutch_count"]
    skills = summary["skills"]
    assert isinstance(skills, dict)
    for skill in ("pick", "place"):
        assert float(motion[skill]["duration_s"]) == pytest.approx(skills[skill]["duration_s"], abs=0.02)
    assert float(whole["handle_path_m"]) > float(whole["tcp_path_m"])  # the handle moves more than the scaled TCP
    (failures,) = _rows(tmp_path / "failures.csv")
    assert int(failures["attempts"]) >= 1 and failures["outcome"] == summary["outcome"]
    page = written.html.read_text()
    assert "Motion per skill" in page and "Failures" in page and "drop en route" in page


def test_a_session_without_study_trials_says_what_it_holds_and_draws_no_figures(
    scripted_store: tuple[Path, dict[str, object]], tmp_path: Path
) -> None:
    folder, _ = scripted_store
    out = tmp_path / "out"
    command = [sys.executable, "-m", "twinscope.app.cli", "report", str(folder), "--session", "1", "--out", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "no study trials" in done.stdout and "1 trials" in done.stdout and "novice (1)" in done.stdout
    assert not list(out.glob("*.png")) and not list(out.glob("*.svg"))
    page = (out / "report.html").read_text()
    assert "What the session holds" in page and "benchmarks: 1 (1)" in page and "Motion per skill" in page
    unknown = subprocess.run([*command[:5], "--session", "99", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert unknown.returncode == 2
    assert "no session 99" in unknown.stderr


def test_the_human_logs_give_motion_and_failures_for_both_participants(dlr_dataset: Path, tmp_path: Path) -> None:
    build_report(dlr_dataset, tmp_path)
    failures = _rows(tmp_path / "failures.csv")
    motion = _rows(tmp_path / "motion.csv")
    for participant in ("VP3", "VP9"):
        mine = [row for row in failures if row["subject"] == participant]
        assert mine and all(int(row["attempts"]) >= 1 for row in mine)
        moved = [row for row in motion if row["subject"] == participant and row["segment"] == "trial"]
        assert moved and all(0.1 < float(row["tcp_path_m"]) < 1.0 for row in moved)  # the tool moves cm, trials last 25-113 s
        assert all(row["handle_path_m"] == "" and row["clutch_count"] == "" for row in moved)  # not in the logs
    page = (tmp_path / "report.html").read_text()
    assert "not in the logs" in page
