"""Estimate the benchmark scene from recorded human trials (``twinscope estimate-scene``).

:func:`estimate_scene` reads a folder of logged trials (``dlr-dataset`` layout) and a template scene
and returns a :class:`SceneEstimate`; :func:`scene_toml` writes it into the template's text, key by
key, keeping every other key and comment and marking each written value with ``# estimate-scene:``.

The logs hold the TCP pose, the gripper opening, the real SCOPE's state and, for benchmark two, the
closest point on the path spline, but not the ring or the pins. Per trial, the grasp and the release
are found from what the jaws and the TCP did (:mod:`twinscope.app.analysis.physical_events`, no
SCOPE state). From them:

- the ring's centre at the grasp: one major radius from the TCP along the jaws' closing axis
  (:func:`ring_center_at_grasp`), the TCP :data:`GRASP_HEIGHT` above the tube's centre;
- ``tcp_yaw``, the turn about the jaws' axis from the logged TCP frame to ours: the one that makes
  the goal-pin positions implied by the releases agree best (or the template's, ``fit_tcp_yaw=False``);
- the goal pin: the point within the ring's clearance of the most release positions
  (:func:`consensus_point`);
- the pad's top from the grasp heights, the ring's start and the start position as medians;
- benchmark two's path: a sine least-squares fitted to the TCP in ``transition_with_spline``
  states (:func:`fit_sine`), the fit to the logged spline points reported beside it.

Values the logs cannot give (the other pins, sizes, masses, the trocar and the robot base) are kept
from the template. The method's reasoning and what it found: docs/calibration.md#scene-estimate.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from twinscope.app.analysis.dlr_logs import LogFormatError, LoggedTrial, find_trial_folders, read_trial
from twinscope.app.analysis.physical_events import EventsError, TrialEvents, trial_events
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.scene import Scene, load_scene, rpy_to_matrix

__all__ = [
    "GRASP_HEIGHT",
    "TIP_BELOW_TCP",
    "SceneEstimate",
    "SceneEstimateError",
    "carried_ring_centers",
    "consensus_point",
    "estimate_scene",
    "release_center",
    "ring_center_at_grasp",
    "ring_start_xy",
    "scene_toml",
]

GRASP_HEIGHT = 0.0005  # [m] TCP above the tube's centre at a grasp (assets/robots/mirosurge.urdf, tcp_frame)
YAW_STEP = math.radians(1.0)  # [rad] resolution of the closing-axis search
TIP_BELOW_TCP = 0.001  # [m] the jaw tips beyond the TCP along the jaws (assets/robots/mirosurge.urdf)
PATH_POINT_MIN_Z = 0.1  # [m] the spline logs write (0.0675, 0.0115, 0) when no path is active


class SceneEstimateError(TwinscopeError):
    """The logs do not hold enough to estimate a scene."""


@dataclass(frozen=True, kw_only=True)
class PathSamples:
    """A benchmark-two trial's path samples [m]: the logged closest points on the spline, the TCP in transition_with_spline."""

    spline: np.ndarray  # (K, 3)
    tcp: np.ndarray  # (L, 3)


def path_samples(trial: LoggedTrial) -> PathSamples:
    """The path samples of a trial (empty for benchmark one or without the files); records paired by index."""
    empty = PathSamples(spline=np.empty((0, 3)), tcp=np.empty((0, 3)))
    if trial.benchmark != 2 or not trial.has("sct_data"):
        return empty
    spline = np.empty((0, 3))
    if trial.has("point_on_spline_data2"):
        points = trial.streams["point_on_spline_data2"].matrix(3)
        spline = points[points[:, 2] > PATH_POINT_MIN_Z]
    tcp = np.empty((0, 3))
    if trial.has("gripper_pos"):
        n = trial.paired_records("sct_data", "gripper_pos")
        _, states = trial.states()
        _, poses = trial.tcp_poses()
        tcp = poses[:n, :3, 3][np.asarray(states[:n], dtype=object) == "transition_with_spline"]
    return PathSamples(spline=spline, tcp=tcp)


def _closing_axis(R_world_logtcp: np.ndarray, tcp_yaw: float) -> np.ndarray:
    """Our TCP x axis (the jaws' closing axis) in world, for a logged orientation."""
    c, s = math.cos(tcp_yaw), math.sin(tcp_yaw)
    return R_world_logtcp[:, 0] * c + R_world_logtcp[:, 1] * s


def ring_center_at_grasp(T_grasp: np.ndarray, tcp_yaw: float, major_radius: float) -> np.ndarray:
    """xy [m] of the ring's centre: one major radius from the TCP along the closing axis on the pad."""
    axis = _closing_axis(T_grasp[:3, :3], tcp_yaw)[:2]
    norm = float(np.hypot(axis[0], axis[1]))
    if norm < 1e-6:
        raise SceneEstimateError("the jaws close vertically at the grasp: the ring's side is undefined")
    return T_grasp[:2, 3] + major_radius * axis / norm


def ring_start_xy(event: TrialEvents, tcp_yaw: float, major_radius: float, tube_radius: float) -> np.ndarray:
    """xy [m] of the ring's centre before the jaws reached it, from the last descent onto the tube.

    Where the open jaws' tips last came down through the tube's top before the grasp (the TCP
    ``tube_radius + TIP_BELOW_TCP - GRASP_HEIGHT`` above its height at the grasp), the tube lay
    between them; later small moves carry the tube along between the jaws (or slide along it), so
    the ring's start is taken there, one major radius along the closing axis. Without such a
    descent in the approach: at the grasp.
    """
    assert event.T_grasp is not None
    contact = event.T_grasp[2, 3] + tube_radius + TIP_BELOW_TCP - GRASP_HEIGHT
    z = event.approach[:, 2, 3]
    above = z > contact
    crossings = np.flatnonzero(above[:-1] & ~above[1:]) + 1
    T = event.approach[crossings[-1]] if crossings.size else event.T_grasp
    return ring_center_at_grasp(T, tcp_yaw, major_radius)


def carried_ring_centers(event: TrialEvents, tcp_yaw: float, major_radius: float) -> np.ndarray:
    """(K, 3) [m] the ring's centre carried rigidly in the jaws, every record from the grasp to the release.

    At the grasp the ring lies on the pad, its centre :data:`GRASP_HEIGHT` below the TCP and one
    major radius along the closing axis; in the TCP frame it stays where it was then.
    """
    assert event.i_grasp is not None and event.i_release is not None and event.T_grasp is not None
    T_grasp = event.T_grasp
    center = np.append(ring_center_at_grasp(T_grasp, tcp_yaw, major_radius), T_grasp[2, 3] - GRASP_HEIGHT)
    p_tcp_ring = T_grasp[:3, :3].T.dot(center - T_grasp[:3, 3])  # in the TCP frame at the grasp
    carry = event.poses[event.i_grasp : event.i_release + 1]
    return carry[:, :3, 3] + np.einsum("nij,j->ni", carry[:, :3, :3], p_tcp_ring)


def release_center(event: TrialEvents, tcp_yaw: float, major_radius: float) -> np.ndarray:
    """xy [m] of the ring's centre at the release, carried rigidly from the grasp: where the goal pin must have been."""
    return carried_ring_centers(event, tcp_yaw, major_radius)[-1, :2]


def consensus_point(points: np.ndarray, radius: float, step: float = 1e-4) -> tuple[np.ndarray, int]:
    """The xy point [m] within `radius` of the most points (grid of `step`), and how many.

    Ties go to the smallest summed distance to those points. For the goal pin: every placed ring
    went around it, so it lies within the ring's clearance (major - tube radius - pin radius) of
    each ring centre at its release, up to the errors of the rigid-carry model.
    """
    low, high = points.min(axis=0) - radius, points.max(axis=0) + radius
    xs = np.arange(low[0], high[0] + step, step)
    ys = np.arange(low[1], high[1] + step, step)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    d = np.hypot(gx[..., None] - points[:, 0], gy[..., None] - points[:, 1])
    inside = d <= radius
    count = inside.sum(axis=-1)
    cost = np.where(inside, d, 0.0).sum(axis=-1)
    best = np.flatnonzero((count == count.max()).ravel())
    i = best[int(np.argmin(cost.ravel()[best]))]
    return np.array([gx.ravel()[i], gy.ravel()[i]]), int(count.max())


def _spread(points: np.ndarray) -> float:
    """Median distance [m] of xy points from their median."""
    return float(np.median(np.linalg.norm(points - np.median(points, axis=0), axis=1)))


def _mean_rotation(rotations: Sequence[np.ndarray]) -> np.ndarray:
    """Chordal mean of rotations, each first turned by pi about its z if that brings it nearer the first.

    The jaws are symmetric, so R and R Rz(pi) are the same instrument pose.
    """
    flip = np.diag([-1.0, -1.0, 1.0])
    reference = rotations[0]
    total = np.zeros((3, 3))
    for R in rotations:
        total += R if np.trace(reference.T @ R) >= np.trace(reference.T @ R @ flip) else R @ flip
    u, _, vt = np.linalg.svd(total)
    return u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """Fixed-axis roll, pitch, yaw with R = Rz(yaw) Ry(pitch) Rx(roll) (the scene's convention)."""
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


@dataclass(frozen=True, kw_only=True)
class PathFit:
    x_start: float
    x_end: float
    y_center: float
    amplitude: float  # signed
    z: float
    rms_m: float
    samples: int
    source: str


def fit_sine(points: np.ndarray, source: str) -> PathFit:
    """Least-squares y = y_c + A sin(2 pi (x - x0) / L) through xy points; one period from x0 to x0 + L."""
    x, y = points[:, 0], points[:, 1]
    span = float(x.max() - x.min())
    if points.shape[0] < 20 or span < 0.02:
        raise SceneEstimateError(f"too few path samples to fit the sine ({points.shape[0]} over {span * 1e3:.0f} mm)")

    def residual(q: np.ndarray) -> np.ndarray:
        y_c, amplitude, x0, length = q
        return y_c + amplitude * np.sin(2.0 * math.pi * (x - x0) / length) - y

    best = None
    for sign in (1.0, -1.0):  # both mirror images as starting guesses; keep the better fit
        guess = np.array([float(np.median(y)), sign * 0.5 * float(np.ptp(y)), float(x.min()), span])
        fit = least_squares(residual, guess, x_scale=[0.01, 0.01, 0.01, 0.05])
        if best is None or fit.cost < best.cost:
            best = fit
    assert best is not None
    y_c, amplitude, x0, length = best.x
    if length < 0.0:
        x0, length, amplitude = x0 + length, -length, -amplitude
    return PathFit(
        x_start=float(x0), x_end=float(x0 + length), y_center=float(y_c), amplitude=float(amplitude),
        z=float(np.median(points[:, 2])), rms_m=float(np.sqrt(np.mean(best.fun**2))), samples=int(points.shape[0]),
        source=source,
    )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class SceneEstimate:
    """The estimated layout (world frame, SI units) and what it rests on."""

    root: str
    trials: tuple[str, ...]  # trials with a grasp found
    skipped: tuple[tuple[str, str], ...]  # (trial, reason)
    placed_trials: tuple[str, ...]  # trials that gave a release
    start_trials: int  # trials whose first pose went into the start pose
    tcp_yaw: float  # [rad] our TCP frame in the logged one, about the jaws' axis
    tcp_yaw_fitted: bool  # False: the template's
    pin_spread_m: float  # median distance of the per-trial implied pins from their median
    pin_spread_untuned_m: float  # the same with the logged frame taken as ours (tcp_yaw = 0 or pi)
    pad_top: float  # [m]
    ring_center: tuple[float, float, float]
    ring_centers: dict[str, tuple[float, float]]  # per trial
    goal_pin: tuple[float, float, float]  # base centre
    goal_pins: dict[str, tuple[float, float]]  # per trial: the ring's centre at the release
    goal_pin_inliers: int  # placed trials whose release lies within the clearance of the goal pin
    pin_clearance_m: float  # ring major - tube radius - pin radius
    start_position: tuple[float, float, float]
    start_rpy: tuple[float, float, float]
    start_gripper: float
    path: PathFit | None  # the TCP in transition_with_spline states (the path our fixture and trainee give the TCP); None: the template's
    path_other: PathFit | None  # the logged path spline's fit, for comparison
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict[str, Any]:
        path = self.path
        return {
            "root": self.root,
            "trials": list(self.trials),
            "skipped": [{"trial": t, "reason": r} for t, r in self.skipped],
            "placed_trials": list(self.placed_trials),
            "tcp_yaw_rad": self.tcp_yaw,
            "tcp_yaw_fitted": self.tcp_yaw_fitted,
            "pin_spread_mm": self.pin_spread_m * 1e3,
            "pin_spread_untuned_mm": self.pin_spread_untuned_m * 1e3,
            "pad_top": self.pad_top,
            "ring_center": list(self.ring_center),
            "ring_centers": {k: list(v) for k, v in self.ring_centers.items()},
            "goal_pin": list(self.goal_pin),
            "goal_pins": {k: list(v) for k, v in self.goal_pins.items()},
            "goal_pin_inliers": self.goal_pin_inliers,
            "pin_clearance_mm": self.pin_clearance_m * 1e3,
            "start": {"tcp_position": list(self.start_position), "tcp_rpy": list(self.start_rpy), "gripper_angle": self.start_gripper},
            "path": None if path is None else {**path.__dict__, "rms_mm": path.rms_m * 1e3},
            "path_spline": None if self.path_other is None else {**self.path_other.__dict__, "rms_mm": self.path_other.rms_m * 1e3},
            "notes": list(self.notes),
        }


def estimate_scene(
    root: Path, template: str | Path = "dlr", *, participants: Collection[str] | None = None, fit_tcp_yaw: bool = True
) -> SceneEstimate:
    """Estimate the layout from the trial folders under root; the template gives what the logs cannot.

    participants: only their trials (default: all); fit_tcp_yaw False keeps the template's ``[logs] tcp_yaw``.
    """
    scene = load_scene(template)
    ring = scene.ring(scene.roles.steps[0].ring)
    events: list[TrialEvents] = []
    paths: list[PathSamples] = []
    skipped: list[tuple[str, str]] = []
    seen: set[str] = set()
    for folder in find_trial_folders(Path(root)):
        try:
            trial = read_trial(folder)
            seen.add(trial.participant)
            if participants is not None and trial.participant not in participants:
                continue
            event = trial_events(trial)
            paths.append(path_samples(trial))
        except (EventsError, LogFormatError) as exc:
            skipped.append((folder.name, str(exc).removeprefix(f"{folder.name}: ")))
            continue
        if event.grasp_problem is not None:
            skipped.append((folder.name, event.grasp_problem))
        events.append(event)
    unknown = sorted(set(participants or ()) - seen)
    if unknown:
        raise SceneEstimateError(f"{root}: no trials of {', '.join(unknown)}; participants are: {', '.join(sorted(seen))}")
    grasped = [e for e in events if e.T_grasp is not None]
    placed = [e for e in grasped if e.T_release is not None]
    if len(placed) < 2:
        raise SceneEstimateError(f"{root}: {len(placed)} trial(s) with a grasp and a release; at least 2 are needed")

    def pin_spread(yaw: float) -> float:
        return _spread(np.array([release_center(e, yaw, ring.major_radius) for e in placed]))

    if fit_tcp_yaw:
        yaws = np.arange(0.0, 2.0 * math.pi, YAW_STEP)
        spreads = np.array([pin_spread(float(yaw)) for yaw in yaws])
        tcp_yaw = float(yaws[int(np.argmin(spreads))])
    else:
        tcp_yaw = scene.logs.tcp_yaw
    untuned = min(pin_spread(0.0), pin_spread(math.pi))

    grasp_z = np.array([e.T_grasp[2, 3] for e in grasped])  # type: ignore[index]
    pad_top = float(np.median(grasp_z)) - GRASP_HEIGHT - ring.tube_radius
    centers = {e.name: ring_start_xy(e, tcp_yaw, ring.major_radius, ring.tube_radius) for e in grasped}
    center_xy = np.median(np.array(list(centers.values())), axis=0)
    pins = {e.name: release_center(e, tcp_yaw, ring.major_radius) for e in placed}
    clearance = ring.major_radius - ring.tube_radius - scene.pin(scene.roles.steps[0].goal_pin).radius
    pin_xy, inliers = consensus_point(np.array(list(pins.values())), clearance)

    starts = np.array([e.T_start[:3, 3] for e in events])
    R_starts = [e.T_start[:3, :3] @ rpy_to_matrix((0.0, 0.0, tcp_yaw)) for e in events]
    start_rpy = _rpy(_mean_rotation(R_starts))

    points = np.concatenate([p.spline for p in paths] or [np.empty((0, 3))])
    tcp_points = np.concatenate([p.tcp for p in paths] or [np.empty((0, 3))])
    notes = []
    path_tcp = None
    if tcp_points.shape[0] >= 20:
        try:
            path_tcp = fit_sine(tcp_points, "TCP in transition_with_spline")
        except SceneEstimateError as exc:
            notes.append(f"TCP-based path fit failed: {exc}")
    path_spline = None
    if points.shape[0] >= 20:
        try:
            path_spline = fit_sine(points, "point_on_spline_data2")
        except SceneEstimateError as exc:
            notes.append(f"spline-based path fit failed: {exc}")
    path = path_tcp if path_tcp is not None else path_spline
    if path is None:
        notes.append("no path samples (transition_with_spline states or point_on_spline_data2.p): the template's path is kept")
    return SceneEstimate(
        root=str(root),
        trials=tuple(e.name for e in grasped),
        skipped=tuple(skipped),
        placed_trials=tuple(e.name for e in placed),
        start_trials=len(events),
        tcp_yaw=tcp_yaw,
        tcp_yaw_fitted=fit_tcp_yaw,
        pin_spread_m=pin_spread(tcp_yaw),
        pin_spread_untuned_m=untuned,
        pad_top=pad_top,
        ring_center=(float(center_xy[0]), float(center_xy[1]), pad_top + ring.tube_radius),
        ring_centers={k: (float(v[0]), float(v[1])) for k, v in centers.items()},
        goal_pin=(float(pin_xy[0]), float(pin_xy[1]), pad_top),
        goal_pin_inliers=inliers,
        pin_clearance_m=clearance,
        goal_pins={k: (float(v[0]), float(v[1])) for k, v in pins.items()},
        start_position=tuple(float(v) for v in np.median(starts, axis=0)),  # type: ignore[arg-type]
        start_rpy=start_rpy,
        start_gripper=float(np.median([e.gripper_start for e in events])),
        path=path,
        path_other=path_spline if path is not None and path is path_tcp else None,
        notes=tuple(notes),
    )


# ---------------------------------------------------------------------------------------- TOML output
def _number(value: float, digits: int = 4) -> str:
    text = f"{round(value, digits):.{digits}f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _vector(values: Sequence[float], digits: int = 4) -> str:
    return "[" + ", ".join(_number(v, digits) for v in values) + "]"


MARK = "# estimate-scene:"


def _section(lines: list[str], header: str, name: str | None) -> tuple[int, int]:
    """Line range (after the header, up to the next header) of a table, or of the [[array]] entry with that name."""
    starts = [i for i, line in enumerate(lines) if line.strip() == header]
    for start in starts:
        end = next((j for j in range(start + 1, len(lines)) if lines[j].lstrip().startswith("[")), len(lines))
        if name is None or any(re.match(rf'\s*name\s*=\s*"{re.escape(name)}"', lines[j]) for j in range(start + 1, end)):
            return start + 1, end
    raise SceneEstimateError(f"the template scene has no {header}" + (f" named {name!r}" if name else ""))


def _set(lines: list[str], header: str, key: str, value: str, note: str, name: str | None = None) -> None:
    """Replace `key = ...` in a table with value, a `# estimate-scene:` comment line above it."""
    start, end = _section(lines, header, name)
    pattern = re.compile(rf"^(\s*){re.escape(key)}\s*=")
    for i in range(start, end):
        match = pattern.match(lines[i])
        if match:
            lines[i] = f"{match.group(1)}{key} = {value}"
            if i > 0 and lines[i - 1].lstrip().startswith(MARK):
                lines[i - 1] = f"{MARK} {note}"
            else:
                lines.insert(i, f"{MARK} {note}")
            return
    raise SceneEstimateError(f"the template scene has no {key!r} in {header}" + (f" {name!r}" if name else ""))


def scene_toml(estimate: SceneEstimate, template: Scene, data_label: str) -> str:
    """The template scene's text with the estimated values (and a comment on each) written in."""
    template_text = template.source.read_text()
    lines = template_text.splitlines()
    pad_half = 0.5 * template.pad.size[2]
    ring = estimate.ring_center
    pin = estimate.goal_pin
    path = estimate.path
    n, n_placed = len(estimate.trials), len(estimate.placed_trials)
    per = f"from {data_label}"
    _set(
        lines,
        "[start]",
        "tcp_position",
        _vector(estimate.start_position),
        f"median first logged TCP position ({estimate.start_trials} trials {per})",
    )
    _set(lines, "[start]", "gripper_angle", _number(estimate.start_gripper, 3), "median first logged gripper opening")
    _set(lines, "[pad]", "center", _vector([*template.pad.center[:2], estimate.pad_top - pad_half]),
         f"top = median TCP height at the {n} grasps - {GRASP_HEIGHT * 1e3:.1f} mm - tube radius")  # fmt: skip
    _set(lines, "[[pins]]", "base", _vector([pin[0], pin[1], pin[2]]),
         f"within the ring's clearance ({estimate.pin_clearance_m * 1e3:.1f} mm) of the ring centre at the release in "
         f"{estimate.goal_pin_inliers} of {n_placed} placed trials ({per}); z on the pad top", name=template.roles.steps[0].goal_pin)  # fmt: skip
    for other in template.pins:
        if other.name != template.roles.steps[0].goal_pin:
            xy = other.base[:2]
            _set(
                lines,
                "[[pins]]",
                "base",
                _vector([xy[0], xy[1], pin[2]]),
                "x, y kept (not in the logs); z = the estimated pad top",
                name=other.name,
            )
    _set(lines, "[[rings]]", "center", _vector(ring),
         f"median ring centre at the {n} grasps ({per}); a replay puts each trial's ring at its own", name=template.roles.steps[0].ring)  # fmt: skip
    if path is not None:
        _set(
            lines,
            "[path]",
            "x_start",
            _number(path.x_start),
            f"sine fitted to {path.samples} samples of {path.source} (rms {path.rms_m * 1e3:.1f} mm)",
        )
        _set(lines, "[path]", "x_end", _number(path.x_end), "one period after x_start")
        _set(lines, "[path]", "z", _number(path.z), f"median height of the {path.source} samples")
        _set(lines, "[path]", "y_center", _number(path.y_center), "fitted")
        _set(lines, "[path]", "amplitude", _number(path.amplitude), "fitted; signed (negative: the sine first swings toward -y)")
    text = "\n".join(lines) + "\n"
    how = (
        f"the turn about the jaws' axis that makes the {n_placed} placed trials' implied goal pins agree\n{MARK} best"
        if estimate.tcp_yaw_fitted
        else f"kept from the template; with it the {n_placed} placed trials' implied goal pins agree"
    )
    logs = (
        "[logs]\n"
        f"{MARK} {how} (median spread {estimate.pin_spread_m * 1e3:.1f} mm; {estimate.pin_spread_untuned_m * 1e3:.1f} mm with the logged frame as ours)\n"
        f"tcp_yaw = {_number(estimate.tcp_yaw, 4)}\n"
    )
    if re.search(r"^\[logs\]\s*$", text, flags=re.MULTILINE):
        text = re.sub(r"^\[logs\]\s*\n(?:.*\n)*?(?=^\[|\Z)", logs, text, flags=re.MULTILINE)
    else:
        text += (
            "\n# How the frames of the recorded trials relate to this scene's (world is the logs' robot frame).\n"
            "# tcp_yaw [rad]: our TCP frame turned about the jaws' axis from the logged TCP frame, so that our\n"
            "# jaws close along x with the grasped ring's centre on the +x side.\n" + logs
        )
    return text


def describe(estimate: SceneEstimate, old: Scene) -> list[str]:
    """Lines comparing the estimate with a scene (for the command's report)."""
    path = estimate.path
    rows = [
        f"trials used {len(estimate.trials)} (placed {len(estimate.placed_trials)}), skipped {len(estimate.skipped)}",
        f"tcp_yaw {math.degrees(estimate.tcp_yaw):.0f} deg{'' if estimate.tcp_yaw_fitted else ' (the template)'}: implied goal pins agree within {estimate.pin_spread_m * 1e3:.1f} mm "
        f"(median; {estimate.pin_spread_untuned_m * 1e3:.1f} mm with the logged frame as ours)",
        f"pad top {estimate.pad_top:.4f} (was {old.pad.top_z:.4f})",
        f"ring centre {_vector(estimate.ring_center)} (was {_vector(old.ring(old.roles.steps[0].ring).center)})",
        f"goal pin {_vector(estimate.goal_pin)} (was {_vector(old.pin(old.roles.steps[0].goal_pin).base)}), within the clearance "
        f"{estimate.pin_clearance_m * 1e3:.1f} mm of {estimate.goal_pin_inliers} of {len(estimate.placed_trials)} release positions",
        f"start {_vector(estimate.start_position)} (was {_vector(old.start.tcp_position)}); logged mean start rpy {_vector(estimate.start_rpy, 3)} "
        f"(not written, kept {_vector(old.start.tcp_rpy, 3)})",
    ]
    if path is not None:
        was = old.path
        before = (
            f"was x {was.x_start}..{was.x_end} y {was.y_center} {was.amplitude:+} sin z {was.z}"
            if was is not None
            else "the template had none"
        )
        rows.append(
            f"path x {path.x_start:.4f}..{path.x_end:.4f} y {path.y_center:.4f} {path.amplitude:+.4f} sin z {path.z:.4f}, rms {path.rms_m * 1e3:.1f} mm "
            f"from {path.samples} {path.source} ({before})"
        )
    if estimate.path_other is not None:
        fit = estimate.path_other
        rows.append(
            f"  {fit.source} fit (not written): x {fit.x_start:.4f}..{fit.x_end:.4f} y {fit.y_center:.4f} {fit.amplitude:+.4f} sin "
            f"z {fit.z:.4f}, rms {fit.rms_m * 1e3:.1f} mm ({fit.samples} samples)"
        )
    rows += [f"note: {note}" for note in estimate.notes]
    rows += [f"skipped {name}: {reason}" for name, reason in estimate.skipped]
    return rows


def run_command(args: Any) -> int:
    """`twinscope estimate-scene`: estimate, then print or write the scene TOML."""
    import json
    import sys

    template = load_scene(args.template)
    participants = None if args.participants is None else {p.strip() for p in args.participants.split(",") if p.strip()}
    estimate = estimate_scene(Path(args.log_root), args.template, participants=participants, fit_tcp_yaw=not args.keep_tcp_yaw)
    label = f"{Path(args.log_root).resolve().name}: {', '.join(sorted({t.split('_')[0] for t in estimate.trials}))}"
    text = scene_toml(estimate, template, label)
    if args.out:
        Path(args.out).write_text(text)
    elif not args.json:
        sys.stdout.write(text)
    report = sys.stderr if not args.out and not args.json else sys.stdout
    if args.json:
        print(json.dumps({**estimate.as_dict(), "written": args.out}))
    else:
        for line in describe(estimate, template):
            print(line, file=report)
    return 0
