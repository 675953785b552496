"""Paper 003's motion metrics per trial and skill, from a stored trial's series or a human log.

Paper 003 (Section III-D) measures i) the master's (here: the handle's) total trajectory length M [m],
ii) the task completion time T [s], iii) the average speed of the slave (here: the instrument's TCP)
A, and iv) the number of clutching events C. Per segment (the whole trial, or the samples whose SCT
state belongs to a skill, :func:`~twinscope.app.analysis.paper_metrics.skill_of_state`):

- ``duration_s``: the summed sample intervals that begin in the segment (interval i -> i+1 counts
  toward sample i's state);
- ``handle_path_m`` / ``tcp_path_m``: the summed straight distances between consecutive positions over
  those intervals, handle position in the device frame, TCP in the world;
- ``handle_speed_mps`` / ``tcp_speed_mps``: path / duration (``tcp_speed_mps`` is paper 003's A, in SI);
- ``clutch_count``: presses of the clutch (rising edges of the recorded ``clutch`` column, a press
  held from the first sample counting once), each toward the state where it began.

A quantity the source does not hold (the human logs record no handle pose and no clutch) is None,
never an estimate. The trial loop's own ``tcp_path_length_m`` and ``clutch_count`` (summary) are
exact at 1 kHz; the series is recorded at 250 Hz, so its path is the same path sampled more coarsely.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from twinscope.app.analysis.dlr_logs import LoggedTrial
from twinscope.app.analysis.paper_metrics import SKILLS, skill_of_state
from twinscope.app.trials.store import TrialStore

__all__ = ["TRIAL", "MotionMetrics", "logged_motion", "motion_metrics", "stored_motion"]

TRIAL = "trial"  # the segment of every sample


@dataclass(frozen=True, kw_only=True)
class MotionMetrics:
    """One segment's motion; None where the source does not record the quantity."""

    duration_s: float
    handle_path_m: float | None
    handle_speed_mps: float | None
    tcp_path_m: float
    tcp_speed_mps: float  # NaN for a segment without time
    clutch_count: int | None
    samples: int


def _speed(path: float, duration: float) -> float:
    return path / duration if duration > 0.0 else float("nan")


def motion_metrics(
    t_s: np.ndarray,
    states: Sequence[str],
    p_world_tcp: np.ndarray,
    p_device_handle: np.ndarray | None = None,
    clutch: np.ndarray | None = None,
) -> dict[str, MotionMetrics]:
    """The metrics of the whole trial (:data:`TRIAL`) and of each skill, from aligned samples.

    t_s (n,) [s]; states (n,) SCT state names; p_world_tcp (n, 3) [m]; p_device_handle (n, 3) [m] or
    None (not recorded); clutch (n,) 1 while pressed, or None (not recorded).
    """
    t_s = np.asarray(t_s, dtype=float)
    n = t_s.size
    skills = skill_of_state()
    labels = np.array([skills.get(state, "") for state in states], dtype=object)
    dt = np.diff(t_s)
    tcp_steps = np.linalg.norm(np.diff(np.asarray(p_world_tcp, dtype=float), axis=0), axis=1)
    handle_steps = None if p_device_handle is None else np.linalg.norm(np.diff(np.asarray(p_device_handle, dtype=float), axis=0), axis=1)
    presses = None
    if clutch is not None:
        pressed = np.asarray(clutch, dtype=float) > 0.5
        presses = pressed & ~np.concatenate(([False], pressed[:-1]))
    out = {}
    for segment in (TRIAL, *SKILLS):
        in_segment = np.ones(n, dtype=bool) if segment == TRIAL else labels == segment
        intervals = in_segment[:-1]
        duration = float(dt[intervals].sum())
        tcp_path = float(tcp_steps[intervals].sum())
        handle_path = None if handle_steps is None else float(handle_steps[intervals].sum())
        out[segment] = MotionMetrics(
            duration_s=duration,
            handle_path_m=handle_path,
            handle_speed_mps=None if handle_path is None else _speed(handle_path, duration),
            tcp_path_m=tcp_path,
            tcp_speed_mps=_speed(tcp_path, duration),
            clutch_count=None if presses is None else int(presses[in_segment].sum()),
            samples=int(in_segment.sum()),
        )
    return out


def stored_motion(store: TrialStore, trial_id: int) -> dict[str, MotionMetrics]:
    """:func:`motion_metrics` of a complete stored trial's series (handle, TCP, clutch, SCT state)."""
    series = store.series(trial_id, ["t", "device_pose", "clutch", "tcp_pose", "sct_state"])
    return motion_metrics(series["t"], list(series["sct_state"]), series["tcp_pose"][:, :3], series["device_pose"][:, :3], series["clutch"])


def logged_motion(trial: LoggedTrial) -> dict[str, MotionMetrics]:
    """:func:`motion_metrics` of a human log: TCP (``gripper_pos``) and states paired by index; no handle, no clutch."""
    times, states = trial.states()
    tcp_times, T_world_tcp = trial.tcp_poses()
    n = min(len(states), tcp_times.size)
    return motion_metrics(times[:n], states[:n], T_world_tcp[:n, :3, 3])
