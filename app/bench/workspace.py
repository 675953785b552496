"""Workspace benchmark: does the arm reach every pose of the task volume through the trocar, with margin.

Grids the task volume of `workspace.toml` beside this module (the logged TCP box plus 10 mm; the
jaws up to 40 degrees from straight down in any direction, any roll: as the two jaws are symmetric
about the TCP's z axis, a roll r and r + 180 degrees give the same jaws, swapped, so the grid rolls
through a half turn, [-90, 90) degrees about the start pose's heading) and tracks each pose from the
scene's start pose at 1 kHz (:func:`twinscope.twin.workspace.reach`). ``reachable_fraction`` counts
the poses followed without a limited tick, reached within 0.1 mm / 0.2 deg with the shaft through
the trocar (0.05 mm) and every joint at least 0.1 rad from its limits all the way; the other figures
are the worst over the grid, and the pose where the joint margin is smallest.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from twinscope.twin.config import check_ranges, parameter, read_file
from twinscope.twin.scene import Scene, load_scene
from twinscope.twin.workspace import ReachSettings, TaskVolume, reach, task_poses

VOLUME_FILE = Path(__file__).with_name("workspace.toml")


@dataclass(frozen=True, kw_only=True)
class WorkspaceFile:
    """`workspace.toml`: the task volume, and the margin around a logged box given with --logs."""

    logs_margin: float = parameter("m", 0.0)
    volume: TaskVolume

    def __post_init__(self) -> None:
        check_ranges(self)


def workspace_file(path: Path = VOLUME_FILE) -> WorkspaceFile:
    return read_file(WorkspaceFile, path, kind="task volume")


def task_volume(logs: Path | None = None, path: Path = VOLUME_FILE) -> TaskVolume:
    """The shipped task volume, or its grid over the TCP box of the logs at `logs` plus the file's margin."""
    shipped = workspace_file(path)
    if logs is None:
        return shipped.volume
    from twinscope.app.bench.trials import human_tcp_volume

    low, high, _ = human_tcp_volume(logs)
    margin = shipped.logs_margin
    return replace(shipped.volume, low=tuple((low - margin).tolist()), high=tuple((high + margin).tolist()))


def evaluate(scene: Scene, volume: TaskVolume, settings: ReachSettings | None = None, workers: int = 1) -> dict[str, Any]:
    """The figures of the volume's grid for the scene; the poses are shared out to `workers` processes."""
    settings = settings or ReachSettings()
    poses = task_poses(volume, _heading(scene))
    if workers > 1:
        # Every pose is tracked from the start pose on its own, so the share-out changes no figure.
        with ProcessPoolExecutor(max_workers=workers) as pool:
            shares = list(pool.map(reach, [scene] * workers, [poses[k::workers] for k in range(workers)], [settings] * workers))
        results = [shares[k % workers][k // workers] for k in range(len(poses))]
    else:
        results = reach(scene, poses, settings)
    worst = min(range(len(results)), key=lambda k: results[k].min_joint_margin)
    pose = poses[worst]
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, -pose[2, 2]))))
    return {
        "reachable_fraction": sum(r.reachable for r in results) / len(results),
        "min_joint_margin_rad": results[worst].min_joint_margin,
        "min_manipulability": min(r.manipulability for r in results),
        "rcm_error_max_mm": max(r.rcm_error for r in results) * 1e3,
        "tcp_error_max_mm": max(r.tcp_error for r in results) * 1e3,
        "orientation_error_max_deg": math.degrees(max(r.orientation_error for r in results)),
        "limited_ticks": sum(r.limited_ticks for r in results),
        "poses": len(results),
        "grid": {"positions": volume.position_steps**3, "orientations": len(results) // volume.position_steps**3},
        "required_joint_margin_rad": settings.min_joint_margin,
        "worst_pose": {
            "tcp_position_m": np.round(pose[:3, 3], 5).tolist(),
            "jaw_axis": np.round(pose[:3, 2], 4).tolist(),
            "tilt_deg": round(tilt, 2),
            "limiting_joint": results[worst].limiting_joint,
        },
        "unreachable": sum(not r.reachable for r in results),
    }


def _heading(scene: Scene) -> np.ndarray:
    """Roll 0 of the grid: the start pose's heading with the jaws straight down."""
    x = scene.start.T_world_tcp[:3, 0].copy()
    x[2] = 0.0
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def run(logs: Path | None = None, workers: int | None = None) -> dict[str, Any]:
    return evaluate(load_scene("dlr"), task_volume(logs), workers=workers or os.cpu_count() or 1)
