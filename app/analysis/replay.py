"""Replay recorded human trials through the digital twin and SCOPE, and compare with the log.

:func:`replay_trial` replays one logged trial folder (``dlr-dataset`` layout, read by
:mod:`twinscope.app.analysis.dlr_logs`), :func:`replay_all` every trial folder under a root;
``twinscope replay`` is the command. A logged trial holds, per cycle of the real system's logger,
the TCP pose, the gripper opening, the real SCOPE's state and the fixture wrenches. The replay

1. aligns the streams on the pose stream's clock: records of equal index belong together; streams
   of another length are placed by their own time stamps instead;
2. resamples pose and gripper to the 1 kHz tick (positions: monotone cubic, orientations: slerp,
   gripper: linear) and drives the twin with them through :class:`~twinscope.app.trials.trial.TrialLoop`
   (no device, no operator): the RDT tracks the logged TCP pose (turned into our TCP frame by the
   scene's ``[logs] tcp_yaw``) through the trocar, the ODT simulates the ring, SCOPE runs the
   benchmark's SCT sequence and the fixtures are computed as in any trial. The ring's start comes
   from the trial's own log (:func:`ring_start`), and the motion is shifted vertically so that the
   grasp sits at the scene's grasp height
   (:func:`twinscope.app.analysis.scene_estimate.grasp_height_offset`; reported as ``z_offset_mm``);
3. stores the result as a trial of a ``human_log`` session (not synthetic) when a store is given;
4. compares with the log: the state and skill sequences (collapsed, aligned with
   :class:`difflib.SequenceMatcher`, plus their edit distance), the first entry of the key states,
   whether the ring ended on the goal pin, the per-skill correlation of the fixture force we compute
   with the logged one, and how closely the RDT followed the logged pose.

Criteria of :func:`replay_all`: the skills in the logged order; the grasp (``ring_grasped``),
``goal_state`` and ``placed`` entries within :data:`TIMING_TOLERANCE_S` of the logged ones; the ring
on the goal pin at the end (over trials whose log ends in ``placed``). A second timing figure
compares the ODT's grasp, the jaws holding the ring, with the log's close of the jaws
(``grasp_physical``). A trial that lacks a file the replay needs, or whose files are cut short, is
reported and skipped. Why the alignment, the per-trial ring and height, and the early
``ring_grasped``: docs/calibration.md#replay.
"""

from __future__ import annotations

import difflib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.spatial.transform import Rotation, Slerp

from twinscope.app.analysis.dlr_logs import LogFormatError, LoggedTrial, find_trial_folders, read_trial
from twinscope.app.analysis.paper_metrics import SKILLS, skill_of_state
from twinscope.app.analysis.scene_estimate import TrialEvents, grasp_height_offset, ring_start_xy, trial_events
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import SERIES_COLUMNS, TrialLoop, TrialSpec, begin_stored_trial, skill_metrics
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.odt import OdtEventKind
from twinscope.twin.scene import Scene, load_scene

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
    alignment: dict[str, str]  # stream -> "index" or "timestamps"

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])


def replay_problems(trial: LoggedTrial) -> list[str]:
    """Why a trial cannot be replayed (empty when it can): missing or truncated files."""
    problems = []
    missing = [name for name in REQUIRED_STREAMS if not trial.has(name)]
    if missing:
        problems.append("missing " + ", ".join(f"{name}.p" for name in missing))
    cut = [name for name in trial.truncated]
    if cut:
        problems.append("truncated " + ", ".join(f"{name}.p" for name in cut))
    return problems


def _on_pose_clock(times: np.ndarray, n: int, t_pose: np.ndarray) -> tuple[np.ndarray, str]:
    """Times of a stream on the pose clock: by record index if it has the pose's length, else its own."""
    if times.size == n:
        return t_pose, "index"
    return times, "timestamps"


def logged_motion(trial: LoggedTrial) -> LoggedMotion:
    """The trial's streams on the pose clock; raises UnreplayableTrialError for missing/truncated files."""
    problems = replay_problems(trial)
    if problems:
        raise UnreplayableTrialError(trial.folder, "; ".join(problems))
    t_pose, poses = trial.tcp_poses()
    n = t_pose.size
    if n < 2:
        raise UnreplayableTrialError(trial.folder, f"gripper_pos.p holds {n} record(s)")
    t0 = float(t_pose[0])
    alignment = {"gripper_pos": "own"}
    t_angle, angle = trial.gripper_angles()
    t_angle, alignment["gripper_angle"] = _on_pose_clock(t_angle, n, t_pose)
    t_state, states = trial.states()
    t_state, alignment["sct_data"] = _on_pose_clock(t_state, n, t_pose)
    forces = {}
    for name in ("fixture_forces_info1", "fixture_forces_info2", "calculated_spline_forces_for_gripper_pos"):
        if trial.has(name):
            t_force, wrench = trial.wrenches(name)
            t_force, alignment[name] = _on_pose_clock(t_force, n, t_pose)
            forces[name] = (t_force - t0, wrench)
    # Keep strictly increasing pose times (a few records repeat a time stamp).
    keep = np.concatenate([[True], np.diff(t_pose) > 0.0])
    t = t_pose[keep] - t0
    gripper = np.interp(t, *_increasing(t_angle - t0, angle))
    return LoggedMotion(
        trial=trial,
        t=t,
        positions=poses[keep, :3, 3],
        rotations=poses[keep, :3, :3],
        gripper=gripper,
        state_t=t_state - t0,
        states=tuple(states),
        forces=forces,
        alignment=alignment,
    )


def _increasing(t: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keep = np.concatenate([[True], np.diff(t) > 0.0])
    return t[keep], values[keep]


class ResampledCommand:
    """The logged motion at the tick rate, as the trial loop's TCP source (``command(t)``)."""

    def __init__(self, motion: LoggedMotion, dt: float, R_logtcp_tcp: np.ndarray | None = None, *, z_offset: float = 0.0) -> None:
        """Positions monotone cubic (PCHIP), orientations slerp, gripper linear; dt [s].

        R_logtcp_tcp turns the logged TCP frame into ours (the scene's [logs] tcp_yaw); z_offset [m]
        shifts the whole motion vertically.
        """
        self.dt = dt
        self.z_offset = z_offset
        self.ring_source = "scene"
        n = math.floor(motion.duration_s / dt) + 1
        self.t = np.arange(n) * dt
        self.positions = PchipInterpolator(motion.t, motion.positions, axis=0)(self.t)
        self.positions[:, 2] += z_offset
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


def logged_force(motion: LoggedMotion) -> tuple[np.ndarray, np.ndarray, str] | None:
    """Times [s], per-sample fixture force norm [N] as the published evaluation takes it, and the files.

    ``fixture_forces_info1`` everywhere, except in benchmark two where states naming ``transition``
    or ``grasped`` use the path fixture's file (``calculated_...`` for unassisted trials when present).
    """
    forces = motion.forces
    if "fixture_forces_info1" not in forces:
        return None
    t1, w1 = forces["fixture_forces_info1"]
    norm = np.linalg.norm(w1[:, :3], axis=1)
    used = "fixture_forces_info1"
    trial = motion.trial
    if trial.benchmark == 2:
        path_file = "fixture_forces_info2"
        if trial.folder_key.startswith("without") and "calculated_spline_forces_for_gripper_pos" in forces:
            path_file = "calculated_spline_forces_for_gripper_pos"
        if path_file in forces:
            t2, w2 = forces[path_file]
            path_norm = np.interp(t1, *_increasing(t2, np.linalg.norm(w2[:, :3], axis=1)))
            state_now = _states_at(motion, t1)
            uses_path = np.array([("transition" in s or "grasped" in s) for s in state_now])
            norm = np.where(uses_path, path_norm, norm)
            used += " + " + path_file
    return t1, norm, used


def _states_at(motion: LoggedMotion, t: np.ndarray) -> list[str]:
    """The logged state at each time (the last state sample at or before it)."""
    index = np.clip(np.searchsorted(motion.state_t, t, side="right") - 1, 0, len(motion.states) - 1)
    return [motion.states[i] for i in index]


def force_correlation(motion: LoggedMotion, t_ours: np.ndarray, force_ours: np.ndarray) -> dict[str, Any]:
    """Per skill (of the logged state): Pearson r of our |f| and the logged |f| at the logged samples."""
    logged = logged_force(motion)
    if logged is None:
        return {"files": None, "note": "no fixture_forces_info1.p: nothing to compare", "overall": None,
                **{skill: None for skill in SKILLS}}  # fmt: skip
    t_log, f_log, files = logged
    inside = (t_log >= t_ours[0]) & (t_log <= t_ours[-1])
    t_log, f_log = t_log[inside], f_log[inside]
    ours = np.interp(t_log, t_ours, force_ours)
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


def _run(loop: TrialLoop, recorder: Any, end_ticks: int) -> dict[str, Any]:
    """Run the loop over the whole log: past a 'placed' outcome too (the log goes on after it)."""
    wall = time.perf_counter()
    summary = loop.run(recorder)
    while loop.outcome != "invalid" and loop.ticks < end_ticks:
        loop.tick()
    if loop.ticks > summary["ticks"]:
        summary = loop.summary()
    summary["wall_time_s"] = time.perf_counter() - wall
    return summary


def ring_start(motion: LoggedMotion, scene: Scene, events: TrialEvents | None = None) -> tuple[np.ndarray, str]:
    """The ring's start pose (4x4) for a replay and where it comes from.

    The ring was set down by hand, a few millimetres differently in each trial; it lay where the
    open jaws last came down onto it before the grasp, one major radius along the closing axis
    (:func:`twinscope.app.analysis.scene_estimate.ring_start_xy`). Without a grasp in the log, the scene's
    ring start.
    """
    ring = scene.ring(scene.roles.ring)
    T = np.eye(4)
    T[:3, 3] = ring.center
    events = trial_events(motion.trial) if events is None else events
    if events.T_grasp is None:
        return T, "scene"
    T[:2, 3] = ring_start_xy(events, scene.logs.tcp_yaw, ring.major_radius, ring.tube_radius)
    return T, "grasp"


def prepare(folder: Path, scene: str = "dlr", *, match_heights: bool = True) -> tuple[LoggedMotion, ResampledCommand, TrialLoop]:
    """The logged motion, its 1 kHz resampling and a trial loop driven by it, ring placed (not yet run).

    match_heights shifts the motion vertically so that the grasp sits at the scene's grasp height
    (:func:`twinscope.app.analysis.scene_estimate.grasp_height_offset`).
    """
    motion = logged_motion(read_trial(Path(folder)))
    trial = motion.trial
    spec = TrialSpec(
        benchmark=trial.benchmark, assist=trial.assist, trainee=trial.participant, seed=REPLAY_SEED,
        operator="replay", scene=scene, time_limit_s=motion.duration_s,
    )  # fmt: skip
    layout = load_scene(scene)
    events = trial_events(trial)
    z_offset = grasp_height_offset(events, layout) if match_heights else 0.0
    command = ResampledCommand(motion, TICK_S, layout.logs.T_logtcp_tcp[:3, :3], z_offset=z_offset)
    loop = TrialLoop(spec, tcp_source=command)
    if abs(loop.dt - TICK_S) > 1e-12:
        raise ReplayError(f"the twin ticks every {loop.dt} s; the replay resamples to {TICK_S} s")
    T_ring, source = ring_start(motion, loop.scene, events)
    # TrialLoop places the ring at the scene's start with a seeded jitter; a replay wants it where it was.
    loop.twin.reset(*command.command(0.0), T_world_rings={loop.ring: T_ring})
    loop.ring_start = T_ring
    command.ring_source = source
    return motion, command, loop


def replay_trial(
    folder: Path,
    *,
    scene: str = "dlr",
    store: TrialStore | None = None,
    session_id: int | None = None,
    subjects: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Replay one logged trial folder; the comparison (a JSON-ready dict). Stores it when a store is given.

    session_id and subjects (participant -> subject id) let several replays share one session.
    """
    motion, command, loop = prepare(Path(folder), scene)
    trial = motion.trial
    end_ticks = command.t.size - 1
    if store is None:
        recorder: Any = _MemoryRecorder()
        summary = _run(loop, recorder, end_ticks)
        comparison = compare(motion, command, loop, summary, recorder.series)
        return comparison
    if session_id is None:
        session_id = store.create_session(f"twinscope replay {trial.folder.name}", "human_log")
    subjects = {} if subjects is None else subjects
    if trial.participant not in subjects:
        subjects[trial.participant] = store.add_subject(
            session_id, trial.participant, trial.group, {"log_root": str(trial.folder.parent.parent)}
        )
    with begin_stored_trial(
        store, session_id, subjects[trial.participant], loop.spec, trial_index=trial.trial_index, synthetic=False
    ) as handle:
        summary = _run(loop, handle, end_ticks)
        comparison = compare(motion, command, loop, summary, handle.series)
        metrics = skill_metrics(summary)
        metrics.update({f"replay.{key}": value for key, value in comparison["tracking"].items()})
        handle.finish(summary["outcome"], {**summary, "replay": _stored_comparison(comparison)}, metrics)
    comparison["trial_id"] = handle.trial_id
    return comparison


def _stored_comparison(comparison: dict[str, Any]) -> dict[str, Any]:
    return plain({key: value for key, value in comparison.items() if key != "summary"})


def compare(motion: LoggedMotion, command: ResampledCommand, loop: TrialLoop, summary: dict[str, Any], series: Any) -> dict[str, Any]:
    """The comparison of one replay with its log (see the module docstring)."""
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
    # The jaws closing on the ring: the log's grasp close (scene_estimate.trial_events) vs the ODT's hold.
    t_close = trial_events(trial).t_grasp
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
    tracking = tracking_errors(command, t_series, np.asarray(series.array("tcp_pose"), dtype=float))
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
        "alignment": motion.alignment,
        "ring_start": {"source": command.ring_source, "position": loop.ring_start[:3, 3].tolist()},
        "z_offset_mm": command.z_offset * 1e3,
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
        "force_correlation": force_correlation(motion, t_series, np.linalg.norm(computed[:, :3], axis=1)),
        "tracking": tracking,
        "failures": summary["failures"],
        "wall_time_s": summary["wall_time_s"],
        "summary": summary,
    }


# ---------------------------------------------------------------------------------------- many
def _fraction(values: Sequence[bool]) -> float | None:
    return None if not values else float(sum(values)) / len(values)


def replay_all(
    root: Path,
    *,
    scene: str = "dlr",
    store: TrialStore | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Replay every trial folder under root; skipped ones (missing or truncated files) are listed with the reason."""
    folders = find_trial_folders(Path(root))
    per_trial: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    session_id = None
    subjects: dict[str, int] = {}
    for folder in folders:
        try:
            trial = read_trial(folder)
        except LogFormatError as exc:
            skipped.append({"trial": folder.name, "reason": str(exc)})
            continue
        problems = replay_problems(trial)
        if problems:
            skipped.append({"trial": folder.name, "reason": "; ".join(problems)})
            if progress:
                progress(f"{folder.name}: skipped ({'; '.join(problems)})")
            continue
        if store is not None and session_id is None:
            session_id = store.create_session(f"twinscope replay --all {Path(root).name}", "human_log")
        try:
            result = replay_trial(folder, scene=scene, store=store, session_id=session_id, subjects=subjects)
        except UnreplayableTrialError as exc:
            skipped.append({"trial": folder.name, "reason": exc.reason})
            continue
        result.pop("summary", None)
        per_trial.append(result)
        if progress:
            progress(table_row(result))
    return {
        "root": str(root),
        "scene": scene,
        "trials": len(per_trial),
        "skipped_trials": skipped,
        "skill_order_fraction": _fraction([r["criteria"]["skill_order"] for r in per_trial]),
        "transition_timing_fraction": _fraction([r["criteria"]["transition_timing"] for r in per_trial]),
        "transition_timing_fraction_physical_grasp": _fraction([r["criteria"]["transition_timing_physical_grasp"] for r in per_trial]),
        "ring_on_pin_fraction": _fraction([r["criteria"]["ring_on_pin"] for r in per_trial if r["criteria"]["ring_on_pin"] is not None]),
        "placed_logs": sum(1 for r in per_trial if r["log_ends_placed"]),
        "tracking": _pooled_tracking(per_trial),
        "force_correlation_median": {skill: _median([r["force_correlation"][skill] for r in per_trial]) for skill in (*SKILLS, "overall")},
        "per_trial": per_trial,
    }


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
        f"  ring    on pin {ring['on_pin']}, {ring['xy_from_goal_pin_mm']:.1f} mm from the goal pin's axis; start from {result['ring_start']['source']}"
    )
    forces = result["force_correlation"]
    shown = ", ".join(f"{k} {'-' if forces.get(k) is None else f'{forces[k]:+.2f}'}" for k in (*SKILLS, "overall"))
    print(f"  force r {shown}")


def run_command(args: Any) -> int:
    """`twinscope replay`: one logged trial, or with --all every trial under a folder."""
    import json
    from contextlib import nullcontext

    opened = nullcontext(None) if args.no_store else TrialStore.open(Path(args.store))
    with opened as store:
        if args.all:
            find_trial_folders(Path(args.log))  # a bad folder is an error before any output
            if not args.json:
                print(TABLE_HEADER)
            result = replay_all(Path(args.log), scene=args.scene, store=store, progress=None if args.json else print)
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
                print(f"replayed {result['trials']}, skipped {len(result['skipped_trials'])}")
            return 0
        result = replay_trial(Path(args.log), scene=args.scene, store=store)
        if args.json:
            print(json.dumps(plain(result)))
        else:
            _print_one(result)
    return 0
