"""Paper 004's failure taxonomy per trial, from a stored trial's series or a human log.

Paper 004 (Section III-B), mapped from fragments and a receptacle to a ring and its goal pin. Each
closing of the jaws at the ring is a grasp attempt (``attempts``); it ends in at most one failure:

- grasp failure: the jaws closed but never held the ring (they opened again with the ring not in them);
- pickup failure: the ring was held but lost (the jaws opened, or it slipped out of closed jaws) before
  it was lifted clear, ``LIFT_CLEAR`` [m] above where it was grasped;
- drop en route: lost after lifting, before reaching the goal pin region (within ``GOAL_REGION`` [m],
  horizontally, of the goal pin's axis);
- dropoff failure: released in the goal region but not on the goal pin ``SETTLE_S`` after the release
  (data that end sooner leave it unknown: no failure counted).

What is observed differs by source, and the report says which:

- a stored trial: the jaws closed is ``gripper_angle < JAWS_CLOSED``; an attempt is a closing within
  ``NEAR_RING`` of the ring's tube; the ring is held while the jaws are closed and the TCP is within
  ``HOLD_DISTANCE`` of the ring's tube (the recorded ``ring_pose``); the heights and the goal region are
  the ring centre's; on the pin is :func:`~twinscope.twin.odt.pin_through`, the twin's own test;
- a human log (no ring pose is logged): held is the jaws closed while the logged SCT state is one of
  the states the real system's SCOPE entered with the ring grasped (:data:`LOG_HELD_STATES`); heights and
  the goal region are the TCP's; ending on the pin is the log reaching ``placed`` after the release.
  A ring slipping out of closed jaws is not observable in a log.

The thresholds and their evidence (stored scripted trials and both participants' logs) are in
docs/calibration.md, "Failure taxonomy".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from twinscope.app.analysis.dlr_logs import LoggedTrial
from twinscope.app.analysis.paper_metrics import skill_of_state
from twinscope.app.trials.store import TrialStore
from twinscope.twin.odt import pin_through
from twinscope.twin.scene import Pin, Ring, Scene, load_scene
from twinscope.twin.spatial import rotation_from_quat_wxyz

__all__ = [
    "FAILURE_KINDS",
    "GOAL_REGION",
    "HOLD_DISTANCE",
    "JAWS_CLOSED",
    "LIFT_CLEAR",
    "LOG_HELD_STATES",
    "NEAR_RING",
    "SETTLE_S",
    "FailureCounts",
    "classify",
    "logged_failures",
    "stored_failures",
]

JAWS_CLOSED = 0.1  # [rad] gripper opening below which the jaws are closed (the trial loop's GRIPPER_CLOSING)
NEAR_RING = 0.02  # [m] TCP to the ring's tube: a closing there is a grasp attempt (the trial loop's NEAR_RING)
HOLD_DISTANCE = 0.006  # [m] TCP to the ring's tube while the closed jaws hold it
LIFT_CLEAR = 0.01  # [m] rise above the grasp height that counts as lifted clear
GOAL_REGION = 0.02  # [m] horizontal distance from the goal pin's axis: the goal region
SETTLE_S = 0.5  # [s] after a release the ring's resting place is read (the trial loop's PLACED_HOLD_S)
LOG_HELD_STATES = frozenset(state for state, skill in skill_of_state().items() if skill in ("follow_path", "place") and state != "placed")
FAILURE_KINDS = ("grasp_failure", "pickup_failure", "drop_en_route", "dropoff_failure")


@dataclass(frozen=True, kw_only=True)
class FailureCounts:
    """A trial's grasp attempts and failures by kind (paper 004), and when [s, from the first sample] they happened."""

    attempts: int = 0
    grasp_failure: int = 0
    pickup_failure: int = 0
    drop_en_route: int = 0
    dropoff_failure: int = 0
    times_s: tuple[tuple[str, float], ...] = ()  # (kind, t) of each failure

    @property
    def total(self) -> int:
        return sum(getattr(self, kind) for kind in FAILURE_KINDS)

    def __add__(self, other: FailureCounts) -> FailureCounts:
        summed = {f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)}
        return FailureCounts(**summed)


def classify(
    t_s: np.ndarray,
    gripper_angle: np.ndarray,
    attempt: np.ndarray,
    held: np.ndarray,
    height: np.ndarray,
    goal_distance: np.ndarray,
    on_goal: np.ndarray,
) -> FailureCounts:
    """The taxonomy over aligned samples of one step (one ring, one goal pin).

    t_s [s]; gripper_angle [rad]; attempt: a closing here is a grasp attempt; held: the ring is in the
    jaws; height [m]: of the ring (or the TCP) for the lift; goal_distance [m]: horizontal, of the ring
    (or the TCP) from the goal pin's axis; on_goal: the ring rests on the goal pin (read ``SETTLE_S``
    after a release in the goal region).
    """
    closed = np.asarray(gripper_angle) < JAWS_CLOSED
    n = closed.size
    counts = dict.fromkeys(("attempts", *FAILURE_KINDS), 0)
    times: list[tuple[str, float]] = []

    def fail(kind: str, i: int) -> None:
        counts[kind] += 1
        times.append((kind, float(t_s[i] - t_s[0])))

    i = 0
    while i < n:
        if not (closed[i] and (i == 0 or not closed[i - 1]) and attempt[i]):
            i += 1
            continue
        counts["attempts"] += 1
        j = i
        while j < n and closed[j] and not held[j]:
            j += 1
        if j == n or not closed[j]:  # the jaws opened (or the trial ended) with nothing in them
            fail("grasp_failure", min(j, n - 1))
            i = j
            continue
        grasp_height, lift = height[j], 0.0
        while j < n and held[j]:
            lift = max(lift, height[j] - grasp_height)
            j += 1
        if j == n:  # still held at the end of the trial
            break
        if lift < LIFT_CLEAR:
            fail("pickup_failure", j)
        elif goal_distance[j] > GOAL_REGION:
            fail("drop_en_route", j)
        else:
            settled = int(np.searchsorted(t_s, t_s[j] + SETTLE_S))
            if settled < n and not on_goal[settled]:  # data ending within SETTLE_S of the release: not known
                fail("dropoff_failure", j)
        while j < n and closed[j]:  # a new attempt begins with a new closing
            j += 1
        i = j
    return FailureCounts(**counts, times_s=tuple(times))


def _tube_distance(p_world_tcp: np.ndarray, ring_pose: np.ndarray, ring: Ring) -> np.ndarray:
    """Distance [m] of the TCP from the ring's tube centre line, per sample (ring_pose: position, quaternion wxyz)."""
    out = np.empty(len(p_world_tcp))
    for k, (p, pose) in enumerate(zip(p_world_tcp, ring_pose, strict=True)):
        p_ring_tcp = rotation_from_quat_wxyz(tuple(pose[3:7])).T @ (p - pose[:3])
        out[k] = math.hypot(math.hypot(p_ring_tcp[0], p_ring_tcp[1]) - ring.major_radius, p_ring_tcp[2])
    return out


def _on_pin(ring_pose: np.ndarray, ring: Ring, pins: Sequence[Pin], goal: str) -> np.ndarray:
    out = np.zeros(len(ring_pose), dtype=bool)
    T = np.eye(4)
    for k, pose in enumerate(ring_pose):
        T[:3, :3] = rotation_from_quat_wxyz(tuple(pose[3:7]))
        T[:3, 3] = pose[:3]
        out[k] = pin_through(T, ring, pins) == goal
    return out


def simulated_failures(
    scene: Scene, t_s: np.ndarray, p_world_tcp: np.ndarray, gripper_angle: np.ndarray, ring_pose: np.ndarray, ring: str, goal_pin: str
) -> FailureCounts:
    """:func:`classify` on one step of a simulated trial (its ring's recorded pose)."""
    ring_model = scene.ring(ring)
    tube = _tube_distance(p_world_tcp, ring_pose, ring_model)
    goal = np.asarray(scene.pin(goal_pin).base)
    on_goal = _on_pin(ring_pose, ring_model, scene.pins, goal_pin)
    return classify(
        t_s,
        gripper_angle,
        attempt=(tube < NEAR_RING) & ~on_goal,
        held=(np.asarray(gripper_angle) < JAWS_CLOSED) & (tube < HOLD_DISTANCE),
        height=ring_pose[:, 2],
        goal_distance=np.hypot(ring_pose[:, 0] - goal[0], ring_pose[:, 1] - goal[1]),
        on_goal=on_goal,
    )


def stored_failures(store: TrialStore, trial_id: int) -> FailureCounts:
    """The taxonomy of a complete stored trial, step by step (``task_step`` events split its series)."""
    record = store.trial(trial_id)
    scene = load_scene(record.scene)
    series = store.series(trial_id, ["t", "tcp_pose", "gripper_angle", "ring_pose"])
    t_s = series["t"]
    steps = [(0.0, scene.roles.steps[0].ring, scene.roles.steps[0].goal_pin)]
    steps += [(e.t_s, e.data["ring"], e.data["goal_pin"]) for e in store.events(trial_id) if e.kind == "task_step"]
    total = FailureCounts()
    for k, (start, ring, goal_pin) in enumerate(steps):
        end = steps[k + 1][0] if k + 1 < len(steps) else math.inf
        chosen = (t_s >= start) & (t_s < end)
        if chosen.sum() < 2:
            continue
        total += simulated_failures(
            scene, t_s[chosen], series["tcp_pose"][chosen, :3], series["gripper_angle"][chosen], series["ring_pose"][chosen], ring, goal_pin
        )
    return total


def logged_failures(trial: LoggedTrial, scene: Scene) -> FailureCounts:
    """The taxonomy of a human log (states, TCP and jaws paired by index); `scene` gives the goal pin (the logs' frame)."""
    times, states = trial.states()
    _, T_world_tcp = trial.tcp_poses()
    _, angle = trial.gripper_angles()
    n = min(len(states), len(T_world_tcp), angle.size)
    names = np.array(states[:n], dtype=object)
    p = T_world_tcp[:n, :3, 3]
    goal = np.asarray(scene.pin(scene.roles.steps[0].goal_pin).base)
    placed = names == "placed"
    closed = angle[:n] < JAWS_CLOSED
    return classify(
        times[:n],
        angle[:n],
        attempt=~np.maximum.accumulate(placed),  # no attempts once the ring is placed
        held=closed & np.isin(names, list(LOG_HELD_STATES)),
        height=p[:, 2],
        goal_distance=np.hypot(p[:, 0] - goal[0], p[:, 1] - goal[1]),
        on_goal=np.maximum.accumulate(placed[::-1])[::-1],  # the log reaches placed at or after this sample
    )
