"""Reader for the recorded human trials of the DLR pilot study (or any folder with their layout).

Layout: ``ROOT/VP<n>/VP<n>_{with_1..3,without_1..2}/`` (benchmark one) and
``ROOT/VP<n>/VP<n>_spline_{...}/`` (benchmark two). Each ``*.p`` file is a stream of concatenated
Python-2 pickles, one ``[unix_time_s, payload]`` record each. The reader

- unpickles with a restricted unpickler that allows only the NumPy array reconstruction classes
  (a file naming anything else is refused with :class:`LogFormatError`, nothing of it is run);
- keeps every whole record of a truncated file and reports the truncation;
- treats an absent file as missing data, never as an error.

Study facts (groups, trial order, state-name aliases, normalisation maxima, the published t-tests)
live in a study facts file, the shipped one by name (``assets/studies/dlr.toml`` is ``dlr``) or any
path (:func:`study_file`).
"""

from __future__ import annotations

import dataclasses
import io
import pickle
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy._core.multiarray import _reconstruct

from twinscope.twin.config import parameter, read_asset
from twinscope.twin.errors import TwinscopeError


class LogFormatError(TwinscopeError):
    """A log file is not what the study's logs look like (or names classes we refuse to load)."""


# The only classes a log may name: NumPy's array reconstruction (numpy.core is numpy._core in NumPy 2).
_ALLOWED_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, stream: io.BytesIO, path: Path) -> None:
        super().__init__(stream, encoding="latin1")
        self.path = path

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            allowed = ", ".join(f"{m}.{n}" for m, n in _ALLOWED_GLOBALS)
            raise LogFormatError(f"{self.path}: refuses to load {module}.{name}; only {allowed} are allowed") from None


@dataclass(frozen=True, kw_only=True)
class LogStream:
    """The records of one log file: times [s, unix] and payloads."""

    path: Path
    times: np.ndarray  # (N,)
    payloads: list[Any]
    truncated: bool  # the file ends inside a record; every whole record before it is kept

    def matrix(self, width: int) -> np.ndarray:
        """Payloads as an (N, width) float array (first `width` numbers of each record)."""
        out = np.empty((len(self.payloads), width))
        for i, payload in enumerate(self.payloads):
            values = np.asarray(payload, dtype=float).ravel()
            if values.size < width:
                raise LogFormatError(f"{self.path}: record {i} has {values.size} numbers, expected at least {width}")
            out[i] = values[:width]
        return out


def read_stream(path: Path) -> LogStream:
    """All whole records of one ``.p`` file."""
    data = path.read_bytes()
    stream = io.BytesIO(data)
    unpickler = _RestrictedUnpickler(stream, path)
    times: list[float] = []
    payloads: list[Any] = []
    truncated = False
    while stream.tell() < len(data):
        start = stream.tell()
        try:
            record = unpickler.load()
        except LogFormatError:
            raise
        except (EOFError, pickle.UnpicklingError, ValueError, TypeError, IndexError, AttributeError, KeyError):
            truncated = True
            stream.seek(start)
            break
        if not (isinstance(record, (list, tuple)) and len(record) == 2):
            raise LogFormatError(f"{path}: record at byte {start} is not [time, payload]")
        times.append(float(record[0]))
        payloads.append(record[1])
    return LogStream(path=path, times=np.asarray(times), payloads=payloads, truncated=truncated)


Group = Literal["test", "control"]
Skill = Literal["pick", "follow_path", "place"]


@dataclass(frozen=True, kw_only=True)
class StudyGroups:
    """``[groups]``: the participants of each group; the control group never felt the fixtures."""

    test: tuple[str, ...]
    control: tuple[str, ...]


@dataclass(frozen=True, kw_only=True)
class Normalisation:
    """The published evaluation script's normalisation maxima per skill: (force, torque) [N, N m]."""

    pick: tuple[float, float] = parameter("-", 0.0)
    place: tuple[float, float] = parameter("-", 0.0)
    follow_path: tuple[float, float] = parameter("-", 0.0)


@dataclass(frozen=True, kw_only=True)
class Evaluation:
    normalisation: Normalisation


@dataclass(frozen=True, kw_only=True)
class PublishedTTestRow:
    """One ``[[published_ttest]]`` row: the p-values of one cell row of the paper's table (nan where it has '-')."""

    benchmark: Literal[1, 2]
    group: Group
    skill: Skill
    translational: float = parameter("-", 0.0, 1.0, nan_ok=True)
    rotational: float = parameter("-", 0.0, 1.0, nan_ok=True)


@dataclass(frozen=True, kw_only=True)
class StudyFile:
    """A study facts file: one field per table."""

    groups: StudyGroups
    trial_order: dict[str, int] = parameter("-", 1)  # folder suffix -> trial index in the protocol
    state_aliases: dict[str, str]  # logged state name -> the SCT state name
    evaluation: Evaluation
    published_ttest: tuple[PublishedTTestRow, ...] = ()


@cache
def study_file(name_or_path: str | Path = "dlr") -> StudyFile:
    """A shipped study facts file by name (``dlr``) or by path; checked whole."""
    return read_asset(StudyFile, "study", name_or_path)


@dataclass(frozen=True, kw_only=True)
class StudyFacts:
    groups: dict[str, Group]  # participant -> group
    trial_order: dict[str, int]
    state_aliases: dict[str, str]
    normalisation: dict[str, tuple[float, float]]  # skill -> (force, torque) maxima


@cache
def study_facts(name_or_path: str | Path = "dlr") -> StudyFacts:
    """What the reader needs of a study facts file, keyed for lookups."""
    data = study_file(name_or_path)
    groups: dict[str, Group] = {p: "test" for p in data.groups.test}
    groups.update({p: "control" for p in data.groups.control})
    return StudyFacts(
        groups=groups,
        trial_order=dict(data.trial_order),
        state_aliases=dict(data.state_aliases),
        normalisation=dataclasses.asdict(data.evaluation.normalisation),
    )


STREAM_FILES = (
    "sct_data",
    "gripper_pos",
    "gripper_angle",
    "fixture_forces_info1",
    "fixture_forces_info2",
    "point_on_spline_data1",
    "point_on_spline_data2",
    "calculated_spline_forces_for_gripper_pos",
)

_FOLDER = re.compile(r"^(?P<participant>VP\d+)_(?P<spline>spline_)?(?P<kind>with|without)_(?P<number>\d+)$")


@dataclass(frozen=True, kw_only=True)
class LoggedTrial:
    """One recorded trial: which it is, and its log streams (absent files are listed as missing)."""

    folder: Path
    participant: str
    group: Literal["test", "control"] | None
    benchmark: Literal[1, 2]
    folder_key: str  # e.g. "with_2"
    trial_index: int  # 1..5 in protocol order
    assist: bool  # fixtures rendered (test group, trials 2-4)
    streams: dict[str, LogStream]
    missing: tuple[str, ...]

    @property
    def truncated(self) -> tuple[str, ...]:
        return tuple(name for name, s in self.streams.items() if s.truncated)

    def states(self) -> tuple[np.ndarray, list[str]]:
        """Times [s, unix] and SCT state names (aliases resolved; '' where the log holds none)."""
        stream = self.streams["sct_data"]
        aliases = study_facts().state_aliases
        names = []
        for payload in stream.payloads:
            text = str(payload).strip()
            names.append(aliases.get(text, text))
        return stream.times, names

    def tcp_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Times and (N, 4, 4) TCP poses T_world_tcp [m] (world = the robot frame of the logs)."""
        stream = self.streams["gripper_pos"]
        rows = stream.matrix(12).reshape(-1, 3, 4)
        poses = np.zeros((rows.shape[0], 4, 4))
        poses[:, :3, :] = rows
        poses[:, 3, 3] = 1.0
        return stream.times, poses

    def gripper_angles(self) -> tuple[np.ndarray, np.ndarray]:
        stream = self.streams["gripper_angle"]
        return stream.times, stream.matrix(1)[:, 0]

    def wrenches(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Times and (N, 6) fixture wrenches [N, N m] of a fixture_forces / calculated file."""
        stream = self.streams[name]
        return stream.times, stream.matrix(6)

    def has(self, *names: str) -> bool:
        return all(name in self.streams for name in names)

    def paired_records(self, *names: str) -> int:
        """How many records the named streams hold in common, paired by index.

        The logger writes one record per stream per cycle, so records of equal index belong together;
        a file cut short (:attr:`LogStream.truncated`) pairs the records it kept. Whole files of
        different lengths cannot be paired: :class:`LogFormatError` names their counts.
        """
        streams = {name: self.streams[name] for name in names}
        whole = {name: s.times.size for name, s in streams.items() if not s.truncated}
        longest_whole = max(whole.values(), default=None)
        if longest_whole is not None and (
            len(set(whole.values())) > 1 or any(s.times.size > longest_whole for s in streams.values() if s.truncated)
        ):
            counts = ", ".join(f"{name}.p {s.times.size}{' (cut short)' if s.truncated else ''}" for name, s in streams.items())
            raise LogFormatError(f"{self.folder.name}: record counts differ ({counts}): the records cannot be paired by index")
        return min(s.times.size for s in streams.values())


def read_trial(folder: Path) -> LoggedTrial:
    match = _FOLDER.match(folder.name)
    if not match:
        raise LogFormatError(f"{folder}: not a trial folder (expected VP<n>_[spline_]with_<k> or ..._without_<k>)")
    facts = study_facts()
    key = f"{match['kind']}_{match['number']}"
    if key not in facts.trial_order:
        raise LogFormatError(f"{folder}: unknown trial {key!r}; trials are: {', '.join(facts.trial_order)}")
    participant = match["participant"]
    group = facts.groups.get(participant)
    streams = {}
    missing = []
    for name in STREAM_FILES:
        path = folder / f"{name}.p"
        if path.is_file():
            streams[name] = read_stream(path)
        else:
            missing.append(name)
    return LoggedTrial(
        folder=folder,
        participant=participant,
        group=group,
        benchmark=2 if match["spline"] else 1,
        folder_key=key,
        trial_index=facts.trial_order[key],
        assist=group == "test" and match["kind"] == "with",
        streams=streams,
        missing=tuple(missing),
    )


def find_trial_folders(root: Path) -> list[Path]:
    """Every trial folder under root (root itself may be one), in a stable order."""
    if not root.is_dir():
        raise LogFormatError(f"{root} is not a folder")
    if _FOLDER.match(root.name):
        return [root]
    folders = sorted(p for p in root.rglob("VP*_*") if p.is_dir() and _FOLDER.match(p.name))
    if not folders:
        raise LogFormatError(f"{root}: no trial folders (VP<n>/VP<n>_[spline_]with|without_<k>) found")
    return folders
