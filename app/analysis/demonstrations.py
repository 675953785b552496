"""Demonstrations of following the path: the TCP's positions while the SCT is in a follow_path state.

A demonstration (:class:`Demonstration`) is the TCP's positions (world [m], the scene's frame) with
their times [s] over one trial's follow_path segment: the last unbroken run of samples in the states
of the benchmark's SCT that carries a path fixture (``follow_path``: ``ring_grasped``,
``transition_with_spline``, ``goal_state``). It must end by leaving those states, or, where the
recording ends inside it (a truncated log), within :data:`END_REACH` of the end of the scene's path. Benchmarks without a path fixture (benchmark one's ``carry``) have no
follow_path segment. :func:`read_demonstrations` reads them from

- a trial store folder (one holding ``trials.sqlite``): every complete trial on the scene (optionally
  of one session or trainee); a trial is synthetic when the store says so (scripted trainees), not
  when a person moved the instrument at the station;
- a folder in the DLR logs' layout (the whole dataset, one participant's folder or one trial
  folder): the logged TCP (``gripper_pos``, records paired with ``sct_data`` by index, a truncated
  file's whole records kept), moved into the scene as a replay moves the path: by the offset of the
  session's path-fixture curve from the scene's (:func:`~twinscope.app.analysis.session_estimate.session_path`,
  from the closest points the session's other trials logged: the pad stood elsewhere on some days).

Of the segment, a demonstration keeps the transport (:func:`transport`): from the first to the last
sample at the carrying height, so the lift off the pad and the descent onto the pin, which the path
fixture does not guide (it acts from ``transition_with_spline``, at the path's height), stay out.

A trial that gives no demonstration is skipped with its reason (:class:`Skipped`), never an error:
missing or unpairable files, no follow_path segment, one cut short, another scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twinscope.app.analysis.dlr_logs import LogFormatError, find_trial_folders, read_trial
from twinscope.app.analysis.replay import curve_states, session_curve_points
from twinscope.app.analysis.session_estimate import session_path
from twinscope.app.trials.store import DATABASE_NAME, StoreError, TrialStore
from twinscope.scope.parametrize import fixture_curve
from twinscope.scope.sct import Benchmark, SctError, load_benchmarks
from twinscope.twin import assets
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.scene import load_scene

__all__ = [
    "Demonstration",
    "DemonstrationError",
    "DemonstrationSet",
    "Skipped",
    "follow_path_segment",
    "path_states",
    "read_demonstrations",
    "source_kind",
]


TRANSPORT_BAND = 0.005  # [m] a sample within this of the carrying height (the middle third's median height) is transport
END_REACH = 0.005  # [m] a segment the recording ends inside is kept when it ends this close to the scene path's end (along its main axis)


class DemonstrationError(TwinscopeError):
    """A source of demonstrations that cannot be read (neither a trial store nor a logs folder)."""


@dataclass(frozen=True, kw_only=True)
class Demonstration:
    """One trial's follow_path segment: times [s] and TCP positions (N, 3), world [m] (the scene's frame)."""

    source: str  # e.g. "store:/data#12" or "logs:VP9_spline_with_1"
    t: np.ndarray
    positions: np.ndarray
    synthetic: bool  # a scripted trainee's (False: a person's, at the station or in the logs)
    offset_xy: tuple[float, float] = (0.0, 0.0)  # [m] subtracted from the recorded x, y to put it in the scene


@dataclass(frozen=True, kw_only=True)
class Skipped:
    source: str
    reason: str


@dataclass(frozen=True, kw_only=True)
class DemonstrationSet:
    demonstrations: tuple[Demonstration, ...]
    skipped: tuple[Skipped, ...]
    sources: tuple[str, ...]  # the folders read


def path_states(benchmark: Benchmark) -> tuple[str, ...]:
    """The follow_path states of the benchmark: those of its SCTs of skill follow_path with a path fixture (empty: none)."""
    return tuple(
        dict.fromkeys(
            state
            for sct in benchmark.sequence
            if sct.skill == "follow_path" and any(spec.kind == "path" for spec in sct.fixtures.values())
            for state in sct.states
        )
    )


def follow_path_segment(states: Sequence[str], path: Sequence[str]) -> tuple[slice, bool] | str:
    """The last unbroken run of samples in the `path` states and whether the recording ends inside it; or why there is none (a str)."""
    inside = np.isin(np.asarray(states, dtype=object), list(path))
    if not inside.any():
        return "no follow_path segment (no sample in " + ", ".join(path) + ")"
    end = int(np.flatnonzero(inside)[-1]) + 1
    before = np.flatnonzero(~inside[:end])
    start = int(before[-1]) + 1 if before.size else 0
    if end - start < 2:
        return "the follow_path segment holds fewer than 2 samples"
    return slice(start, end), end == len(inside)


def _cut_short(positions: np.ndarray, scene: str) -> str | None:
    """Why a segment the recording ends inside is no whole demonstration (None: it reached the path's end).

    The gap is taken along the world axis on which the scene's path-fixture curve extends furthest (x for dlr).
    """
    curve = fixture_curve(load_scene(scene)).points(np.linspace(0.0, 1.0, 201))
    axis = int(np.argmax(np.ptp(curve, axis=0)))
    sense = np.sign(curve[-1, axis] - curve[0, axis])
    gap = float(sense * (curve[-1, axis] - positions[-1, axis]))
    if gap <= END_REACH:
        return None
    return (
        f"the recording ends inside the follow_path segment {gap * 1e3:.1f} mm in {'xyz'[axis]} before the end of the scene's path "
        f"(a segment cut short is kept within {END_REACH * 1e3:.0f} mm)"
    )


def source_kind(folder: Path) -> str:
    """'store' or 'logs', told apart by what the folder holds; DemonstrationError for anything else."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DemonstrationError(f"{folder}: no such folder; a source is a trial store folder or a folder of the DLR logs' layout")
    if (folder / DATABASE_NAME).is_file():
        return "store"
    try:
        find_trial_folders(folder)
    except LogFormatError:
        raise DemonstrationError(
            f"{folder}: neither a trial store (no {DATABASE_NAME}) nor a folder of the DLR logs' layout "
            "(no VP<n>/VP<n>_[spline_]with|without_<k> trial folders)"
        ) from None
    return "logs"


def _scene_key(scene: str) -> str:
    """The scene as a trial's row names it (a name, or an absolute path: TrialSpec's form)."""
    return scene if assets.is_name(scene) else str(Path(scene).resolve())


def from_store(
    folder: Path, scene: str, *, session: int | None = None, trainee: str | None = None
) -> tuple[list[Demonstration], list[Skipped]]:
    """Every complete trial's follow_path segment in a store (of one session or trainee when given)."""
    demos: list[Demonstration] = []
    skipped: list[Skipped] = []
    benchmarks: dict[str, dict[int, Benchmark]] = {}
    try:
        store = TrialStore.open(folder)
    except StoreError as exc:
        raise DemonstrationError(str(exc)) from None
    with store:
        for record in store.trials(session_id=session):
            source = f"store:{folder}#{record.trial_id}"
            if trainee is not None and record.trainee != trainee:
                continue
            if record.scene != _scene_key(scene):
                skipped.append(Skipped(source=source, reason=f"on scene {record.scene}, not {scene}"))
                continue
            sct_set = str((record.summary or {}).get("sct") or load_scene(record.scene).info.sct)
            if sct_set not in benchmarks:
                try:
                    benchmarks[sct_set] = load_benchmarks(sct_set)
                except (SctError, TwinscopeError) as exc:
                    skipped.append(Skipped(source=source, reason=f"its SCT set cannot be read: {exc}"))
                    continue
            benchmark = benchmarks[sct_set].get(record.benchmark)
            states = () if benchmark is None else path_states(benchmark)
            if not states:
                skipped.append(
                    Skipped(source=source, reason=f"benchmark {record.benchmark} has no follow_path segment (no SCT with a path fixture)")
                )
                continue
            series = store.series(record.trial_id, ["t", "tcp_pose", "sct_state"])
            found = follow_path_segment(series["sct_state"].tolist(), states)
            if isinstance(found, str):
                skipped.append(Skipped(source=source, reason=found))
                continue
            segment, open_end = found
            positions = np.asarray(series["tcp_pose"][segment, :3], dtype=float)
            short = _cut_short(positions, scene) if open_end else None
            if short is not None:
                skipped.append(Skipped(source=source, reason=short))
                continue
            demos.append(
                Demonstration(
                    source=source, t=np.asarray(series["t"][segment], dtype=float), positions=positions, synthetic=record.synthetic
                )
            )
    return demos, skipped


def from_logs(root: Path, scene: str) -> tuple[list[Demonstration], list[Skipped]]:
    """Every logged trial's follow_path segment under root, moved into the scene (module docstring)."""
    layout = load_scene(scene)
    benchmarks = load_benchmarks(layout.info.sct)
    curve = fixture_curve(layout)
    demos: list[Demonstration] = []
    skipped: list[Skipped] = []
    sessions: dict[tuple[Path, str], dict[str, np.ndarray]] = {}
    for folder in find_trial_folders(root):
        source = f"logs:{folder.name}"
        try:
            trial = read_trial(folder)
        except LogFormatError as exc:
            skipped.append(Skipped(source=source, reason=str(exc)))
            continue
        benchmark = benchmarks.get(trial.benchmark)
        states = () if benchmark is None else path_states(benchmark)
        if benchmark is None or not states:
            skipped.append(
                Skipped(source=source, reason=f"benchmark {trial.benchmark} has no follow_path segment (no SCT with a path fixture)")
            )
            continue
        missing = [f"{name}.p" for name in ("gripper_pos", "sct_data") if not trial.has(name)]
        if missing:
            skipped.append(Skipped(source=source, reason="missing " + ", ".join(missing)))
            continue
        try:
            n = trial.paired_records("gripper_pos", "sct_data")
        except LogFormatError as exc:
            skipped.append(Skipped(source=source, reason=str(exc).removeprefix(f"{folder.name}: ")))
            continue
        t, poses = trial.tcp_poses()
        found = follow_path_segment(trial.states()[1][:n], states)
        if isinstance(found, str):
            skipped.append(Skipped(source=source, reason=found))
            continue
        segment, open_end = found
        key = (folder.parent, trial.participant)
        if key not in sessions:
            sessions[key] = session_curve_points(folder, trial.participant, curve_states(benchmark))
        placed = session_path(folder.name, sessions[key], curve)
        positions = poses[:n, :3, 3][segment] - np.array([*placed.offset_xy, 0.0])
        short = _cut_short(positions, scene) if open_end else None
        if short is not None:
            skipped.append(Skipped(source=source, reason=short + (" (a truncated file)" if trial.truncated else "")))
            continue
        demos.append(
            Demonstration(source=source, t=t[:n][segment] - t[0], positions=positions, synthetic=False, offset_xy=placed.offset_xy)
        )
    return demos, skipped


def transport(demo: Demonstration) -> Demonstration | str:
    """The demonstration from its first to its last sample within TRANSPORT_BAND of its carrying height (world z), or why it has none."""
    z = demo.positions[:, 2]
    third = len(z) // 3
    height = float(np.median(z[third : len(z) - third])) if third else float(np.median(z))
    carried = np.flatnonzero(np.abs(z - height) <= TRANSPORT_BAND)
    if carried.size < 10:
        return f"fewer than 10 samples at the carrying height ({height:.4f} m +- {TRANSPORT_BAND * 1e3:.0f} mm)"
    keep = slice(int(carried[0]), int(carried[-1]) + 1)
    return Demonstration(
        source=demo.source, t=demo.t[keep], positions=demo.positions[keep], synthetic=demo.synthetic, offset_xy=demo.offset_xy
    )


def read_demonstrations(sources: Sequence[Path], scene: str, *, session: int | None = None, trainee: str | None = None) -> DemonstrationSet:
    """The demonstrations of every source (a store or a logs folder each; :func:`source_kind`), each its transport."""
    demos: list[Demonstration] = []
    skipped: list[Skipped] = []
    for folder in sources:
        kind = source_kind(Path(folder))
        found = from_store(Path(folder), scene, session=session, trainee=trainee) if kind == "store" else from_logs(Path(folder), scene)
        for demo in found[0]:
            carried = transport(demo)
            if isinstance(carried, str):
                skipped.append(Skipped(source=demo.source, reason=carried))
            else:
                demos.append(carried)
        skipped += found[1]
    return DemonstrationSet(demonstrations=tuple(demos), skipped=tuple(skipped), sources=tuple(str(s) for s in sources))
