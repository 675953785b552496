"""Per-session estimates for a replay: where a logged trial's ring, pin and heights go in the twin's scene.

A session is one participant's trials on one layout of the pad (in the ``dlr-dataset`` layout: one
participant's folder). From the trial's physical events (:mod:`twinscope.app.analysis.physical_events`)
and those of the session's other trials, :func:`estimate_trial` gives a :class:`TrialEstimate`:

- the ring's start, from the trial's own grasp (:func:`~twinscope.app.analysis.scene_estimate.ring_start_xy`);
- its implied pin: the ring carried rigidly from the grasp to the release
  (:func:`~twinscope.app.analysis.scene_estimate.release_center`);
- the session's goal pin: the consensus of the *other* trials' implied pins
  (:func:`~twinscope.app.analysis.scene_estimate.consensus_point`), or the layout's pin when no other
  trial of the session has a release (said in :attr:`SessionPin.source`);
- the height correction (:class:`HeightCorrection`): the grasp at the scene's grasp height, and from
  the carry's landing on the motion raised as far as the rigidly carried ring (and the jaws' tips)
  must be to stay out of the pad, blended between the lift and the landing;
- sanity flags: the TCP at the close beyond the open jaws' reach of the ring's tube, the implied pin
  beyond the pin's clearance from the session's pin;
- the session's path-fixture curve (:func:`session_path`): the scene's moved onto the closest points
  the real path fixture logged in the session's *other* trials.

:meth:`TrialEstimate.offsets` is the map from the log into the twin: the session's pin onto the
twin's goal pin (a horizontal shift) and the trial's height correction. The closing axis
(``[logs] tcp_yaw``) is the scene's, never refitted per session. Evidence: docs/calibration.md#replay.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from twinscope.app.analysis.dlr_logs import LoggedTrial
from twinscope.app.analysis.physical_events import LIFT_MIN, TrialEvents
from twinscope.app.analysis.scene_estimate import (
    GRASP_HEIGHT,
    TIP_BELOW_TCP,
    carried_ring_centers,
    consensus_point,
    release_center,
    ring_start_xy,
)
from twinscope.fixtures import FixtureParameterError, pool_sessions
from twinscope.fixtures.paths import Curve
from twinscope.twin.scene import Scene

__all__ = [
    "JAWS_HALF_GAP",
    "HeightCorrection",
    "ScopeModel",
    "SessionPath",
    "SessionPin",
    "TrialEstimate",
    "curve_points",
    "estimate_trial",
    "fixture_axis",
    "force_axis",
    "height_correction",
    "scope_model",
    "session_path",
]

JAWS_HALF_GAP = 0.0022  # [m] half the gap of the fully open jaws at the TCP (mirosurge.urdf: 21 mm from the hinge, 0.105 rad a jaw)


@dataclass(frozen=True, kw_only=True)
class HeightCorrection:
    """Vertical shift [m] of a trial's motion: grasp_shift up to the lift, release_shift from the landing, linear between."""

    grasp_shift: float
    release_shift: float
    t_lift: float | None  # [s] from the first pose record; None: one shift for the whole trial
    t_landing: float | None

    def at(self, t: np.ndarray) -> np.ndarray:
        """The shift [m] at times t [s]."""
        if self.t_lift is None or self.t_landing is None:
            return np.full(np.shape(t), self.grasp_shift)
        return np.interp(t, [self.t_lift, self.t_landing], [self.grasp_shift, self.release_shift])

    def as_dict(self) -> dict[str, Any]:
        return {
            "grasp_shift_mm": self.grasp_shift * 1e3,
            "release_shift_mm": self.release_shift * 1e3,
            "lift_s": self.t_lift,
            "landing_s": self.t_landing,
        }


def height_correction(events: TrialEvents, scene: Scene, tcp_yaw: float) -> HeightCorrection:
    """The two-anchor height correction of a trial with a grasp (see the module docstring).

    The grasp anchor puts the TCP at the close at the scene's grasp height (the tube's centre on the
    pad plus :data:`~twinscope.app.analysis.scene_estimate.GRASP_HEIGHT`). The release anchor raises
    that by as much as the ring, carried rigidly from the grasp, would otherwise sink below lying on
    the pad, or the jaws' tips below the pad's top, from the landing (the first record after the lift
    with the ring within reach of the pin it is released at: major + tube + pin radius) to the release.
    """
    assert events.i_grasp is not None
    ring = scene.ring(scene.roles.steps[0].ring)
    lying = scene.pad.top_z + ring.tube_radius  # [m] a ring's centre lying on the pad
    z = events.poses[:, 2, 3]
    shift = lying + GRASP_HEIGHT - float(z[events.i_grasp])
    if events.i_release is None:
        return HeightCorrection(grasp_shift=shift, release_shift=shift, t_lift=None, t_landing=None)
    carry = np.arange(events.i_grasp, events.i_release + 1)
    centers = carried_ring_centers(events, tcp_yaw, ring.major_radius)
    lifted = carry[z[carry] >= z[events.i_grasp] + LIFT_MIN]
    reach = ring.major_radius + ring.tube_radius + scene.pin(scene.roles.steps[0].goal_pin).radius
    near = carry[np.linalg.norm(centers[:, :2] - centers[-1, :2], axis=1) <= reach]
    i_lift = int(lifted[0])
    after = near[near > i_lift]
    i_lift, i_landing = (i_lift, int(after[0])) if after.size else (events.i_grasp, int(near[0]))
    landing = slice(i_landing, events.i_release + 1)
    tips = z[landing] + TIP_BELOW_TCP * events.poses[landing, 2, 2]  # the TCP's z axis points along the jaws to their tips
    sink = max(
        0.0,
        lying - (float(centers[i_landing - events.i_grasp :, 2].min()) + shift),
        scene.pad.top_z - (float(tips.min()) + shift),
    )
    return HeightCorrection(
        grasp_shift=shift,
        release_shift=shift + sink,
        t_lift=float(events.t[i_lift]),
        t_landing=float(events.t[max(i_landing, i_lift + 1)]),
    )


@dataclass(frozen=True, kw_only=True)
class SessionPin:
    """The goal pin of a trial's session [m, xy in the log's world], and what it rests on."""

    xy: tuple[float, float]
    source: Literal["session", "scene"]  # the session's other releases, or the layout's pin (none in the session)
    trials: tuple[str, ...]  # the other trials whose implied pins it was found from
    inliers: int  # of them, within the pin's clearance of it

    def as_dict(self) -> dict[str, Any]:
        return {"xy": list(self.xy), "source": self.source, "trials": list(self.trials), "inliers": self.inliers}


@dataclass(frozen=True, kw_only=True)
class TrialEstimate:
    """What a replay takes from a trial's log and its session (positions [m] in the log's world)."""

    events: TrialEvents
    ring_xy: tuple[float, float]  # the ring's centre before the grasp
    implied_pin_xy: tuple[float, float] | None  # the ring's centre at the release (None without one)
    pin: SessionPin
    twin_pin_xy: tuple[float, float]  # the goal pin of the twin's scene, where the session's pin goes
    scene_ring_xy: tuple[float, float]  # the scene's ring start, for the reported offset
    model: ScopeModel  # where the real SCOPE measured the ring and the goal pin from
    height: HeightCorrection
    tube_distance: float  # [m] the TCP at the close from the centre line of the ring's tube at its start
    clearance: float  # [m] the pin's clearance in the ring: major - tube - pin radius
    flags: tuple[str, ...]

    @property
    def shift_xy(self) -> np.ndarray:
        """The horizontal shift [m] from the log into the twin: the session's pin onto the twin's."""
        return np.subtract(self.twin_pin_xy, self.pin.xy)

    def offsets(self, t: np.ndarray) -> np.ndarray:
        """(N, 3) shift [m] from the logged TCP position to the twin's at times t [s]."""
        out = np.empty((np.size(t), 3))
        out[:, :2] = self.shift_xy
        out[:, 2] = self.height.at(np.asarray(t, dtype=float))
        return out

    def model_dz(self, t: float) -> float:
        """The model's heights move into the twin with the log: the height correction at t [s]."""
        return float(self.height.at(np.array([t]))[0])

    def model_ring_lying(self) -> np.ndarray | None:
        """Where the real SCOPE's model had the ring before the grasp, in the twin (x, y [m]); None: no estimate."""
        return None if self.model.ring_xy is None else np.add(self.model.ring_xy, self.shift_xy)

    def model_pin(self) -> np.ndarray:
        """Where the real SCOPE's model had the goal pin, in the twin (x, y [m])."""
        return np.add(self.model.pin_xy, self.shift_xy)

    def as_dict(self) -> dict[str, Any]:
        def mm(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else (np.asarray(v) * 1e3).tolist()

        implied = None if self.implied_pin_xy is None else np.subtract(self.implied_pin_xy, self.pin.xy)
        return {
            "events": self.events.as_dict(),
            "ring_xy": list(self.ring_xy),
            "ring_offset_mm": mm(np.subtract(self.ring_xy, self.scene_ring_xy)),  # where it lay, from the scene's ring start
            "implied_pin_xy": None if self.implied_pin_xy is None else list(self.implied_pin_xy),
            "implied_pin_offset_mm": mm(implied),  # from the session's pin
            "session_pin": self.pin.as_dict(),
            "session_pin_offset_mm": mm(-self.shift_xy),  # from the twin's goal pin
            "shift_xy_mm": mm(self.shift_xy),
            "height": self.height.as_dict(),
            "scope_model": self.model.as_dict(),
            "tube_distance_mm": self.tube_distance * 1e3,
            "flags": list(self.flags),
        }


def _session_pin(
    name: str, session: Sequence[TrialEvents], fallback_xy: tuple[float, float], tcp_yaw: float, major: float, clearance: float
) -> SessionPin:
    others = [e for e in session if e.name != name and e.i_release is not None]
    if not others:
        return SessionPin(xy=fallback_xy, source="scene", trials=(), inliers=0)
    xy, inliers = consensus_point(np.array([release_center(e, tcp_yaw, major) for e in others]), clearance)
    return SessionPin(xy=(float(xy[0]), float(xy[1])), source="session", trials=tuple(e.name for e in others), inliers=inliers)


def estimate_trial(
    events: TrialEvents,
    session: Sequence[TrialEvents],
    scene: Scene,
    *,
    fallback_pin_xy: tuple[float, float] | None = None,
    fixture_axes: Mapping[str, tuple[np.ndarray | None, np.ndarray | None]] | None = None,
    model_pin_xy: tuple[float, float] | None = None,
) -> TrialEstimate:
    """The estimate of a trial with a grasp; session: the events of its session's trials (it may be among them).

    scene is the twin's (its ``[logs] tcp_yaw``, ring, pin and pad); fallback_pin_xy [m] is the pin
    when no other trial of the session has a release (default: the scene's goal pin); fixture_axes:
    per trial of the session, the axes its logged pick and place fixtures pulled toward
    (:func:`fixture_axis`; for :func:`scope_model`); model_pin_xy [m]: the goal pin the real SCOPE
    was configured with (default: the scene's).
    """
    assert events.i_grasp is not None and events.T_grasp is not None
    tcp_yaw = scene.logs.tcp_yaw
    ring = scene.ring(scene.roles.steps[0].ring)
    goal = scene.pin(scene.roles.steps[0].goal_pin)
    clearance = ring.major_radius - ring.tube_radius - goal.radius
    twin_pin = (float(goal.base[0]), float(goal.base[1]))
    pin = _session_pin(
        events.name, session, twin_pin if fallback_pin_xy is None else fallback_pin_xy, tcp_yaw, ring.major_radius, clearance
    )
    ring_xy = ring_start_xy(events, tcp_yaw, ring.major_radius, ring.tube_radius)
    implied = None if events.i_release is None else release_center(events, tcp_yaw, ring.major_radius)
    tube_distance = abs(float(np.linalg.norm(events.T_grasp[:2, 3] - ring_xy)) - ring.major_radius)
    flags = []
    reach = JAWS_HALF_GAP + ring.tube_radius
    if tube_distance > reach:
        flags.append(
            f"the TCP at the close is {tube_distance * 1e3:.1f} mm from the ring's tube (the open jaws reach {reach * 1e3:.1f} mm)"
        )
    if implied is not None:
        off = float(np.linalg.norm(implied - np.asarray(pin.xy)))
        if off > clearance:
            flags.append(f"the implied pin is {off * 1e3:.1f} mm from the session's pin (beyond the clearance {clearance * 1e3:.1f} mm)")
    if pin.source == "scene":
        flags.append("no other trial of the session has a release: the goal pin is the scene's")
    model = scope_model(events.name, fixture_axes or {}, twin_pin if model_pin_xy is None else model_pin_xy)
    if model.ring_xy is None:
        flags.append("no other trial of the session logged its pick fixture: SCOPE measures from the ring where the twin has it")
    if model.tcp_to_held_ring is None:
        flags.append("no other trial of the session logged its place fixture: SCOPE measures from the held ring where the twin has it")
    return TrialEstimate(
        events=events,
        ring_xy=(float(ring_xy[0]), float(ring_xy[1])),
        implied_pin_xy=None if implied is None else (float(implied[0]), float(implied[1])),
        pin=pin,
        twin_pin_xy=twin_pin,
        scene_ring_xy=(float(ring.center[0]), float(ring.center[1])),
        model=model,
        height=height_correction(events, scene, tcp_yaw),
        tube_distance=tube_distance,
        clearance=clearance,
        flags=tuple(flags),
    )


# ---------------------------------------------------------------------------------------- the path fixture's curve
MIN_CURVE_POINTS = 50  # logged closest points a session needs to place its curve


@dataclass(frozen=True, kw_only=True)
class SessionPath:
    """Where a session's path-fixture curve lay: the scene's moved by offset_xy [m] in world x, y."""

    offset_xy: tuple[float, float]
    source: Literal["session", "scene"]  # the session's other trials' logged closest points, or the scene's curve (none logged)
    trials: tuple[str, ...]  # the trials whose points placed it
    residual_rms: float | None  # [m] of the pooled points (the scene's curve sampled, and those) from the pooled curve

    def as_dict(self) -> dict[str, Any]:
        rms = None if self.residual_rms is None else self.residual_rms * 1e3
        return {"offset_mm": [v * 1e3 for v in self.offset_xy], "source": self.source, "trials": list(self.trials), "residual_rms_mm": rms}


def curve_points(trial: LoggedTrial, states: Collection[str]) -> np.ndarray:
    """(K, 3) [m]: the closest points the real path fixture logged on its curve, in the given logged states (records paired by index)."""
    if not trial.has("sct_data", "point_on_spline_data2"):
        return np.empty((0, 3))
    names = np.asarray(trial.states()[1], dtype=object)
    points = trial.streams["point_on_spline_data2"].matrix(3)
    n = min(len(names), len(points))  # a file cut short ends early
    keep = np.isin(names[:n], list(states)) & (points[:n, 2] > 0.1)  # z 0: the logger's value before start_state
    return points[:n][keep]


def session_path(name: str, session_points: Mapping[str, np.ndarray], curve: Curve) -> SessionPath:
    """The session's curve for trial `name`: `curve` (the scene's) moved onto the other trials' logged points (leave the trial out)."""
    others = {trial: p for trial, p in session_points.items() if trial != name and len(p) >= MIN_CURVE_POINTS}
    if not others:
        return SessionPath(offset_xy=(0.0, 0.0), source="scene", trials=(), residual_rms=None)
    dense = curve.points(np.linspace(0.0, 1.0, 4001))
    try:
        pooled = pool_sessions([dense, np.concatenate(list(others.values()))], z=float(dense[0, 2]))
    except FixtureParameterError:  # the points do not overlap the scene's curve enough to place it
        return SessionPath(offset_xy=(0.0, 0.0), source="scene", trials=(), residual_rms=None)
    (ax, ay), (bx, by) = pooled.offsets
    return SessionPath(offset_xy=(bx - ax, by - ay), source="session", trials=tuple(others), residual_rms=pooled.residual_rms)


# ---------------------------------------------------------------------------------------- the real SCOPE's model of the pad
@dataclass(frozen=True, kw_only=True)
class ScopeModel:
    """Where the real SCOPE measured the ring and the goal pin from [m, x y in the log's world].

    Its gates and attractive fixtures followed its own model of the pad, not where that day's ring
    and pin lay (docs/calibration.md#replay): the ring lying is where its pick fixture pulled (the
    same axis in every trial of a session, within 0.5 mm), the ring in the jaws a fixed offset from
    the TCP (its place fixture pulled toward one axis per session, whatever the grasp), the goal
    pin the configured one.
    """

    ring_xy: tuple[float, float] | None  # the ring lying; None: no other trial of the session logged its pick fixture
    tcp_to_held_ring: tuple[float, float] | None  # the ring in the jaws from the TCP; None: no place fixture logged
    trials: tuple[str, ...]  # the other trials they were found from
    pin_xy: tuple[float, float]

    def as_dict(self) -> dict[str, Any]:
        def listed(v: tuple[float, float] | None) -> list[float] | None:
            return None if v is None else list(v)

        return {
            "ring_xy": listed(self.ring_xy),
            "tcp_to_held_ring_mm": None if self.tcp_to_held_ring is None else [v * 1e3 for v in self.tcp_to_held_ring],
            "trials": list(self.trials),
            "pin_xy": list(self.pin_xy),
        }


def scope_model(name: str, axes: Mapping[str, tuple[np.ndarray | None, np.ndarray | None]], pin_xy: tuple[float, float]) -> ScopeModel:
    """Trial `name`'s :class:`ScopeModel` from the *other* trials' fixture axes (per trial: pick's, place's) and the configured pin.

    The ring lying is the median pick axis; the place fixture stands where the TCP puts the
    model's held ring on the pin, so the median place axis minus the pin is the TCP's offset from
    that ring.
    """
    others = {trial: pair for trial, pair in axes.items() if trial != name}
    pick = [a for a, _ in others.values() if a is not None]
    place = [b for _, b in others.values() if b is not None]
    ring = held = None
    if pick:
        x, y = np.median(np.array(pick), axis=0)
        ring = (float(x), float(y))
    if place:
        x, y = np.median(np.array(place), axis=0)
        held = (float(pin_xy[0] - x), float(pin_xy[1] - y))
    used = tuple(t for t, (a, b) in others.items() if a is not None or b is not None)
    return ScopeModel(ring_xy=ring, tcp_to_held_ring=held, trials=used, pin_xy=(float(pin_xy[0]), float(pin_xy[1])))


MIN_AXIS_SAMPLES = 20  # logged samples an attractive fixture's axis is found from
AXIS_FORCE_MIN = 0.5  # [N] below this a logged force's direction is not used


def force_axis(p_xy: np.ndarray, f_xy: np.ndarray) -> np.ndarray | None:
    """The vertical axis a horizontal force field pulls toward: the point nearest, in least squares, to
    the lines through the positions p_xy (N, 2) [m] along their forces f_xy (N, 2) [N]; None from too few samples."""
    strong = np.linalg.norm(f_xy, axis=1) > AXIS_FORCE_MIN
    if strong.sum() < MIN_AXIS_SAMPLES:
        return None
    u = f_xy[strong] / np.linalg.norm(f_xy[strong], axis=1, keepdims=True)
    across = np.eye(2)[None] - u[:, :, None] * u[:, None, :]  # the projection across each line
    A = across.sum(axis=0)
    if np.linalg.cond(A) > 1e6:  # the lines are all parallel
        return None
    return np.linalg.solve(A, np.einsum("nij,nj->i", across, p_xy[strong]))


def fixture_axis(trial: LoggedTrial, states: Collection[str]) -> np.ndarray | None:
    """The axis [m, x y] the trial's logged attractive fixture (``fixture_forces_info1``) pulled toward in the given logged states."""
    if not trial.has("fixture_forces_info1", "gripper_pos", "sct_data"):
        return None
    _, poses = trial.tcp_poses()
    names = np.asarray(trial.states()[1], dtype=object)
    wrench = trial.wrenches("fixture_forces_info1")[1]
    n = min(len(poses), len(names), len(wrench))
    inside = np.isin(names[:n], list(states))
    return force_axis(poses[:n, :2, 3][inside], wrench[:n, :2][inside])
