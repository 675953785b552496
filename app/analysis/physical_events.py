"""Grasp and release of a logged trial, found from what the jaws and the TCP did (no SCOPE state).

:func:`trial_events` reads a logged trial's TCP pose and gripper opening (records paired by index,
:meth:`~twinscope.app.analysis.dlr_logs.LoggedTrial.paired_records`) and finds the transport:

- the jaws' closes, with hysteresis: closed once the opening falls below :data:`JAWS_CLOSED`, open
  again once it rises above :data:`JAWS_OPEN`;
- the grasp: the first close after which, before the jaws open again, the TCP rises at least
  :data:`LIFT_MIN` above its height at the close and moves at least :data:`CARRY_MIN` horizontally
  from where it closed (a close present from the log's first record is not one: the jaws must open
  to take the tube);
- the release: that close's reopening, when it lies at least :data:`CARRY_MIN` from the grasp.

Each estimate the log cannot give is ``None`` with its reason (:attr:`TrialEvents.grasp_problem`,
:attr:`TrialEvents.release_problem`). The thresholds' evidence: docs/calibration.md#physical-events.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twinscope.app.analysis.dlr_logs import LogFormatError, LoggedTrial
from twinscope.twin.errors import TwinscopeError

__all__ = [
    "APPROACH_S",
    "CARRY_MIN",
    "JAWS_CLOSED",
    "JAWS_OPEN",
    "LIFT_MIN",
    "EventsError",
    "JawClose",
    "TrialEvents",
    "find_transport",
    "jaw_closes",
    "trial_events",
]

JAWS_CLOSED = 0.08  # [rad] below: the jaws are closed (closed on the ring 0.002-0.04, open 0.15-0.21 in the logs)
JAWS_OPEN = 0.12  # [rad] above: open again; below the 0.14 rad that takes the 3 mm tube between the faces at the TCP
LIFT_MIN = 0.010  # [m] a transport lifts the TCP this far above its height at the close
CARRY_MIN = 0.030  # [m] and carries it this far horizontally; a release this far from the grasp placed the ring elsewhere
APPROACH_S = 5.0  # [s] of the approach before a grasp kept for the ring's start (scene_estimate.ring_start_xy)


class EventsError(TwinscopeError):
    """A logged trial lacks the streams the physical events are found from, or they cannot be paired."""


@dataclass(frozen=True, kw_only=True)
class JawClose:
    """One close of the jaws: record indices of the close and of the reopening (None: closed to the log's end)."""

    start: int
    end: int | None


def jaw_closes(gripper: np.ndarray) -> list[JawClose]:
    """The closes of an opening series [rad], with hysteresis (:data:`JAWS_CLOSED`, :data:`JAWS_OPEN`)."""
    closes: list[JawClose] = []
    start: int | None = 0 if gripper[0] < JAWS_CLOSED else None
    for i, opening in enumerate(gripper):
        if start is None and opening < JAWS_CLOSED:
            start = i
        elif start is not None and opening > JAWS_OPEN:
            closes.append(JawClose(start=start, end=i))
            start = None
    if start is not None:
        closes.append(JawClose(start=start, end=None))
    return closes


@dataclass(frozen=True, kw_only=True)
class TrialEvents:
    """A logged trial's records on the pose clock and its transport; poses are the logged T_world_logtcp (4x4)."""

    name: str
    participant: str
    benchmark: int
    t: np.ndarray  # (N,) [s] from the first pose record
    poses: np.ndarray  # (N, 4, 4)
    gripper: np.ndarray  # (N,) opening [rad]
    cut_short: tuple[str, ...]  # streams whose file ends inside a record (their whole records are used)
    closes: tuple[JawClose, ...]
    i_grasp: int | None
    i_release: int | None
    grasp_problem: str | None  # why there is no grasp (None when there is one)
    release_problem: str | None  # why there is no usable release

    @property
    def T_start(self) -> np.ndarray:
        return self.poses[0]

    @property
    def gripper_start(self) -> float:
        return float(self.gripper[0])

    @property
    def t_grasp(self) -> float | None:
        return None if self.i_grasp is None else float(self.t[self.i_grasp])

    @property
    def T_grasp(self) -> np.ndarray | None:
        return None if self.i_grasp is None else self.poses[self.i_grasp]

    @property
    def t_release(self) -> float | None:
        return None if self.i_release is None else float(self.t[self.i_release])

    @property
    def T_release(self) -> np.ndarray | None:
        return None if self.i_release is None else self.poses[self.i_release]

    @property
    def approach(self) -> np.ndarray:
        """(K, 4, 4) poses of the :data:`APPROACH_S` up to the grasp (empty without one)."""
        if self.i_grasp is None:
            return np.empty((0, 4, 4))
        t_grasp = self.t[self.i_grasp]
        return self.poses[: self.i_grasp + 1][self.t[: self.i_grasp + 1] >= t_grasp - APPROACH_S]

    def as_dict(self) -> dict[str, object]:
        """The events for a report (times [s] from the first pose record, TCP positions [m])."""
        return {
            "grasp_s": self.t_grasp,
            "grasp_tcp": None if self.T_grasp is None else self.T_grasp[:3, 3].tolist(),
            "grasp_problem": self.grasp_problem,
            "release_s": self.t_release,
            "release_tcp": None if self.T_release is None else self.T_release[:3, 3].tolist(),
            "release_problem": self.release_problem,
            "closes_s": [[float(self.t[c.start]), None if c.end is None else float(self.t[c.end])] for c in self.closes],
        }


def find_transport(closes: list[JawClose], positions: np.ndarray, t: np.ndarray) -> tuple[int | None, int | None, str | None, str | None]:
    """(grasp, release, grasp problem, release problem): record indices, or None and why, by the module docstring's rule.

    closes: :func:`jaw_closes` of the opening; positions (N, 3) [m] the TCP; t (N,) [s] their times.
    """
    if not closes:
        return None, None, f"the jaws never close (the opening never falls below {JAWS_CLOSED} rad)", None
    largest = (0.0, 0.0)  # (lift, carry) [m] of the close that carried farthest
    from_start = None
    for close in closes:
        end = len(positions) - 1 if close.end is None else close.end
        held = positions[close.start : end + 1]
        lift = float(held[:, 2].max() - held[0, 2])
        carry = float(np.linalg.norm(held[:, :2] - held[0, :2], axis=1).max())
        if close.start == 0:
            from_start = end
            continue
        if lift < LIFT_MIN or carry < CARRY_MIN:
            largest = max(largest, (lift, carry), key=lambda pair: pair[1])
            continue
        if close.end is None:
            return close.start, None, None, "the log ends with the jaws closed"
        moved = float(np.linalg.norm(positions[close.end, :2] - positions[close.start, :2]))
        if moved < CARRY_MIN:
            return (
                close.start,
                None,
                None,
                f"the jaws reopen {moved * 1e3:.0f} mm from the grasp (a carry is at least {CARRY_MIN * 1e3:.0f} mm)",
            )
        return close.start, close.end, None, None
    if from_start is not None and len(closes) == 1:
        return None, None, f"the jaws are closed from the log's start to {t[from_start]:.1f} s and never close again", None
    lift, carry = largest
    return (
        None,
        None,
        (
            f"no close of the jaws is followed by a lift of {LIFT_MIN * 1e3:.0f} mm and a carry of {CARRY_MIN * 1e3:.0f} mm "
            f"(the farthest: lift {lift * 1e3:.0f} mm, carry {carry * 1e3:.0f} mm)"
        ),
        None,
    )


def trial_events(trial: LoggedTrial) -> TrialEvents:
    """The trial's transport from gripper_pos.p and gripper_angle.p (:class:`EventsError` without them)."""
    missing = [name for name in ("gripper_pos", "gripper_angle") if not trial.has(name)]
    if missing:
        raise EventsError(f"{trial.folder.name}: no {' or '.join(m + '.p' for m in missing)}: the grasp cannot be found")
    try:
        n = trial.paired_records("gripper_pos", "gripper_angle")
    except LogFormatError as exc:
        raise EventsError(str(exc)) from None
    if n < 2:
        raise EventsError(f"{trial.folder.name}: {n} paired record(s) of gripper_pos.p and gripper_angle.p")
    t_pose, poses = trial.tcp_poses()
    _, gripper = trial.gripper_angles()
    poses, gripper = poses[:n], gripper[:n]
    t = t_pose[:n] - t_pose[0]
    closes = jaw_closes(gripper)
    i_grasp, i_release, grasp_problem, release_problem = find_transport(closes, poses[:, :3, 3], t)
    return TrialEvents(
        name=trial.folder.name,
        participant=trial.participant,
        benchmark=trial.benchmark,
        t=t,
        poses=poses,
        gripper=gripper,
        cut_short=tuple(name for name in ("gripper_pos", "gripper_angle") if trial.streams[name].truncated),
        closes=tuple(closes),
        i_grasp=i_grasp,
        i_release=i_release,
        grasp_problem=grasp_problem,
        release_problem=release_problem,
    )
