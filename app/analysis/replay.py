"""Replay recorded human trials through the digital twin and SCOPE, and compare with the log.

:func:`replay_trial` replays one logged trial folder (``dlr-dataset`` layout, read by
:mod:`twinscope.app.analysis.dlr_logs`), :func:`replay_all` every trial folder under a root (with
``leave_one_participant_out``, each participant against a scene estimated from the others only);
``twinscope replay`` is the command. A logged trial holds, per cycle of the real system's logger,
the TCP pose, the gripper opening, the real SCOPE's state and the fixture wrenches. The replay

1. pairs the streams' records by index, on the pose stream's clock (a trial whose files are cut
   short or hold different numbers of records is reported and skipped);
2. finds the grasp and the release from what the jaws and the TCP did
   (:mod:`twinscope.app.analysis.physical_events`) and, from them and the session's other trials,
   where the ring lay, where the session's goal pin stood and how the heights differ
   (:mod:`twinscope.app.analysis.session_estimate`); a trial without a grasp is reported and skipped;
3. resamples pose and gripper to the 1 kHz tick (positions: monotone cubic, orientations: slerp,
   gripper: linear), moved into the twin's scene (the session's pin onto the scene's, the trial's
   two-anchor height correction), and drives the twin with them through
   :class:`~twinscope.app.trials.trial.TrialLoop` (no device, no operator): the RDT tracks the
   logged TCP pose (turned into our TCP frame by the scene's ``[logs] tcp_yaw``) through the trocar,
   the ODT simulates the ring from where this trial's lay, SCOPE runs the benchmark's SCT sequence
   with the ring and the goal pin where the real SCOPE's model had them (:class:`ConfiguredLayout`)
   and the fixtures are computed as in any trial;
4. stores the result as a trial of a ``human_log`` session (not synthetic) when a store is given;
5. compares with the log: the state and skill sequences (collapsed, aligned with
   :class:`difflib.SequenceMatcher`, plus their edit distance), the first entry of the key states,
   whether the ring ended on the goal pin, the per-skill correlation of the fixture force we compute
   with the logged one (where the log gives the path fixture's file, our path fixture's force on the
   session's curve: :func:`path_fixture_force`), and how closely the RDT followed the logged pose; the estimates with their
   flags are reported beside (``estimate``).

Criteria of :func:`replay_all`: the skills in the logged order; the grasp (``ring_grasped``),
``goal_state`` and ``placed`` entries within :data:`TIMING_TOLERANCE_S` of the logged ones; the ring
on the goal pin at the end (over trials whose log ends in ``placed``). A second timing figure
compares the ODT's grasp, the jaws holding the ring, with the log's close of the jaws
(``grasp_physical``). Why the pairing, the per-trial ring, the per-session pin, the heights and the
early ``ring_grasped``: docs/calibration.md#replay.
"""

from __future__ import annotations

import difflib
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation, Slerp

from twinscope.app import stops
from twinscope.app.analysis.dlr_logs import LogFormatError, LoggedTrial, find_trial_folders, read_trial
from twinscope.app.analysis.paper_metrics import SKILLS, skill_of_state
from twinscope.app.analysis.physical_events import EventsError, TrialEvents, trial_events
from twinscope.app.analysis.scene_estimate import SceneEstimateError, estimate_scene
from twinscope.app.analysis.session_estimate import (
    SessionPath,
    TrialEstimate,
    curve_points,
    estimate_trial,
    fixture_axis,
    session_path,
)
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import SERIES_COLUMNS, StopCheck, TrialLoop, TrialSpec, begin_stored_trial, skill_metrics
from twinscope.fixtures import PathParams, PathTracker, path_force
from twinscope.scope.parametrize import FixtureFactory, fixture_curve
from twinscope.scope.sct import Benchmark, FixtureSpec, load_benchmark
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.odt import OdtEventKind
from twinscope.twin.scene import load_scene

__all__ = [
    "KEY_STATES",
    "REQUIRED_STREAMS",
    "TIMED_STATES",
    "TIMING_TOLERANCE_S",
    "LoggedMotion",
    "ReplayError",
    "ResampledCommand",
    "UnreplayableTrialError",
    "logged_motion",
    "replay_all",
    "replay_trial",
]

REQUIRED_STREAMS = ("sct_data", "gripper_pos", "gripper_angle")  # without them there is nothing to replay
KEY_STATES = ("valid_grasp_position", "ring_grasped", "goal_state", "placed")  # first entries, both runs
TIMED_STATES = ("ring_grasped", "goal_state", "placed")  # grasp, goal_state, placed: the timing criterion
# ``grasp_physical``: the ODT's first hold on the ring against the log's close of the jaws.
TIMING_TOLERANCE_S = 1.0  # [s]
MIN_CORRELATION_SAMPLES = 20
TICK_S = 0.001  # [s] the twin's tick (IkSettings.dt)
REPLAY_SEED = 0  # the trial loop's ring placement draw; fixed so that a replay is repeatable


class ReplayError(TwinscopeError):
    """A replay was asked for with input that cannot be replayed."""


class UnreplayableTrialError(ReplayError):
    """A logged trial lacks a file the replay needs, or its files are cut short."""

    def __init__(self, folder: Path, reason: str) -> None:
        self.folder = folder
        self.reason = reason
        super().__init__(f"{folder.name}: cannot replay, {reason}")


# ---------------------------------------------------------------------------------------- the log
@dataclass(frozen=True, kw_only=True)
class LoggedMotion:
    """A logged trial on one clock: times [s] from its first pose sample, the motion and the states."""

    trial: LoggedTrial
    t: np.ndarray  # (N,) [s], strictly increasing
    positions: np.ndarray  # (N, 3) TCP position, world [m]
    rotations: np.ndarray  # (N, 3, 3) TCP orientation, world
    gripper: np.ndarray  # (N,) opening [rad]
    state_t: np.ndarray  # (M,) [s] times of the state samples
    states: tuple[str, ...]  # (M,) the real SCOPE's state ('' before its first)
    forces: dict[str, tuple[np.ndarray, np.ndarray]]  # fixture file -> (times [s], (K, 6) wrench [N, N m])

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


def replay_problems(trial: LoggedTrial) -> list[str]:
    """Why a trial cannot be replayed (empty when it can): missing, truncated or unpairable files."""
    problems = []
    missing = [name for name in REQUIRED_STREAMS if not trial.has(name)]
    if missing:
        problems.append("missing " + ", ".join(f"{name}.p" for name in missing))
    cut = [name for name in trial.truncated]
    if cut:
        problems.append("truncated " + ", ".join(f"{name}.p" for name in cut))
    if not problems:
        try:
            trial.paired_records(*trial.streams)
        except LogFormatError as exc:
            problems.append(str(exc).removeprefix(f"{trial.folder.name}: "))
    return problems


def logged_motion(trial: LoggedTrial) -> LoggedMotion:
    """The trial's streams on the pose clock (records paired by index); UnreplayableTrialError when it cannot be replayed."""
    problems = replay_problems(trial)
    if problems:
        raise UnreplayableTrialError(trial.folder, "; ".join(problems))
    t_pose, poses = trial.tcp_poses()
    n = t_pose.size
    if n < 2:
        raise UnreplayableTrialError(trial.folder, f"gripper_pos.p holds {n} record(s)")
    t0 = float(t_pose[0])
    _, angle = trial.gripper_angles()
    _, states = trial.states()
    forces = {}
    for name in ("fixture_forces_info1", "fixture_forces_info2", "calculated_spline_forces_for_gripper_pos"):
        if trial.has(name):
            forces[name] = (t_pose - t0, trial.wrenches(name)[1])
    # Keep strictly increasing pose times (a few records repeat a time stamp).
    keep = np.concatenate([[True], np.diff(t_pose) > 0.0])
    return LoggedMotion(
        trial=trial,
        t=t_pose[keep] - t0,
        positions=poses[keep, :3, 3],
        rotations=poses[keep, :3, :3],
        gripper=angle[keep],
        state_t=t_pose - t0,
        states=tuple(states),
        forces=forces,
    )


class ResampledCommand:
    """The logged motion at the tick rate, as the trial loop's TCP source (``command(t)``)."""

    def __init__(
        self,
        motion: LoggedMotion,
        dt: float,
        R_logtcp_tcp: np.ndarray | None = None,
        *,
        offset: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        """Positions monotone cubic (PCHIP), orientations slerp, gripper linear; dt [s].

        R_logtcp_tcp turns the logged TCP frame into ours (the scene's [logs] tcp_yaw); offset maps
        times (N,) [s] to the (N, 3) shift [m] of the logged positions into the twin's scene
        (:meth:`~twinscope.app.analysis.session_estimate.TrialEstimate.offsets`).
        """
        self.dt = dt
        n = math.floor(motion.duration_s / dt) + 1
        self.t = np.arange(n) * dt
        self.positions = PchipInterpolator(motion.t, motion.positions, axis=0)(self.t)
        if offset is not None:
            self.positions += offset(self.t)
        logged = motion.rotations if R_logtcp_tcp is None else motion.rotations @ R_logtcp_tcp
        rotations = Rotation.from_matrix(logged)  # orthonormalises the logged matrices
        self.rotations = Slerp(motion.t, rotations)(self.t).as_matrix()
        self.gripper = np.interp(self.t, motion.t, motion.gripper)
        poses = np.zeros((n, 4, 4))
        poses[:, :3, :3] = self.rotations
        poses[:, :3, 3] = self.positions
        poses[:, 3, 3] = 1.0
        self._poses = poses

    def index(self, t: float) -> int:
        return min(max(round(t / self.dt), 0), self.t.size - 1)

    def command(self, t: float) -> tuple[np.ndarray, float]:
        """TCP pose (4x4, world) and gripper opening [rad] at time t [s] (held after the log's end)."""
        i = self.index(t)
        return self._poses[i].copy(), float(self.gripper[i])


# ---------------------------------------------------------------------------------------- comparison
def collapse(items: Sequence[str]) -> list[str]:
    """Consecutive repeats merged: a b b a -> a b a."""
    out: list[str] = []
    for item in items:
        if not out or out[-1] != item:
            out.append(item)
    return out


def entries(times: Sequence[float], states: Sequence[str]) -> list[tuple[str, float]]:
    """(state, entry time) of every visit, skipping the empty name before the first state."""
    out: list[tuple[str, float]] = []
    previous = None
    for t, state in zip(times, states, strict=True):
        if state != previous:
            if state:
                out.append((state, float(t)))
            previous = state
    return out


def edit_distance(a: Sequence[str], b: Sequence[str]) -> int:
    """Levenshtein distance (insertions, deletions, substitutions) between two sequences."""
    row = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        diagonal, row[0] = row[0], i
        for j, y in enumerate(b, 1):
            diagonal, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, diagonal + (x != y))
    return row[-1]


def alignment(logged: Sequence[str], ours: Sequence[str]) -> dict[str, Any]:
    """Logged vs replayed sequence: equal?, edit distance, similarity ratio and difflib's opcodes."""
    matcher = difflib.SequenceMatcher(None, list(logged), list(ours), autojunk=False)
    return {
        "logged": list(logged),
        "replayed": list(ours),
        "equal": list(logged) == list(ours),
        "edit_distance": edit_distance(logged, ours),
        "ratio": matcher.ratio(),
        "opcodes": [[tag, list(logged[i1:i2]), list(ours[j1:j2])] for tag, i1, i2, j1, j2 in matcher.get_opcodes()],
    }


def skills_of(states: Sequence[str]) -> list[str]:
    skill = skill_of_state()
    return collapse([skill[s] for s in states if s in skill])


def first_entries(visits: Sequence[tuple[str, float]]) -> dict[str, float | None]:
    out: dict[str, float | None] = dict.fromkeys(KEY_STATES)
    for state, t in visits:
        if state in out and out[state] is None:
            out[state] = t
    return out


def _pearson(a: np.ndarray, b: np.ndarray) -> float | None:
    if a.size < MIN_CORRELATION_SAMPLES or a.std() < 1e-12 or b.std() < 1e-12:
        return None
    return float(np.corrcoef(a, b)[0, 1])


@dataclass(frozen=True, kw_only=True)
class LoggedForce:
    """The logged fixture force as the published evaluation takes it, per logged sample."""

    t: np.ndarray  # [s]
    norm: np.ndarray  # |f| [N]
    path: np.ndarray  # bool: the sample is the path fixture's file
    files: str


def logged_force(motion: LoggedMotion) -> LoggedForce | None:
    """The logged fixture force: ``fixture_forces_info1`` everywhere, except in benchmark two where
    states naming ``transition`` or ``grasped`` use the path fixture's file (``calculated_...`` for
    unassisted trials when present); None without ``fixture_forces_info1``.
    """
    forces = motion.forces
    if "fixture_forces_info1" not in forces:
        return None
    t1, w1 = forces["fixture_forces_info1"]
    norm = np.linalg.norm(w1[:, :3], axis=1)
    uses_path = np.zeros(norm.size, dtype=bool)
    used = "fixture_forces_info1"
    trial = motion.trial
    if trial.benchmark == 2:
        path_file = "fixture_forces_info2"
        if trial.folder_key.startswith("without") and "calculated_spline_forces_for_gripper_pos" in forces:
            path_file = "calculated_spline_forces_for_gripper_pos"
        if path_file in forces:
            path_norm = np.linalg.norm(forces[path_file][1][:, :3], axis=1)  # paired by index with info1
            state_now = _states_at(motion, t1)
            uses_path = np.array([("transition" in s or "grasped" in s) for s in state_now])
            norm = np.where(uses_path, path_norm, norm)
            used += " + " + path_file
    return LoggedForce(t=t1, norm=norm, path=uses_path, files=used)


def _states_at(motion: LoggedMotion, t: np.ndarray) -> list[str]:
    """The logged state at each time (the last state sample at or before it)."""
    index = np.clip(np.searchsorted(motion.state_t, t, side="right") - 1, 0, len(motion.states) - 1)
    return [motion.states[i] for i in index]


def force_correlation(
    motion: LoggedMotion, t_ours: np.ndarray, force_ours: np.ndarray, path_force_ours: np.ndarray | None = None
) -> dict[str, Any]:
    """Per skill (of the logged state): Pearson r of our |f| and the logged |f| at the logged samples.

    force_ours: the fixtures SCOPE had on (|f| [N] at times t_ours [s]); path_force_ours: our path
    fixture's, compared where the log gives the path fixture's file (:func:`path_fixture_force`).
    """
    logged = logged_force(motion)
    if logged is None:
        return {"files": None, "note": "no fixture_forces_info1.p: nothing to compare", "overall": None,
                **{skill: None for skill in SKILLS}}  # fmt: skip
    inside = (logged.t >= t_ours[0]) & (logged.t <= t_ours[-1])
    t_log, f_log, on_path = logged.t[inside], logged.norm[inside], logged.path[inside]
    files = logged.files
    ours = np.interp(t_log, t_ours, force_ours)
    if path_force_ours is not None:
        ours = np.where(on_path, np.interp(t_log, t_ours, path_force_ours), ours)
    skill = skill_of_state()
    labels = np.array([skill.get(s, "") for s in _states_at(motion, t_log)])
    out: dict[str, Any] = {"files": files, "overall": _pearson(ours, f_log)}
    for name in SKILLS:
        mask = labels == name
        out[name] = _pearson(ours[mask], f_log[mask])
        out[f"{name}_samples"] = int(mask.sum())
        out[f"{name}_mean_N"] = {"logged": float(f_log[mask].mean()) if mask.any() else None,
                                 "replayed": float(ours[mask].mean()) if mask.any() else None}  # fmt: skip
    return out


def _matrices_from_wxyz(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) unit quaternions w x y z."""
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def tracking_errors(command: ResampledCommand, t: np.ndarray, tcp_pose: np.ndarray) -> dict[str, float]:
    """How far the reached TCP (series rows) is from the logged command: position [mm], orientation [deg]."""
    index = np.clip(np.round(t / command.dt).astype(int), 0, command.t.size - 1)
    position = np.linalg.norm(tcp_pose[:, :3] - command.positions[index], axis=1) * 1e3
    R_reached = _matrices_from_wxyz(tcp_pose[:, 3:7])
    cosine = 0.5 * (np.einsum("nij,nij->n", R_reached, command.rotations[index]) - 1.0)
    orientation = np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))
    return {
        "position_error_max_mm": float(position.max()),
        "position_error_median_mm": float(np.median(position)),
        "position_error_p95_mm": float(np.percentile(position, 95)),
        "orientation_error_max_deg": float(orientation.max()),
        "orientation_error_median_deg": float(np.median(orientation)),
        "orientation_error_p95_deg": float(np.percentile(orientation, 95)),
    }


# ---------------------------------------------------------------------------------------- one replay
class _MemoryRecorder:
    """What TrialLoop.run needs of a trial handle, kept in memory (a replay without a store)."""

    def __init__(self) -> None:
        from twinscope.app.trials.store import SeriesRecorder

        self.series = SeriesRecorder(SERIES_COLUMNS)
        self.events: list[tuple[float, str, dict[str, Any]]] = []

    def event(self, t_s: float, kind: str, data: dict[str, Any] | None = None) -> None:
        self.events.append((t_s, kind, dict(data or {})))


def _run(loop: TrialLoop, recorder: Any, end_ticks: int, stop: StopCheck | None = None) -> dict[str, Any]:
    """Run the loop over the whole log: past a 'placed' outcome too (the log goes on after it); aborted when `stop` gives a reason."""
    wall = time.perf_counter()
    summary = loop.run(recorder, stop=stop)
    while loop.outcome not in ("invalid", "aborted") and loop.ticks < end_ticks:
        if stop is not None and stop() is not None:
            break  # a placed trial whose log went on: it stays placed, its series up to the stop
        loop.tick()
    if loop.ticks > summary["ticks"]:
        summary = loop.summary()
    summary["wall_time_s"] = time.perf_counter() - wall
    return summary


def session_events(folder: Path, participant: str) -> list[TrialEvents]:
    """The physical events of the participant's trials in the folder's parent (its session); unusable ones left out."""
    out = []
    for trial in _session_trials(folder, participant):
        try:
            out.append(trial_events(trial))
        except EventsError:
            continue
    return out


def path_fixture_spec(benchmark: Benchmark) -> FixtureSpec | None:
    """The benchmark's path fixture (the first SCT's that has one), None without one."""
    return next((spec for sct in benchmark.sequence for spec in sct.fixtures.values() if spec.kind == "path"), None)


def curve_states(benchmark: Benchmark) -> tuple[str, ...]:
    """The states in which the real path fixture's logged closest point lies on its curve: those of the
    SCT with the path fixture and of the SCTs after it (before, the point is 2 mm off it: docs/calibration.md#fixtures)."""
    first = next(
        (i for i, sct in enumerate(benchmark.sequence) if any(f.kind == "path" for f in sct.fixtures.values())), len(benchmark.sequence)
    )
    return tuple(dict.fromkeys(state for sct in benchmark.sequence[first:] for state in sct.states))


PICK_AXIS_STATES = ("close_to_ring", "x_y_perfectly_over_ring", "valid_grasp_position")  # the logs' pick states with its fixture on
PLACE_AXIS_STATES = ("start_place", "close_to_pin_place", "over_pin", "valid_release_position", "placed")  # and place's


def _session_trials(folder: Path, participant: str) -> list[LoggedTrial]:
    """The participant's readable trials in the folder's parent (its session)."""
    out = []
    for other in find_trial_folders(folder.parent):
        if other.parent != folder.parent:
            continue
        try:
            trial = read_trial(other)
        except LogFormatError:
            continue
        if trial.participant == participant:
            out.append(trial)
    return out


def session_curve_points(folder: Path, participant: str, states: Sequence[str]) -> dict[str, np.ndarray]:
    """Per trial of the participant's session, the closest points the real path fixture logged on its curve."""
    return {trial.folder.name: curve_points(trial, states) for trial in _session_trials(folder, participant)}


def trial_fixture_axes(trial: LoggedTrial) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The axes [m, x y] the trial's logged pick and place fixtures pulled toward (None where it has none)."""
    return fixture_axis(trial, PICK_AXIS_STATES), fixture_axis(trial, PLACE_AXIS_STATES)


def session_fixture_axes(folder: Path, participant: str) -> dict[str, tuple[np.ndarray | None, np.ndarray | None]]:
    """Per trial of the participant's session, :func:`trial_fixture_axes`."""
    return {trial.folder.name: trial_fixture_axes(trial) for trial in _session_trials(folder, participant)}


def path_fixture_force(params: PathParams, t: np.ndarray, tcp_pose: np.ndarray, offsets: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """|f| [N] of a path fixture on the twin's TCP (series rows: t [s], tcp_pose position and quaternion
    w x y z), taken back into the log's world by minus offsets(t), whether or not SCOPE had it on."""
    p = tcp_pose[:, :3] - offsets(t)
    R = _matrices_from_wxyz(tcp_pose[:, 3:7])
    v = np.gradient(p, t, axis=0) if len(t) > 1 else np.zeros_like(p)
    tracker = PathTracker(params)
    out = np.empty(len(t))
    T = np.eye(4)
    for i in range(len(t)):
        s = tracker.update(p[i])
        T[:3, :3], T[:3, 3] = R[i], p[i]
        out[i] = np.linalg.norm(path_force(T, v[i], s, params))
    return out


class ConfiguredLayout:
    """The real SCOPE's model of the pad in the twin (an :class:`~twinscope.twin.digital_twin.ObjectModel`).

    The real SCOPE measured its gates and placed its fixtures from its own model of the pad, not
    from where that day's ring and pin lay (:class:`~twinscope.app.analysis.session_estimate.ScopeModel`,
    docs/calibration.md#replay). The context reports the goal pin where that model had it, the ring
    where it had it lying until the jaws first hold it, then at the model's offset from the TCP
    while held, and where it was let go after; the physics simulates them where the session's
    estimate has them.
    """

    def __init__(self, estimate: TrialEstimate, ring: str, goal_pin: str) -> None:
        self.estimate, self.ring, self.goal_pin = estimate, ring, goal_pin
        self._lying = estimate.model_ring_lying()
        self._pin = estimate.model_pin()
        held = estimate.model.tcp_to_held_ring
        self._held = None if held is None else np.asarray(held)
        self._let_go: np.ndarray | None = None  # where the model's ring was when the jaws last let it go
        self._was_held = False

    def position(self, name: str, time_s: float, p_world: np.ndarray, held: bool, p_world_tcp: np.ndarray) -> np.ndarray | None:
        if name == self.goal_pin:
            return np.array([*self._pin, p_world[2] + self.estimate.model_dz(time_s)])
        if name != self.ring:
            return None
        z = p_world[2] + self.estimate.model_dz(time_s)
        if held:
            self._was_held = True
            if self._held is None:
                self._let_go = None
                return None
            self._let_go = np.array(
                [*(p_world_tcp[:2] + self._held), p_world_tcp[2]]
            )  # at the TCP's height, as the place fixture's height says
            return self._let_go
        if self._was_held:
            return self._let_go
        return None if self._lying is None else np.array([*self._lying, z])


@dataclass(frozen=True, kw_only=True)
class Prepared:
    """A replay ready to run: the log, its estimate, the resampled command and the trial loop (ring placed)."""

    motion: LoggedMotion
    estimate: TrialEstimate
    command: ResampledCommand
    loop: TrialLoop
    path: SessionPath | None  # where the session's path-fixture curve lay (None: the benchmark has no path fixture)
    path_params: PathParams | None  # the benchmark's path fixture on that curve


def prepare(
    folder: Path,
    scene: str = "dlr",
    *,
    session: Sequence[TrialEvents] | None = None,
    fallback_pin_xy: tuple[float, float] | None = None,
    model_pin_xy: tuple[float, float] | None = None,
    session_curves: dict[str, np.ndarray] | None = None,
    session_axes: dict[str, tuple[np.ndarray | None, np.ndarray | None]] | None = None,
) -> Prepared:
    """A logged trial set up for its replay in the scene (:class:`UnreplayableTrialError` when it cannot be).

    session: the physical events of the trial's session (default: its participant's trials in the
    folder's parent); fallback_pin_xy [m]: the goal pin when no other trial of the session has a
    release (default: the scene's); model_pin_xy [m]: the goal pin as the real SCOPE was configured
    (default: the scene's); session_curves and session_axes: per trial of the session, the closest
    points its path fixture logged and the axes its pick and place fixtures pulled toward (default: read from
    the session's folder). The ring starts where this trial's grasp says it lay, and the motion is
    moved into the scene by :meth:`~twinscope.app.analysis.session_estimate.TrialEstimate.offsets`;
    SCOPE's context sees the ring (until it is grasped) and the goal pin where the real SCOPE's
    model had them (:class:`ConfiguredLayout`).
    """
    folder = Path(folder)
    trial = read_trial(folder)
    motion = logged_motion(trial)
    try:
        events = trial_events(trial)
    except EventsError as exc:
        raise UnreplayableTrialError(folder, str(exc).removeprefix(f"{folder.name}: ")) from None
    if events.grasp_problem is not None:
        raise UnreplayableTrialError(folder, f"no grasp: {events.grasp_problem}")
    layout = load_scene(scene)
    estimate = estimate_trial(
        events,
        session_events(folder, trial.participant) if session is None else session,
        layout,
        fallback_pin_xy=fallback_pin_xy,
        fixture_axes=session_fixture_axes(folder, trial.participant) if session_axes is None else session_axes,
        model_pin_xy=model_pin_xy,
    )
    command = ResampledCommand(motion, TICK_S, layout.logs.T_logtcp_tcp[:3, :3], offset=estimate.offsets)
    spec = TrialSpec(
        benchmark=trial.benchmark, assist=trial.assist, trainee=trial.participant, seed=REPLAY_SEED,
        operator="replay", scene=scene, time_limit_s=motion.duration_s,
    )  # fmt: skip
    loop = TrialLoop(spec, tcp_source=command)
    if abs(loop.dt - TICK_S) > 1e-12:
        raise ReplayError(f"the twin ticks every {loop.dt} s; the replay resamples to {TICK_S} s")
    # TrialLoop places the ring at the scene's start with a seeded jitter; a replay puts it where this trial's was.
    T_ring = np.eye(4)
    T_ring[:2, 3] = np.add(estimate.ring_xy, estimate.shift_xy)
    T_ring[2, 3] = layout.ring(layout.roles.steps[0].ring).center[2]
    loop.twin.reset(*command.command(0.0), T_world_rings={loop.ring: T_ring}, model=ConfiguredLayout(estimate, loop.ring, loop.goal_pin))
    loop.ring_starts = {loop.ring: T_ring}
    path_spec = path_fixture_spec(loop.benchmark)
    path = path_params = None
    if path_spec is not None:
        curve = fixture_curve(layout)
        if session_curves is None:
            session_curves = session_curve_points(folder, trial.participant, curve_states(loop.benchmark))
        path = session_path(folder.name, session_curves, curve)
        path_params = FixtureFactory(layout).path(path_spec, fixture_curve(layout, path.offset_xy))
    return Prepared(motion=motion, estimate=estimate, command=command, loop=loop, path=path, path_params=path_params)


def replay_trial(
    folder: Path,
    *,
    scene: str = "dlr",
    store: TrialStore | None = None,
    session_id: int | None = None,
    subjects: dict[str, int] | None = None,
    session: Sequence[TrialEvents] | None = None,
    fallback_pin_xy: tuple[float, float] | None = None,
    model_pin_xy: tuple[float, float] | None = None,
    session_curves: dict[str, np.ndarray] | None = None,
    session_axes: dict[str, tuple[np.ndarray | None, np.ndarray | None]] | None = None,
    stop: StopCheck | None = None,
) -> dict[str, Any]:
    """Replay one logged trial folder; the comparison (a JSON-ready dict). Stores it when a store is given.

    session_id and subjects (participant -> subject id) let several replays share one store session;
    session, fallback_pin_xy, model_pin_xy, session_curves and session_axes are :func:`prepare`'s.
    `stop` (:func:`twinscope.app.stops.reason`) is asked between ticks: a reason ends the replay aborted, stored so.
    """
    prepared = prepare(
        Path(folder),
        scene,
        session=session,
        fallback_pin_xy=fallback_pin_xy,
        model_pin_xy=model_pin_xy,
        session_curves=session_curves,
        session_axes=session_axes,
    )
    trial, loop = prepared.motion.trial, prepared.loop
    end_ticks = prepared.command.t.size - 1
    if store is None:
        recorder: Any = _MemoryRecorder()
        summary = _run(loop, recorder, end_ticks, stop)
        return compare(prepared, summary, recorder.series)
    if session_id is None:
        session_id = store.create_session(f"twinscope replay {trial.folder.name}", "human_log")
    subjects = {} if subjects is None else subjects
    if trial.participant not in subjects:
        subjects[trial.participant] = store.add_subject(
            session_id, trial.participant, trial.group, {"log_root": str(trial.folder.parent.parent)}
        )
    with (
        stops.polled(),
        begin_stored_trial(
            store, session_id, subjects[trial.participant], loop.spec, trial_index=trial.trial_index, synthetic=False
        ) as handle,
    ):
        summary = _run(loop, handle, end_ticks, stop)
        comparison = compare(prepared, summary, handle.series)
        metrics = skill_metrics(summary)
        metrics.update({f"replay.{key}": value for key, value in comparison["tracking"].items()})
        handle.finish(summary["outcome"], {**summary, "replay": _stored_comparison(comparison)}, metrics)
    comparison["trial_id"] = handle.trial_id
    return comparison


def _stored_comparison(comparison: dict[str, Any]) -> dict[str, Any]:
    return plain({key: value for key, value in comparison.items() if key != "summary"})


def compare(prepared: Prepared, summary: dict[str, Any], series: Any) -> dict[str, Any]:
    """The comparison of one replay with its log (see the module docstring)."""
    motion, command, loop, estimate = prepared.motion, prepared.command, prepared.loop, prepared.estimate
    trial = motion.trial
    logged_visits = entries(motion.state_t.tolist(), motion.states)
    our_visits = [(state, float(t)) for state, t in summary["states"]]
    logged_states = [s for s, _ in logged_visits]
    our_states = [s for s, _ in our_visits]
    skills = alignment(skills_of(logged_states), skills_of(our_states))
    logged_first, our_first = first_entries(logged_visits), first_entries(our_visits)
    transitions = {}
    for state in KEY_STATES:
        a, b = logged_first[state], our_first[state]
        transitions[state] = {"logged_s": a, "replayed_s": b, "delta_s": None if a is None or b is None else b - a}
    # The jaws closing on the ring: the log's grasp (physical_events) vs the ODT's hold.
    t_close = estimate.events.t_grasp
    holds = [e.time for e in loop.twin.events if e.kind is OdtEventKind.GRASP]
    ours_grasp = holds[0] if holds else None
    transitions["grasp_physical"] = {
        "logged_s": t_close, "replayed_s": ours_grasp,
        "delta_s": None if t_close is None or ours_grasp is None else ours_grasp - t_close,
    }  # fmt: skip

    def within(states: Sequence[str]) -> bool:
        deltas = [transitions[s]["delta_s"] for s in states if transitions[s]["logged_s"] is not None]
        return bool(deltas) and all(delta is not None and abs(delta) <= TIMING_TOLERANCE_S for delta in deltas)

    timing_ok = within(TIMED_STATES)
    timing_physical_ok = within(("grasp_physical", "goal_state", "placed"))
    twin = loop.twin
    on_pin = twin.semantic("ring_on_pin", loop.ring) if twin.valid else None
    grasped = bool(twin.semantic("ring_grasped", loop.ring)) if twin.valid else None
    T_ring = twin.objects.pose(loop.ring) if twin.valid else np.full((4, 4), np.nan)
    pin = np.asarray(loop.scene.pin(loop.goal_pin).base)
    t_series = np.asarray(series.array("t"), dtype=float)
    computed = np.asarray(series.array("computed_wrench"), dtype=float)
    tcp_pose = np.asarray(series.array("tcp_pose"), dtype=float)
    tracking = tracking_errors(command, t_series, tcp_pose)
    path_force = None
    if prepared.path_params is not None:
        path_force = path_fixture_force(prepared.path_params, t_series, tcp_pose, estimate.offsets)
    tracking["rcm_error_max_mm"] = summary["rcm_error_max_mm"]
    ends_placed = bool(logged_states) and logged_states[-1] == "placed"
    return {
        "trial": trial.folder.name,
        "participant": trial.participant,
        "group": trial.group,
        "benchmark": trial.benchmark,
        "assist": trial.assist,
        "trial_index": trial.trial_index,
        "duration_s": motion.duration_s,
        "replayed_s": summary["duration_s"],  # the log's duration, or less when the replay was stopped
        "ring_start": {"position": loop.ring_starts[loop.ring][:3, 3].tolist()},  # in the twin: estimate.ring_xy moved by shift_xy
        "z_offset_mm": estimate.height.grasp_shift * 1e3,
        "estimate": {**estimate.as_dict(), "session_path": None if prepared.path is None else prepared.path.as_dict()},
        "outcome": summary["outcome"],
        "invalid_reason": summary["invalid_reason"],
        "skills": skills,
        "states": alignment(logged_states, our_states),
        "logged_visits": [[s, t] for s, t in logged_visits],
        "replayed_visits": [[s, t] for s, t in our_visits],
        "transitions": transitions,
        "log_ends_placed": ends_placed,
        "ring_on_goal_pin": on_pin == loop.goal_pin and grasped is False,
        "ring_final": {
            "on_pin": on_pin,
            "grasped": grasped,
            "position": T_ring[:3, 3].tolist(),
            "xy_from_goal_pin_mm": float(np.hypot(*(T_ring[:2, 3] - pin[:2])) * 1e3),
        },
        "criteria": {
            "skill_order": skills["equal"],
            "transition_timing": timing_ok,
            "transition_timing_physical_grasp": timing_physical_ok,
            "ring_on_pin": (on_pin == loop.goal_pin and grasped is False) if ends_placed else None,
        },
        "force_correlation": force_correlation(motion, t_series, np.linalg.norm(computed[:, :3], axis=1), path_force),
        "tracking": tracking,
        "failures": summary["failures"],
        "wall_time_s": summary["wall_time_s"],
        "summary": summary,
    }


# ---------------------------------------------------------------------------------------- many
def _fraction(values: Sequence[bool]) -> float | None:
    return None if not values else float(sum(values)) / len(values)


def _figures(per_trial: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The criteria's fractions over replayed trials (None without any)."""
    return {
        "trials": len(per_trial),
        "skill_order_fraction": _fraction([r["criteria"]["skill_order"] for r in per_trial]),
        "transition_timing_fraction": _fraction([r["criteria"]["transition_timing"] for r in per_trial]),
        "transition_timing_fraction_physical_grasp": _fraction([r["criteria"]["transition_timing_physical_grasp"] for r in per_trial]),
        "ring_on_pin_fraction": _fraction([r["criteria"]["ring_on_pin"] for r in per_trial if r["criteria"]["ring_on_pin"] is not None]),
        "placed_logs": sum(1 for r in per_trial if r["log_ends_placed"]),
    }


@dataclass(frozen=True, kw_only=True)
class _Fold:
    """What the trials of one participant are replayed with: the fallback goal pin and where it came from."""

    pin_xy: tuple[float, float] | None  # [m]; None: no estimate (then a session without releases cannot be replayed)
    model_pin_xy: tuple[float, float] | None  # the goal pin the real SCOPE was configured with; None: the scene's
    scene: dict[str, Any]  # the estimate from the other participants (leave one participant out), or the shipped scene


def _folds(root: Path, participants: Sequence[str], scene: str, leave_one_out: bool) -> dict[str, _Fold]:
    layout = load_scene(scene)
    x, y, _ = layout.pin(layout.roles.steps[0].goal_pin).base
    shipped = _Fold(pin_xy=(x, y), model_pin_xy=None, scene={"source": f"scene {scene}"})
    if not leave_one_out:
        return dict.fromkeys(participants, shipped)
    folds = {}
    for participant in participants:
        others = [p for p in participants if p != participant]
        try:
            fold = estimate_scene(root, scene, participants=others, fit_tcp_yaw=False)
        except SceneEstimateError as exc:
            folds[participant] = _Fold(
                pin_xy=None, model_pin_xy=None, scene={"source": f"estimated from {', '.join(others) or 'nobody'}", "error": str(exc)}
            )
            continue
        folds[participant] = _Fold(
            pin_xy=fold.goal_pin[:2],
            model_pin_xy=fold.goal_pin[:2],
            scene={
                "source": f"estimated from {', '.join(others)} (template {scene}, its tcp_yaw kept)",
                "trials": list(fold.trials), "placed_trials": list(fold.placed_trials),
                "skipped": [{"trial": t, "reason": r} for t, r in fold.skipped],
                "goal_pin": list(fold.goal_pin), "pad_top": fold.pad_top, "ring_center": list(fold.ring_center),
            },
        )  # fmt: skip
    return folds


def replay_all(
    root: Path,
    *,
    scene: str = "dlr",
    store: TrialStore | None = None,
    progress: Callable[[str], None] | None = None,
    leave_one_participant_out: bool = False,
    stop: StopCheck | None = None,
) -> dict[str, Any]:
    """Replay every trial folder under root, each with its session's estimates; skipped ones are listed with the reason.

    leave_one_participant_out: each participant's trials get the goal pin, where a session has no
    other release, from the scene estimated from the other participants' logs only
    (:func:`~twinscope.app.analysis.scene_estimate.estimate_scene`, this scene as the template);
    the figures are pooled over the participants and given per participant too.
    """
    root = Path(root)
    trials: list[LoggedTrial] = []
    skipped: list[dict[str, str]] = []

    def skip(name: str, reason: str) -> None:
        skipped.append({"trial": name, "reason": reason})
        if progress:
            progress(f"{name}: skipped ({reason})")

    for folder in find_trial_folders(root):
        try:
            trials.append(read_trial(folder))
        except LogFormatError as exc:
            skip(folder.name, str(exc))
    participants = sorted({t.participant for t in trials})
    sessions: dict[tuple[Path, str], list[TrialEvents]] = {}  # (folder, participant): one layout of the pad
    curves: dict[tuple[Path, str], dict[str, np.ndarray]] = {}  # the same sessions' logged path-fixture points per trial
    axes: dict[tuple[Path, str], dict[str, tuple[np.ndarray | None, np.ndarray | None]]] = {}  # and their fixtures' axes
    states = {n: curve_states(load_benchmark(n)) for n in sorted({t.benchmark for t in trials})}
    for trial in trials:
        session = sessions.setdefault((trial.folder.parent, trial.participant), [])
        curves.setdefault((trial.folder.parent, trial.participant), {})[trial.folder.name] = curve_points(trial, states[trial.benchmark])
        axes.setdefault((trial.folder.parent, trial.participant), {})[trial.folder.name] = trial_fixture_axes(trial)
        try:
            session.append(trial_events(trial))
        except EventsError:
            continue  # said below if it is to be replayed; it only gives its session nothing
    folds = _folds(root, participants, scene, leave_one_participant_out)
    per_trial: list[dict[str, Any]] = []
    session_id = None
    subjects: dict[str, int] = {}
    for trial in trials:
        if stop is not None and stop() is not None:
            break
        folder, fold = trial.folder, folds[trial.participant]
        problems = replay_problems(trial)
        if problems:
            skip(folder.name, "; ".join(problems))
            continue
        if store is not None and session_id is None:
            label = " --leave-one-participant-out" if leave_one_participant_out else ""
            session_id = store.create_session(f"twinscope replay --all {root.name}{label}", "human_log")
        session = sessions[(folder.parent, trial.participant)]
        has_release = any(e.name != folder.name and e.i_release is not None for e in session)
        if fold.pin_xy is None and not has_release:
            skip(
                folder.name, f"no other trial of the session has a release, and no scene from the other participants: {fold.scene['error']}"
            )
            continue
        try:
            result = replay_trial(
                folder,
                scene=scene,
                store=store,
                session_id=session_id,
                subjects=subjects,
                session=session,
                fallback_pin_xy=fold.pin_xy,
                model_pin_xy=fold.model_pin_xy,
                session_curves=curves[(folder.parent, trial.participant)],
                session_axes=axes[(folder.parent, trial.participant)],
                stop=stop,
            )
        except UnreplayableTrialError as exc:
            skip(folder.name, exc.reason)
            continue
        result.pop("summary", None)
        per_trial.append(result)
        if stop is not None and stop() is not None:
            break
        if progress:
            progress(table_row(result))
            for flag in result["estimate"]["flags"]:
                progress(f"  {flag}")
    out: dict[str, Any] = {
        "root": str(root),
        "scene": scene,
        "leave_one_participant_out": leave_one_participant_out,
        **_figures(per_trial),
        "skipped_trials": skipped,
        "tracking": _pooled_tracking(per_trial),
        "force_correlation_median": {skill: _median([r["force_correlation"][skill] for r in per_trial]) for skill in (*SKILLS, "overall")},
        "force_ratio_median": {skill: _median([_force_ratio(r["force_correlation"], skill) for r in per_trial]) for skill in SKILLS},
        "per_trial": per_trial,
    }
    if leave_one_participant_out:
        out["per_participant"] = {
            p: {**_figures([r for r in per_trial if r["participant"] == p]), "scene": folds[p].scene} for p in participants
        }
    return out


def _force_ratio(correlation: dict[str, Any], skill: str) -> float | None:
    """Our mean |f| over the logged one in a skill's samples (None without a logged force)."""
    means = correlation.get(f"{skill}_mean_N")
    if not means or means["logged"] is None or means["logged"] <= 0.0:
        return None
    return means["replayed"] / means["logged"]


def _median(values: Sequence[float | None]) -> float | None:
    present = [v for v in values if v is not None]
    return float(np.median(present)) if present else None


def _pooled_tracking(per_trial: Sequence[dict[str, Any]]) -> dict[str, float | None]:
    if not per_trial:
        return {}
    keys = per_trial[0]["tracking"].keys()
    return {key: (max if "max" in key else _median)([r["tracking"][key] for r in per_trial]) for key in keys}


TABLE_HEADER = (
    f"{'trial':<22} {'skills':<6} {'timing':<6} {'on pin':<6} {'grasp dt':>8} {'jaws dt':>8} {'goal dt':>8} "
    f"{'placed dt':>9} {'pos err mm':>10} {'rot err deg':>11}"
)


def _delta(result: dict[str, Any], state: str) -> str:
    delta = result["transitions"][state]["delta_s"]
    return "-" if delta is None else f"{delta:+.2f}"


def table_row(result: dict[str, Any]) -> str:
    """One line of the summary table: criteria, transition offsets [s] (ours - logged), worst tracking errors."""
    criteria = result["criteria"]
    pin = "-" if criteria["ring_on_pin"] is None else ("yes" if criteria["ring_on_pin"] else "no")
    tracking = result["tracking"]
    return (
        f"{result['trial']:<22} {'yes' if criteria['skill_order'] else 'no':<6} {'yes' if criteria['transition_timing'] else 'no':<6} "
        f"{pin:<6} {_delta(result, 'ring_grasped'):>8} {_delta(result, 'grasp_physical'):>8} {_delta(result, 'goal_state'):>8} "
        f"{_delta(result, 'placed'):>9} {tracking['position_error_max_mm']:>10.2g} {tracking['orientation_error_max_deg']:>11.2g}"
    )


# ---------------------------------------------------------------------------------------- command line
def plain(value: Any) -> Any:
    """JSON-ready copy: numpy scalars and arrays as Python numbers and lists, NaN and inf as None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _print_one(result: dict[str, Any]) -> None:
    print(TABLE_HEADER)
    print(table_row(result))
    print(f"  skills  logged {' > '.join(result['skills']['logged'])}; replayed {' > '.join(result['skills']['replayed'])}")
    print(f"  states  edit distance {result['states']['edit_distance']}, similarity {result['states']['ratio']:.2f}")
    for state, times in result["transitions"].items():
        shown = ", ".join(f"{k} {'-' if v is None else f'{v:.2f}'}" for k, v in times.items())
        print(f"  {state:<22} {shown}")
    ring = result["ring_final"]
    print(
        f"  ring    on pin {ring['on_pin']}, {ring['xy_from_goal_pin_mm']:.1f} mm from the goal pin's axis; "
        f"it lay ({', '.join(f'{v:+.1f}' for v in result['estimate']['ring_offset_mm'])}) mm from the scene's ring start"
    )
    forces = result["force_correlation"]
    shown = ", ".join(f"{k} {'-' if forces.get(k) is None else f'{forces[k]:+.2f}'}" for k in (*SKILLS, "overall"))
    print(f"  force r {shown}")
    estimate = result["estimate"]
    pin, height = estimate["session_pin"], estimate["height"]
    offset = ", ".join(f"{v:+.1f}" for v in estimate["session_pin_offset_mm"])
    print(f"  pin     the session's ({pin['source']}: {', '.join(pin['trials']) or 'no other release'}), ({offset}) mm from the scene's")
    print(f"  heights shifted {height['grasp_shift_mm']:+.1f} mm at the grasp, {height['release_shift_mm']:+.1f} mm from the landing")
    for flag in estimate["flags"]:
        print(f"  flag    {flag}")


def _said_stopped(results: Sequence[dict[str, Any]], stored: bool) -> bool:
    """After a stop signal: one line on what was stored (the last result is the trial the stop ended), True."""
    stop = stops.received()
    if stop is None:
        return False
    if not results:
        said = "no replay stored" if stored else "nothing replayed"
    else:
        last = results[-1]
        where = f" (trial {last['trial_id']})" if stored else ""
        said = (
            f"{last['trial']}{where} {'stored as' if stored else 'ended'} {last['outcome']} at {last['replayed_s']:.1f} s; "
            f"{len(results) - 1} replays before it"
        )
    print(f"twinscope replay: stopped ({stop.name}); {said}", file=sys.stderr)
    return True


def run_command(args: Any) -> int:
    """`twinscope replay`: one logged trial, or with --all every trial under a folder."""
    import json
    from contextlib import nullcontext

    opened = nullcontext(None) if args.no_store else TrialStore.open(Path(args.store))
    with opened as store:
        if args.leave_one_participant_out and not args.all:
            raise ReplayError("--leave-one-participant-out needs --all (a folder of participants' trial folders)")
        if args.all:
            find_trial_folders(Path(args.log))  # a bad folder is an error before any output
            if not args.json:
                print(TABLE_HEADER)
            result = replay_all(
                Path(args.log), scene=args.scene, store=store, progress=None if args.json else print,
                leave_one_participant_out=args.leave_one_participant_out, stop=stops.reason,
            )  # fmt: skip
            if _said_stopped(result["per_trial"], store is not None):
                return stops.exit_code()
            if args.json:
                print(json.dumps(plain(result)))
            else:
                for key in (
                    "skill_order_fraction",
                    "transition_timing_fraction",
                    "transition_timing_fraction_physical_grasp",
                    "ring_on_pin_fraction",
                ):
                    value = result[key]
                    print(f"{key:<44} {'-' if value is None else f'{value:.2f}'}")
                for participant, figures in result.get("per_participant", {}).items():
                    shown = ", ".join(
                        f"{k.removesuffix('_fraction')} {'-' if v is None else f'{v:.2f}'}"
                        for k, v in figures.items()
                        if k.endswith("_fraction")
                    )
                    print(f"  {participant} ({figures['trials']} trials; scene {figures['scene']['source']}): {shown}")
                print(f"replayed {result['trials']}, skipped {len(result['skipped_trials'])}")
            return 0
        result = replay_trial(Path(args.log), scene=args.scene, store=store, stop=stops.reason)
        if _said_stopped([result], store is not None):
            return stops.exit_code()
        if args.json:
            print(json.dumps(plain(result)))
        else:
            _print_one(result)
    return 0
