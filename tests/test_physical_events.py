"""Grasp and release from what the jaws and the TCP did: the rule on made-up series, and on the real logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.dlr_logs import find_trial_folders, read_trial
from twinscope.app.analysis.physical_events import (
    CARRY_MIN,
    JAWS_CLOSED,
    JAWS_OPEN,
    LIFT_MIN,
    EventsError,
    JawClose,
    find_transport,
    jaw_closes,
    trial_events,
)

OPEN, CLOSED = 0.2, 0.01  # [rad]


def test_closes_have_hysteresis() -> None:
    # a dip to between the two thresholds is not a reopening; one above JAWS_OPEN is
    opening = np.array([OPEN, CLOSED, 0.5 * (JAWS_CLOSED + JAWS_OPEN), CLOSED, OPEN, OPEN, CLOSED, CLOSED])
    assert jaw_closes(opening) == [JawClose(start=1, end=4), JawClose(start=6, end=None)]
    assert jaw_closes(np.array([CLOSED, OPEN])) == [JawClose(start=0, end=1)]
    assert jaw_closes(np.full(5, OPEN)) == []


def _carry(n_before: int, lift: float, carry: float, n_hold: int = 100, back: bool = False) -> np.ndarray:
    """TCP positions: n_before at rest, then n_hold records that rise by lift and move carry in x (back: and return)."""
    s = np.linspace(0.0, 1.0, n_hold)
    x = carry * (np.sin(np.pi * s) if back else s)
    held = np.column_stack([x, np.zeros(n_hold), lift * np.sin(np.pi * s)])
    return np.vstack([np.zeros((n_before, 3)), held, np.tile(held[-1], (20, 1))])


def _closes(n_before: int, n_hold: int = 100, *, reopen: bool = True) -> list[JawClose]:
    return [JawClose(start=n_before, end=n_before + n_hold if reopen else None)]


def test_the_transport_is_the_first_close_followed_by_a_lift_and_a_carry() -> None:
    positions = _carry(10, 2.0 * LIFT_MIN, 2.0 * CARRY_MIN)
    t = np.arange(len(positions)) * 0.01
    failed_attempt = JawClose(start=2, end=6)  # closed at rest: no lift, no carry
    assert find_transport([failed_attempt, *_closes(10)], positions, t) == (10, 110, None, None)


def test_a_close_without_enough_lift_or_carry_is_not_a_grasp() -> None:
    t = np.arange(130) * 0.01
    grasp, release, problem, _ = find_transport(_closes(10), _carry(10, 0.5 * LIFT_MIN, 2.0 * CARRY_MIN), t)
    assert grasp is None and release is None and problem is not None and problem.startswith("no close of the jaws is followed by a lift")
    grasp, _, problem, _ = find_transport(_closes(10), _carry(10, 2.0 * LIFT_MIN, 0.5 * CARRY_MIN), t)
    assert grasp is None and problem is not None and f"carry {0.5 * CARRY_MIN * 1e3:.0f} mm" in problem


def test_a_close_from_the_logs_start_is_not_a_grasp() -> None:
    positions = _carry(0, 2.0 * LIFT_MIN, 2.0 * CARRY_MIN)
    t = np.arange(len(positions)) * 0.01
    grasp, _, problem, _ = find_transport(_closes(0), positions, t)
    assert grasp is None and problem == "the jaws are closed from the log's start to 1.0 s and never close again"


def test_the_release_is_the_reopening_after_a_carry() -> None:
    t = np.arange(130) * 0.01
    _, release, _, problem = find_transport(_closes(10, reopen=False), _carry(10, 2.0 * LIFT_MIN, 2.0 * CARRY_MIN), t)
    assert release is None and problem == "the log ends with the jaws closed"
    # carried out and back: reopened where it closed, so the ring was not taken anywhere
    grasp, release, _, problem = find_transport(_closes(10), _carry(10, 2.0 * LIFT_MIN, 2.0 * CARRY_MIN, back=True), t)
    assert grasp == 10 and release is None and problem is not None and problem.startswith("the jaws reopen 0 mm from the grasp")


def test_a_trial_without_the_jaws_file_is_refused(dlr_dataset: Path) -> None:
    trial = read_trial(dlr_dataset / "VP3" / "VP3_without_1")  # no gripper_pos.p
    with pytest.raises(EventsError, match=r"VP3_without_1: no gripper_pos.p: the grasp cannot be found"):
        trial_events(trial)


def test_the_logs_grasps_and_releases_fall_where_the_real_scope_saw_them(dlr_dataset: Path) -> None:
    """Checked against the logged states, which the events never read: the jaws close after SCOPE
    entered ring_grasped (the real one did as the open jaws came down) and before goal_state, and in
    the logs that reach placed they open after valid_release_position and at most 0.5 s before placed
    (0.13-0.39 s in the logs)."""
    found = 0
    for folder in find_trial_folders(dlr_dataset):
        trial = read_trial(folder)
        if not trial.has("gripper_pos", "gripper_angle"):
            continue
        events = trial_events(trial)
        assert events.grasp_problem is None, folder.name
        n = events.t.size
        states = np.asarray(trial.states()[1][:n], dtype=object)
        assert events.i_grasp is not None
        visited = set(states[: events.i_grasp + 1])
        assert "ring_grasped" in visited and "goal_state" not in visited, folder.name
        if events.i_release is not None:
            found += 1
            placed = np.flatnonzero(states == "placed")
            if placed.size:
                assert "valid_release_position" in set(states[: events.i_release + 1]), folder.name
                assert 0.0 < events.t[placed[0]] - events.t[events.i_release] < 0.5, folder.name
            else:
                assert trial.truncated, folder.name  # released, and the log cut short before SCOPE said placed
        else:
            assert events.release_problem is not None and trial.truncated, folder.name
    assert found == 15  # 13 logs reaching placed and 2 cut short after the release


def test_noise_and_dropped_cycles_move_the_events_by_a_record_or_two(dlr_dataset: Path) -> None:
    """Every third logger cycle dropped (from every file alike), the opening +-0.01 rad and the TCP
    +-0.3 mm of noise: the same grasp and release, within the records dropped around them."""
    rng = np.random.default_rng(0)
    for name in ("VP3_with_2", "VP9_spline_with_1", "VP9_without_1"):
        events = trial_events(read_trial(dlr_dataset / name.split("_")[0] / name))
        keep = np.arange(events.t.size) % 3 != 2
        positions = events.poses[keep, :3, 3] + rng.uniform(-3e-4, 3e-4, (int(keep.sum()), 3))
        gripper = events.gripper[keep] + rng.uniform(-0.01, 0.01, int(keep.sum()))
        t = events.t[keep]
        grasp, release, _, _ = find_transport(jaw_closes(gripper), positions, t)
        assert grasp is not None and release is not None and events.t_grasp is not None and events.t_release is not None
        assert abs(t[grasp] - events.t_grasp) < 0.03 and abs(t[release] - events.t_release) < 0.03, name
