"""The expert ghost: a stored expert trial's instrument at the time the trainee's trial has reached.

:func:`ghost_trial` picks the trial (:func:`~twinscope.app.station.progress.expert_trial`: the newest
stored scripted ``expert`` trial of the scene and benchmark). :class:`ExpertGhost` poses it: at the
trainee's trial time t [s] the expert's stored TCP pose (series ``tcp_pose``) of that time, turned into
the robot's joints by a :class:`Poser` (the station's replay, which follows the stored TCP by the
robot twin's IK); after the expert's end it stays where the expert finished. The page draws the
instrument's links at :data:`GHOST_OPACITY`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from twinscope.app.station.progress import expert_trial
from twinscope.app.trials.store import TrialStore

__all__ = ["GHOST_OPACITY", "ExpertGhost", "GhostPose", "Poser", "ghost_trial"]

GHOST_OPACITY = 0.35


class _Posed(Protocol):
    @property
    def q(self) -> np.ndarray: ...
    @property
    def T_world_tcp(self) -> np.ndarray: ...


class Poser(Protocol):
    """A stored trial posed at a time: its joints and stored TCP (the station's replay of it)."""

    trial_id: int
    duration: float  # [s]

    def frame(self, t: float) -> _Posed: ...


@dataclass(frozen=True)
class GhostPose:
    """The expert at a time: its trial time t [s], the robot's joints, the stored TCP pose (world)."""

    t: float
    q: np.ndarray
    T_world_tcp: np.ndarray


def ghost_trial(store_dir: Path, scene: str, benchmark: int, assist: bool) -> int | None:
    """The expert trial a trainee's trial of this scene, benchmark and assistance is shown with (None: none stored)."""
    with TrialStore.open(store_dir) as store:
        record = expert_trial(store, scene, benchmark, assist)
    return None if record is None else record.trial_id


class ExpertGhost:
    """A stored expert trial followed in the trainee's trial time."""

    def __init__(self, poser: Poser) -> None:
        self.poser = poser
        self.trial_id = poser.trial_id

    def pose_at(self, t: float) -> GhostPose:
        """The expert at the trainee's trial time t [s] (clamped to the expert's trial: before 0 its start, after its end its last pose)."""
        t_expert = min(max(float(t), 0.0), self.poser.duration)
        frame = self.poser.frame(t_expert)
        return GhostPose(t=t_expert, q=frame.q, T_world_tcp=frame.T_world_tcp)
