"""The trial store: sessions, subjects, trials, their events, metrics and time series on disk.

An embedded database with no server: one SQLite file, ``trials.sqlite``, in the store folder
(default ``./twinscope-data``). WAL journal, ``synchronous=FULL``, foreign keys on and a busy
timeout, so several worker processes can write trials into one store at the same time while
readers (reports) keep reading. Use: ``with TrialStore.open(folder) as store:``, then
:meth:`TrialStore.create_session` and :meth:`TrialStore.begin_trial` (a :class:`TrialHandle`:
``series.record`` rows, ``event``, ``finish``) to write; :meth:`TrialStore.trials`,
:meth:`TrialStore.series`, :meth:`TrialStore.events` and :meth:`TrialStore.metrics` to read. The
tables are in ``_SCHEMA`` below (version :data:`SCHEMA_VERSION` in ``PRAGMA user_version``;
``PRAGMA application_id`` marks the file as a twinscope store); docs/guide.md#trial-store describes
them for users. An older store is migrated when opened, in one transaction.

A driver that alone writes (a Dask sweep). A worker records a trial into a :class:`TrialRecording`
(the same ``series`` and ``event`` as a handle) and seals it into a :class:`FinishedTrial`, plain
data that pickles small; the driver stores it whole with :meth:`TrialStore.add_finished`, or a trial
that could not run with :meth:`TrialStore.add_failed` (status ``failed``, the reason its note). Such
a run is keyed: its session has a ``run_key`` (:meth:`TrialStore.session_of_run` finds it again)
and each trial a ``trial_key``. A key's final trial is a complete one whose outcome is not
``aborted``; a unique index holds at most one per key, so ``add_finished`` of a key that has one
writes nothing and returns None, whoever asks. Aborted and failed trials of a key may be several
(each resume runs the key again); :meth:`TrialStore.keyed` says what a resume must run again.

Workload ratings. A session has a workload scale (``ows`` or ``nasa-tlx``; :meth:`TrialStore.create_session`,
:meth:`TrialStore.set_workload_scale`); :meth:`TrialStore.rate_workload` stores a complete trial's
rating (:mod:`twinscope.app.trials.workload_scales`) once, a person's or a model's (synthetic), in
``workload_ratings`` (key: the trial), and puts it into the trial's summary and metrics in the same
transaction. A second rating of a trial is refused by the key, so two tabs or processes racing to
rate one trial store one rating.

Time series. A trial's columns are fixed when it begins (:class:`SeriesColumn`: a name, a width such
as 7 for a ``tcp_pose`` and a kind). Rows go into preallocated numpy buffers that double when full;
no SQL runs per row. Text per row (the SCT state name) is a ``label`` column: small-int codes
(uint16) plus a per-trial code table (``labels_json``, code i is ``labels[i]``), so a report can
select samples by state with one comparison. Each column is one BLOB row of ``series``, so a report
reads only the columns it needs. Encoding of a BLOB, lossless to the bit: the column as a
(width, n_rows) array of its little-endian bit patterns, each component delta-coded along time
(unsigned, wrapping), split into byte planes, then zlib level 1. The series, events, metrics,
summary and the status flip to ``complete`` (or, for ``add_finished``, the whole row) are written
in ONE transaction, so a trial is either whole or absent.

Crash and concurrency rules.

- :meth:`TrialStore.begin_trial` commits the trial row at once with status ``running`` and the
  writer's host, pid and (on Linux) process identity (boot id and start time), so a killed process
  leaves a trace. Series and events stay in memory until :meth:`TrialHandle.finish`.
- :meth:`TrialStore.open` marks ``incomplete`` every ``running`` trial written on this host whose
  writer is gone: its pid does not exist (``os.kill(pid, 0)``), is a zombie, or now belongs to
  another process (the identity differs, i.e. the pid was reused). A writer on another host is never
  judged (its pid means nothing here); it stays ``running``.
- A process killed mid-trial, even inside ``finish``'s transaction, loses only that trial: SQLite
  rolls the transaction back and the next open marks the trial ``incomplete``. An incomplete trial
  keeps its row (parameters, note) but has no series, events or metrics.
- Write transactions are ``BEGIN IMMEDIATE`` (no lock upgrade, so no deadlock between writers) and
  short: series are compressed before the transaction starts.
- One :class:`TrialStore` per process (and thread); a worker opens its own.
"""

from __future__ import annotations

import json
import math
import os
import socket
import sqlite3
import time
import zlib
from collections.abc import Iterator, Mapping, Sequence
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Literal, get_args

import numpy as np

from twinscope.app.trials.workload_scales import (
    WORKLOAD_SCALES,
    OwsRating,
    TlxRating,
    WorkloadRating,
    WorkloadScale,
    rating_from_table,
)
from twinscope.twin.errors import TwinscopeError, UnknownNameError

__all__ = [
    "DATABASE_NAME",
    "DEFAULT_STORE_DIR",
    "SCHEMA_VERSION",
    "AlreadyRatedError",
    "ColumnKind",
    "FinishedTrial",
    "KeyState",
    "SeriesColumn",
    "SeriesRecorder",
    "SessionRecord",
    "SessionSource",
    "StoreError",
    "StoredRating",
    "SubjectGroup",
    "SubjectRecord",
    "TrialEvent",
    "TrialHandle",
    "TrialOutcome",
    "TrialRecord",
    "TrialRecording",
    "TrialRow",
    "TrialStatus",
    "TrialStore",
]

SCHEMA_VERSION = 4  # 2: the outcome 'aborted' (an e-stop, a stall, a stop signal); 3: keyed runs, the status 'failed'; 4: workload ratings
APPLICATION_ID = 0x54574E53  # "TWNS"
DEFAULT_STORE_DIR = Path("twinscope-data")
DATABASE_NAME = "trials.sqlite"
BUSY_TIMEOUT_S = 60.0  # how long a writer waits for another writer's transaction [s]
ZLIB_LEVEL = 1  # level 6 saves about 5 % more for twice the time

SessionSource = Literal["simulated", "human_log", "browser"]
SubjectGroup = Literal["test", "control"]
TrialStatus = Literal["running", "complete", "incomplete", "failed"]
KeyState = Literal["final", "aborted", "failed"]
TrialOutcome = Literal["placed", "timeout", "invalid", "aborted"]
ColumnKind = Literal["float32", "float64", "label"]
BENCHMARKS = (1, 2)

_DTYPES: dict[str, np.dtype[Any]] = {
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
    "label": np.dtype("<u2"),
}
_MAX_LABELS = int(np.iinfo(np.uint16).max) + 1
SealedColumn = tuple[int, str, ColumnKind, int, str | None, bytes]  # position, name, kind, width, labels_json, blob

_FINAL = "status = 'complete' AND outcome != 'aborted'"  # a key's final trial (at most one: trials_final_by_key)
_SCHEMA = f"""
CREATE TABLE sessions (
    session_id INTEGER PRIMARY KEY,
    label TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('simulated', 'human_log', 'browser')),
    created_unix_s REAL NOT NULL,
    run_key TEXT,
    spec_json TEXT,
    workload_scale TEXT NOT NULL DEFAULT 'ows' CHECK (workload_scale IN ('ows', 'nasa-tlx'))
);
CREATE UNIQUE INDEX sessions_by_run_key ON sessions (run_key) WHERE run_key IS NOT NULL;
CREATE TABLE subjects (
    subject_id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions (session_id),
    name TEXT NOT NULL,
    group_name TEXT CHECK (group_name IN ('test', 'control')),
    parameters_json TEXT NOT NULL,
    UNIQUE (session_id, name),
    UNIQUE (session_id, subject_id)
);
CREATE TABLE trials (
    trial_id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions (session_id),
    subject_id INTEGER,
    benchmark INTEGER NOT NULL CHECK (benchmark IN (1, 2)),
    assist INTEGER NOT NULL CHECK (assist IN (0, 1)),
    trainee TEXT NOT NULL,
    seed INTEGER,
    scene TEXT NOT NULL,
    trial_index INTEGER CHECK (trial_index >= 1),
    synthetic INTEGER NOT NULL CHECK (synthetic IN (0, 1)),
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'incomplete', 'failed')),
    status_note TEXT,
    outcome TEXT CHECK (outcome IN ('placed', 'timeout', 'invalid', 'aborted')),
    n_rows INTEGER,
    summary_json TEXT,
    started_unix_s REAL NOT NULL,
    ended_unix_s REAL,
    writer_host TEXT NOT NULL,
    writer_pid INTEGER NOT NULL,
    writer_identity TEXT,
    trial_key TEXT,
    CHECK ((status = 'complete') = (outcome IS NOT NULL)),
    FOREIGN KEY (session_id, subject_id) REFERENCES subjects (session_id, subject_id)
);
CREATE INDEX trials_by_status ON trials (status);
CREATE INDEX trials_by_session ON trials (session_id, subject_id);
CREATE UNIQUE INDEX trials_final_by_key ON trials (trial_key) WHERE trial_key IS NOT NULL AND {_FINAL};
CREATE TABLE events (
    trial_id INTEGER NOT NULL REFERENCES trials (trial_id),
    seq INTEGER NOT NULL,
    t_s REAL NOT NULL,
    kind TEXT NOT NULL,
    data_json TEXT NOT NULL,
    PRIMARY KEY (trial_id, seq)
);
CREATE TABLE metrics (
    trial_id INTEGER NOT NULL REFERENCES trials (trial_id),
    name TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (trial_id, name)
);
CREATE TABLE series (
    trial_id INTEGER NOT NULL REFERENCES trials (trial_id),
    position INTEGER NOT NULL,
    name TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('float32', 'float64', 'label')),
    width INTEGER NOT NULL CHECK (width >= 1),
    labels_json TEXT,
    data BLOB NOT NULL,
    UNIQUE (trial_id, name)
);
CREATE TABLE workload_ratings (
    trial_id INTEGER PRIMARY KEY REFERENCES trials (trial_id),
    scale TEXT NOT NULL CHECK (scale IN ('ows', 'nasa-tlx')),
    rating_json TEXT NOT NULL,
    workload REAL NOT NULL,
    tlx_weighted REAL,
    synthetic INTEGER NOT NULL CHECK (synthetic IN (0, 1)),
    rated_unix_s REAL NOT NULL,
    rater TEXT NOT NULL
);
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = {SCHEMA_VERSION};
"""


class StoreError(TwinscopeError):
    """The trial store cannot be opened, or a request to it is invalid."""


class AlreadyRatedError(StoreError):
    """A trial that has a workload rating was rated again (another tab, another process); nothing was stored."""


def _require_choice(what: str, value: object, valid: tuple[object, ...]) -> None:
    if value not in valid:
        raise StoreError(f"{what} {value!r} is not valid; valid values are: {', '.join(map(repr, valid))}")


def _to_json(value: object, what: str) -> str:
    """JSON text of a dict of results; numpy scalars and arrays become plain numbers and lists."""

    def plain(item: object) -> object:
        if isinstance(item, np.generic | np.ndarray):
            return item.tolist()
        raise TypeError(f"{type(item).__name__} {item!r} is not JSON serialisable")

    try:
        return json.dumps(value, default=plain)
    except (TypeError, ValueError) as exc:
        raise StoreError(f"{what}: {exc}") from exc


# --- writer liveness -----------------------------------------------------------------------------


def _linux_process(pid: int) -> tuple[str, bool] | None:
    """(identity "boot_id:start_ticks", ended) of a pid from /proc; None where /proc cannot tell."""
    try:
        boot_id = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()  # the command name in (...) may hold spaces
    state, start_ticks = fields[0], fields[19]  # stat fields 3 and 22
    return f"{boot_id}:{start_ticks}", state in ("Z", "X")


def _writer_alive(pid: int, identity: str | None) -> bool:
    """Whether the process that began a trial may still be running it (True when unsure)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # a live process of another user
    seen = _linux_process(pid)
    if seen is None:
        return True
    current, ended = seen
    return not ended and (identity is None or current == identity)


def _own_identity() -> str | None:
    seen = _linux_process(os.getpid())
    return None if seen is None else seen[0]


# --- series --------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SeriesColumn:
    """One named column of a trial's time series: `width` numbers (or one label) per row.

    Units are the project's SI units; the column name says what it holds (``t`` [s],
    ``tcp_pose`` as x y z [m] + quaternion w x y z, ...). ``float64`` is for time and other values
    that need more than float32's 7 digits; ``label`` holds one short text per row (a state name).
    """

    name: str
    width: int = 1
    kind: ColumnKind = "float32"

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise StoreError(f"series column name {self.name!r} is not a Python identifier")
        _require_choice(f"kind of series column {self.name!r}", self.kind, get_args(ColumnKind))
        if self.width < 1 or (self.kind == "label" and self.width != 1):
            valid = "1" if self.kind == "label" else "at least 1"
            raise StoreError(f"width {self.width} of series column {self.name!r} is not valid; it must be {valid}")


def _encode_column(values: np.ndarray, width: int) -> bytes:
    """(n,) or (n, width) values -> zlib(byte planes of per-component deltas of the bit patterns)."""
    itemsize = values.dtype.itemsize
    components = np.ascontiguousarray(values.reshape(len(values), width).T)  # (width, n)
    bits = components.view(f"<u{itemsize}")
    deltas = np.diff(bits, axis=1, prepend=np.zeros((width, 1), bits.dtype))
    planes = deltas.view(np.uint8).reshape(width, -1, itemsize).transpose(0, 2, 1)
    return zlib.compress(planes.tobytes(), ZLIB_LEVEL)


def _decode_column(blob: bytes, dtype: np.dtype[Any], width: int, n_rows: int) -> np.ndarray:
    """Inverse of :func:`_encode_column`: (n,) for width 1, else (n, width)."""
    itemsize = dtype.itemsize
    planes = np.frombuffer(zlib.decompress(blob), np.uint8).reshape(width, itemsize, n_rows)
    deltas = np.ascontiguousarray(planes.transpose(0, 2, 1)).view(f"<u{itemsize}").reshape(width, n_rows)
    values = np.cumsum(deltas, axis=1, dtype=deltas.dtype).view(dtype).T
    return np.ascontiguousarray(values[:, 0] if width == 1 else values)


class SeriesRecorder:
    """One trial's time series in growing numpy buffers; :meth:`record` costs a few µs, no SQL."""

    def __init__(self, columns: Sequence[SeriesColumn], *, initial_rows: int = 65_536) -> None:
        if not columns:
            raise StoreError("a trial needs at least one series column")
        names = [column.name for column in columns]
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise StoreError(f"series column names must be unique; repeated: {', '.join(repeated)}")
        if initial_rows < 1:
            raise StoreError(f"initial_rows {initial_rows} must be at least 1")
        self.columns = tuple(columns)
        self._n_rows = 0
        self._capacity = initial_rows
        self._sealed = False
        self._labels: dict[str, dict[str, int]] = {c.name: {} for c in columns if c.kind == "label"}
        self._buffers = {c.name: np.empty((initial_rows,) if c.width == 1 else (initial_rows, c.width), _DTYPES[c.kind]) for c in columns}
        # name -> (buffer, width, label codes or None): one lookup per value in `record`
        self._slots = self._make_slots()

    def _make_slots(self) -> dict[str, tuple[np.ndarray, int, dict[str, int] | None]]:
        return {c.name: (self._buffers[c.name], c.width, self._labels.get(c.name)) for c in self.columns}

    @property
    def n_rows(self) -> int:
        """Rows recorded so far."""
        return self._n_rows

    def record(self, **values: float | str | Sequence[float] | np.ndarray) -> None:
        """Append one row: every column by name, a number, a sequence of `width` numbers or a label."""
        self._require_open()
        slots = self._slots
        if len(values) != len(slots):
            self._refuse_names(values)
        row = self._n_rows
        if row == self._capacity:
            self._grow()
            slots = self._slots
        name = ""
        try:
            for name, value in values.items():
                buffer, width, labels = slots[name]
                if labels is not None:
                    code = labels.get(value)  # type: ignore[arg-type]
                    buffer[row] = self._new_label(value, labels) if code is None else code
                elif width == 1 or len(value) == width:  # type: ignore[arg-type]
                    buffer[row] = value
                else:
                    raise ValueError(f"{len(value)} values for width {width}")  # type: ignore[arg-type]
        except KeyError:
            raise UnknownNameError("series column", name, list(slots)) from None
        except (TypeError, ValueError) as exc:
            raise StoreError(f"bad value for series column {name!r} in row {row}: {exc}") from exc
        self._n_rows = row + 1

    def _require_open(self) -> None:
        if self._sealed:
            raise StoreError("this trial's series is closed (the trial was finished or abandoned)")

    def _refuse_names(self, values: Mapping[str, object]) -> None:
        unknown = [name for name in values if name not in self._slots]
        if unknown:
            raise UnknownNameError("series column", unknown[0], list(self._slots))
        missing = [name for name in self._slots if name not in values]
        raise StoreError(f"a series row needs every column; missing: {', '.join(missing)}")

    @staticmethod
    def _new_label(value: object, labels: dict[str, int]) -> int:
        if not isinstance(value, str):
            raise TypeError(f"label column needs a str, got {type(value).__name__}")
        if len(labels) == _MAX_LABELS:
            raise ValueError(f"more than {_MAX_LABELS} distinct labels")
        labels[value] = len(labels)
        return labels[value]

    def _grow(self) -> None:
        self._capacity *= 2
        for name, buffer in self._buffers.items():
            grown = np.empty((self._capacity, *buffer.shape[1:]), buffer.dtype)
            grown[: self._n_rows] = buffer[: self._n_rows]
            self._buffers[name] = grown
        self._slots = self._make_slots()

    def array(self, name: str) -> np.ndarray:
        """The rows recorded so far of one column (a view; labels as a str array)."""
        self._require_open()
        if name not in self._buffers:
            raise UnknownNameError("series column", name, list(self._buffers))
        values = self._buffers[name][: self._n_rows]
        labels = self._labels.get(name)
        return values if labels is None else np.array(list(labels), dtype=str)[values]

    def _seal(self) -> tuple[SealedColumn, ...]:
        """Close the series and return its encoded columns (position, name, kind, width, labels, blob)."""
        encoded = tuple(
            (
                position,
                column.name,
                column.kind,
                column.width,
                json.dumps(list(self._labels[column.name])) if column.kind == "label" else None,
                _encode_column(self._buffers[column.name][: self._n_rows], column.width),
            )
            for position, column in enumerate(self.columns)
        )
        self._release()
        return encoded

    def _release(self) -> None:
        self._sealed = True
        self._buffers = {}
        self._slots = {}


# --- a trial in memory ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FinishedTrial:
    """A sealed trial, away from any store: plain data (the series already compressed), small to pickle.

    What a worker returns for the driver's :meth:`TrialStore.add_finished`; the writer is the process
    that recorded it.
    """

    outcome: TrialOutcome
    summary_json: str
    metrics: tuple[tuple[str, float | None], ...]  # NaN as None (NULL)
    n_rows: int
    columns: tuple[SealedColumn, ...]
    events: tuple[tuple[int, float, str, str], ...]  # seq, t_s [s], kind, data_json
    started_unix_s: float
    ended_unix_s: float
    writer_host: str
    writer_pid: int


class TrialRecording:
    """A trial recorded in memory: fill `series` and call :meth:`event`, then :meth:`seal`.

    The recording interface of the trial loop, with or without a store (a :class:`TrialHandle` holds one).
    """

    def __init__(self, columns: Sequence[SeriesColumn], *, initial_rows: int = 65_536) -> None:
        self.series = SeriesRecorder(columns, initial_rows=initial_rows)
        self.started_unix_s = time.time()
        self._events: list[tuple[int, float, str, str]] = []
        self._open = True

    def event(self, t_s: float, kind: str, data: Mapping[str, Any] | None = None) -> None:
        """Note an event at sim time `t_s` [s]."""
        self._require_open()
        if not kind:
            raise StoreError("an event needs a non-empty kind")
        data_json = _to_json(dict(data or {}), f"data of event {kind!r}")
        self._events.append((len(self._events), float(t_s), kind, data_json))

    def seal(self, outcome: TrialOutcome, summary: Mapping[str, Any], metrics: Mapping[str, float]) -> FinishedTrial:
        """Check outcome, summary and metrics, compress the series and close the recording.

        Bad input raises :class:`StoreError` and leaves the recording open.
        """
        self._require_open()
        _require_choice("trial outcome", outcome, get_args(TrialOutcome))
        summary_json = _to_json(dict(summary), "trial summary")
        metric_rows = []
        for name, value in metrics.items():
            try:
                number = float(value)
            except (TypeError, ValueError) as exc:
                raise StoreError(f"metric {name!r} is not a number: {value!r}") from exc
            metric_rows.append((name, None if math.isnan(number) else number))
        n_rows = self.series.n_rows
        columns = self.series._seal()
        self._open = False
        return FinishedTrial(
            outcome=outcome,
            summary_json=summary_json,
            metrics=tuple(metric_rows),
            n_rows=n_rows,
            columns=columns,
            events=tuple(self._events),
            started_unix_s=self.started_unix_s,
            ended_unix_s=time.time(),
            writer_host=socket.gethostname(),
            writer_pid=os.getpid(),
        )

    def discard(self) -> None:
        """Close the recording and drop what it holds."""
        self._require_open()
        self.series._release()
        self._events = []
        self._open = False

    def _require_open(self) -> None:
        if not self._open:
            raise StoreError("this trial recording was already sealed or discarded")


@dataclass(frozen=True, kw_only=True)
class TrialRow:
    """What describes a trial in its row: `trial_index` is the 1-based position in a protocol (None outside one)."""

    benchmark: int
    assist: bool
    trainee: str
    seed: int | None
    scene: str
    trial_index: int | None
    synthetic: bool

    def __post_init__(self) -> None:
        _require_choice("benchmark", self.benchmark, BENCHMARKS)
        if self.trial_index is not None and self.trial_index < 1:
            raise StoreError(f"trial_index {self.trial_index} must be at least 1")


# --- records -------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SessionRecord:
    """A session; `run_key` and `spec` are set for a keyed run (a study or sweep that can be resumed)."""

    session_id: int
    label: str
    source: SessionSource
    created_unix_s: float
    run_key: str | None
    spec: dict[str, Any] | None
    workload_scale: WorkloadScale  # the scale its trials are rated on (modelled or by a person)


@dataclass(frozen=True, kw_only=True)
class SubjectRecord:
    subject_id: int
    session_id: int
    name: str
    group: SubjectGroup | None
    parameters: dict[str, Any]


@dataclass(frozen=True, kw_only=True)
class TrialRecord:
    """One trial with its session and subject; `outcome` and `summary` are None unless complete.

    `trial_key` is set for a trial of a keyed run; a failed trial's reason is its `status_note`.
    """

    trial_id: int
    session_id: int
    session_label: str
    source: SessionSource
    subject_id: int | None
    subject_name: str | None
    group: SubjectGroup | None
    benchmark: int
    assist: bool
    trainee: str
    seed: int | None
    scene: str
    trial_index: int | None
    synthetic: bool
    status: TrialStatus
    status_note: str | None
    outcome: TrialOutcome | None
    n_rows: int | None
    summary: dict[str, Any] | None
    started_unix_s: float
    ended_unix_s: float | None
    trial_key: str | None


@dataclass(frozen=True, kw_only=True)
class StoredRating:
    """A trial's workload rating as stored: who rated it (a page's client id, ``model`` for a modelled one) and when."""

    trial_id: int
    rating: WorkloadRating
    synthetic: bool
    rated_unix_s: float
    rater: str


@dataclass(frozen=True, kw_only=True)
class TrialEvent:
    """Something that happened at sim time `t_s` [s]: a state transition, a failure, a clutch."""

    t_s: float
    kind: str
    data: dict[str, Any]


_TRIAL_QUERY = """
SELECT t.*, s.label AS session_label, s.source, j.name AS subject_name, j.group_name
FROM trials t JOIN sessions s USING (session_id) LEFT JOIN subjects j USING (subject_id)
"""


def _trial_record(row: sqlite3.Row) -> TrialRecord:
    summary = row["summary_json"]
    return TrialRecord(
        trial_id=row["trial_id"],
        session_id=row["session_id"],
        session_label=row["session_label"],
        source=row["source"],
        subject_id=row["subject_id"],
        subject_name=row["subject_name"],
        group=row["group_name"],
        benchmark=row["benchmark"],
        assist=bool(row["assist"]),
        trainee=row["trainee"],
        seed=row["seed"],
        scene=row["scene"],
        trial_index=row["trial_index"],
        synthetic=bool(row["synthetic"]),
        status=row["status"],
        status_note=row["status_note"],
        outcome=row["outcome"],
        n_rows=row["n_rows"],
        summary=None if summary is None else json.loads(summary),
        started_unix_s=row["started_unix_s"],
        ended_unix_s=row["ended_unix_s"],
        trial_key=row["trial_key"],
    )


def _session_record(row: sqlite3.Row) -> SessionRecord:
    spec = row["spec_json"]
    return SessionRecord(
        session_id=row["session_id"],
        label=row["label"],
        source=row["source"],
        created_unix_s=row["created_unix_s"],
        run_key=row["run_key"],
        spec=None if spec is None else json.loads(spec),
        workload_scale=row["workload_scale"],
    )


def _stored_rating(row: sqlite3.Row) -> StoredRating:
    return StoredRating(
        trial_id=row["trial_id"],
        rating=rating_from_table(row["scale"], json.loads(row["rating_json"])),
        synthetic=bool(row["synthetic"]),
        rated_unix_s=row["rated_unix_s"],
        rater=row["rater"],
    )


def _insert_contents(db: sqlite3.Connection, trial_id: int, finished: FinishedTrial) -> None:
    """A finished trial's series, events and metrics under `trial_id` (inside the caller's transaction)."""
    db.executemany(
        "INSERT INTO series (trial_id, position, name, kind, width, labels_json, data) VALUES (?, ?, ?, ?, ?, ?, ?)",
        [(trial_id, *column) for column in finished.columns],
    )
    db.executemany("INSERT INTO events VALUES (?, ?, ?, ?, ?)", [(trial_id, *event) for event in finished.events])
    db.executemany("INSERT INTO metrics VALUES (?, ?, ?)", [(trial_id, *metric) for metric in finished.metrics])


# --- the store -----------------------------------------------------------------------------------


class TrialHandle:
    """A trial being recorded into a store: its committed row and a :class:`TrialRecording`.

    Fill `series` and call :meth:`event`, then :meth:`finish`. Used as a context manager, a trial left
    without :meth:`finish` (an exception, a return) is abandoned, i.e. marked incomplete with the reason.
    """

    def __init__(self, store: TrialStore, trial_id: int, recording: TrialRecording) -> None:
        self.trial_id = trial_id
        self.recording = recording
        self.series = recording.series
        self._store = store
        self._open = True

    def event(self, t_s: float, kind: str, data: Mapping[str, Any] | None = None) -> None:
        """Note an event at sim time `t_s` [s]; kept in memory until :meth:`finish`."""
        self._require_open()
        self.recording.event(t_s, kind, data)

    def finish(self, outcome: TrialOutcome, summary: Mapping[str, Any], metrics: Mapping[str, float]) -> None:
        """Write series, events, metrics and summary and mark the trial complete, in one transaction."""
        self._require_open()
        finished = self.recording.seal(outcome, summary, metrics)
        self._open = False
        try:
            with self._store._write() as db:
                updated = db.execute(
                    "UPDATE trials SET status = 'complete', outcome = ?, summary_json = ?, n_rows = ?,"
                    " ended_unix_s = ? WHERE trial_id = ? AND status = 'running'",
                    (finished.outcome, finished.summary_json, finished.n_rows, finished.ended_unix_s, self.trial_id),
                )
                if updated.rowcount != 1:
                    raise StoreError(f"trial {self.trial_id} is no longer running; another process marked it incomplete")
                _insert_contents(db, self.trial_id, finished)
        except BaseException as exc:
            self._store._mark_incomplete(self.trial_id, f"finish failed: {exc!r}", time.time())
            raise

    def abandon(self, reason: str) -> None:
        """Mark the trial incomplete with `reason`; nothing of it but its row is kept."""
        self._require_open()
        self.recording.discard()
        self._open = False
        self._store._mark_incomplete(self.trial_id, reason, time.time())

    def _require_open(self) -> None:
        if not self._open:
            raise StoreError(f"trial {self.trial_id} was already finished or abandoned")

    def __enter__(self) -> TrialHandle:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None) -> None:
        if self._open:
            self.abandon("left without finish()" if exc is None else f"{type(exc).__name__}: {exc}")


class TrialStore:
    """An open trial store; create with :meth:`open`, use as a context manager."""

    def __init__(self, folder: Path, db: sqlite3.Connection) -> None:
        self.folder = folder
        self.database_path = folder / DATABASE_NAME
        self._db = db
        self._owner_pid = os.getpid()
        self._host = socket.gethostname()
        self._identity = _own_identity()
        self.recovered: tuple[int, ...] = self._mark_dead_writers()
        """Trials this open found running without a live writer and marked incomplete."""

    @classmethod
    def open(cls, folder: Path = DEFAULT_STORE_DIR) -> TrialStore:
        """Open the store in `folder`, creating folder and database if needed.

        Raises :class:`StoreError` for a path that is not a writable folder, a file that is not a
        twinscope store, or a store of a newer schema; nothing on disk is changed then.
        """
        folder = Path(folder)
        database = folder / DATABASE_NAME
        if folder.exists() and not folder.is_dir():
            raise StoreError(f"trial store path {folder} is not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"cannot create the trial store folder {folder}: {exc.strerror}") from exc
        if not os.access(folder, os.W_OK | os.X_OK) or (database.exists() and not os.access(database, os.W_OK)):
            raise StoreError(f"trial store {folder} is not writable")
        try:
            db = sqlite3.connect(database, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreError(f"cannot open the trial store {database}: {exc}") from exc
        try:
            _prepare_database(db, database)
            db.row_factory = sqlite3.Row
            return cls(folder, db)
        except BaseException:
            db.close()
            raise

    def close(self) -> None:
        """Close the database; a trial still open here stays ``running`` until this process ends."""
        self._db.close()

    def __enter__(self) -> TrialStore:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None) -> None:
        self.close()

    # --- writing ---------------------------------------------------------------------------------

    def create_session(
        self,
        label: str,
        source: SessionSource,
        *,
        run_key: str | None = None,
        spec: Mapping[str, Any] | None = None,
        workload_scale: WorkloadScale = "ows",
    ) -> int:
        """A new session (a study run, an import of human logs, a browser sitting); its id.

        A keyed run (a study or sweep that a re-run resumes) gives its `run_key`, unique in the store,
        and its `spec`; :meth:`session_of_run` finds the session again. Its trials are rated on
        `workload_scale` (:meth:`set_workload_scale` changes it for the ratings to come).
        """
        _require_choice("session source", source, get_args(SessionSource))
        _require_choice("workload scale", workload_scale, WORKLOAD_SCALES)
        spec_json = None if spec is None else _to_json(dict(spec), f"spec of session {label!r}")
        with self._write() as db:
            if run_key is not None and (taken := db.execute("SELECT session_id FROM sessions WHERE run_key = ?", (run_key,)).fetchone()):
                raise StoreError(f"the trial store {self.folder} already has session {taken['session_id']} for run key {run_key!r}")
            cursor = db.execute(
                "INSERT INTO sessions (label, source, created_unix_s, run_key, spec_json, workload_scale) VALUES (?, ?, ?, ?, ?, ?)",
                (label, source, time.time(), run_key, spec_json, workload_scale),
            )
        return _row_id(cursor)

    def set_workload_scale(self, session_id: int, scale: WorkloadScale) -> None:
        """The scale the session's trials are rated on from now (a rating keeps the scale it was given on)."""
        _require_choice("workload scale", scale, WORKLOAD_SCALES)
        self._require_session(session_id)
        with self._write() as db:
            db.execute("UPDATE sessions SET workload_scale = ? WHERE session_id = ?", (scale, session_id))

    def session(self, session_id: int) -> SessionRecord:
        rows = self._read("SELECT * FROM sessions WHERE session_id = ?", (session_id,))
        if not rows:
            raise StoreError(f"no session {session_id} in the trial store {self.folder}")
        return _session_record(rows[0])

    def session_of_run(self, run_key: str) -> int | None:
        """The session of a keyed run, None if the store has none for `run_key`."""
        rows = self._read("SELECT session_id FROM sessions WHERE run_key = ?", (run_key,))
        return rows[0]["session_id"] if rows else None

    def add_subject(self, session_id: int, name: str, group: SubjectGroup | None, parameters: Mapping[str, Any]) -> int:
        """A subject (synthetic trainee or person) of a session, with its parameters; its id."""
        _require_choice("subject group", group, (*get_args(SubjectGroup), None))
        self._require_session(session_id)
        parameters_json = _to_json(dict(parameters), f"parameters of subject {name!r}")
        if self.subject_id(session_id, name) is not None:
            raise StoreError(f"session {session_id} already has a subject named {name!r}")
        with self._write() as db:
            cursor = db.execute(
                "INSERT INTO subjects (session_id, name, group_name, parameters_json) VALUES (?, ?, ?, ?)",
                (session_id, name, group, parameters_json),
            )
        return _row_id(cursor)

    def subject_id(self, session_id: int, name: str) -> int | None:
        """The id of the session's subject called `name`, None if it has none."""
        self._require_session(session_id)
        rows = self._read("SELECT subject_id FROM subjects WHERE session_id = ? AND name = ?", (session_id, name))
        return rows[0]["subject_id"] if rows else None

    def begin_trial(
        self,
        session_id: int,
        subject_id: int | None,
        *,
        benchmark: int,
        assist: bool,
        trainee: str,
        seed: int | None,
        scene: str,
        trial_index: int | None,
        synthetic: bool,
        columns: Sequence[SeriesColumn],
        initial_rows: int = 65_536,
    ) -> TrialHandle:
        """Start a trial: its row is committed now with status ``running`` and this process as writer.

        `trial_index` is the 1-based position in a protocol (None outside one); `initial_rows`
        presizes the series buffers (they grow when needed).
        """
        row = TrialRow(
            benchmark=benchmark, assist=assist, trainee=trainee, seed=seed, scene=scene, trial_index=trial_index, synthetic=synthetic
        )
        self._require_subject(session_id, subject_id)
        recording = TrialRecording(columns, initial_rows=initial_rows)
        with self._write() as db:
            cursor = db.execute(
                f"INSERT INTO trials ({_ROW_COLUMNS}, status, started_unix_s, writer_host, writer_pid, writer_identity)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 'running', ?, ?, ?, ?)",
                (*_row_values(session_id, subject_id, row), recording.started_unix_s, self._host, os.getpid(), self._identity),
            )
        return TrialHandle(self, _row_id(cursor), recording)

    def add_finished(
        self, session_id: int, subject_id: int | None, row: TrialRow, finished: FinishedTrial, *, key: str | None = None
    ) -> int | None:
        """Store a trial finished elsewhere (a worker) whole, in one transaction; its id.

        The writer is the process that recorded it. None, and nothing written, when `key` already has
        a final trial in the store (complete, not aborted): a trial of a key is stored at most once
        as final, also when two drivers race (a unique index holds it).
        """
        self._require_subject(session_id, subject_id)
        with self._write() as db:
            cursor = db.execute(
                f"INSERT INTO trials ({_ROW_COLUMNS}, status, outcome, summary_json, n_rows, started_unix_s, ended_unix_s,"
                " writer_host, writer_pid, trial_key)"
                " SELECT ?, ?, ?, ?, ?, ?, ?, ?, ?, 'complete', ?, ?, ?, ?, ?, ?, ?, ?"
                f" WHERE NOT EXISTS (SELECT 1 FROM trials WHERE trial_key = ? AND {_FINAL})",
                (
                    *_row_values(session_id, subject_id, row),
                    finished.outcome,
                    finished.summary_json,
                    finished.n_rows,
                    finished.started_unix_s,
                    finished.ended_unix_s,
                    finished.writer_host,
                    finished.writer_pid,
                    key,
                    key,
                ),
            )
            if cursor.rowcount == 0:
                return None
            trial_id = _row_id(cursor)
            _insert_contents(db, trial_id, finished)
        return trial_id

    def add_failed(self, session_id: int, subject_id: int | None, row: TrialRow, *, key: str | None, reason: str) -> int:
        """Store a trial that could not be run (an exception in a worker): status ``failed``, `reason` its note; its id."""
        if not reason:
            raise StoreError("a failed trial needs a reason")
        self._require_subject(session_id, subject_id)
        now = time.time()
        with self._write() as db:
            cursor = db.execute(
                f"INSERT INTO trials ({_ROW_COLUMNS}, status, status_note, started_unix_s, ended_unix_s, writer_host, writer_pid,"
                " trial_key) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 'failed', ?, ?, ?, ?, ?, ?)",
                (*_row_values(session_id, subject_id, row), reason, now, now, self._host, os.getpid(), key),
            )
        return _row_id(cursor)

    def keyed(self, session_id: int) -> dict[str, KeyState]:
        """The session's keyed trials: key -> ``final``, else the state of its latest trial (``aborted``, ``failed``).

        A key missing here has no trial yet; one that is not ``final`` is run again by a resume.
        """
        self._require_session(session_id)
        rows = self._read(
            "SELECT trial_key, status, outcome FROM trials"
            " WHERE session_id = ? AND trial_key IS NOT NULL AND status IN ('complete', 'failed') ORDER BY trial_id",
            (session_id,),
        )
        states: dict[str, KeyState] = {}
        for row in rows:
            if states.get(row["trial_key"]) != "final":
                states[row["trial_key"]] = "failed" if row["status"] == "failed" else "aborted" if row["outcome"] == "aborted" else "final"
        return states

    # --- reading ---------------------------------------------------------------------------------

    def sessions(self) -> list[SessionRecord]:
        rows = self._read("SELECT * FROM sessions ORDER BY session_id")
        return [_session_record(row) for row in rows]

    def subjects(self, session_id: int) -> list[SubjectRecord]:
        self._require_session(session_id)
        rows = self._read("SELECT * FROM subjects WHERE session_id = ? ORDER BY subject_id", (session_id,))
        return [
            SubjectRecord(
                subject_id=row["subject_id"],
                session_id=row["session_id"],
                name=row["name"],
                group=row["group_name"],
                parameters=json.loads(row["parameters_json"]),
            )
            for row in rows
        ]

    def trials(
        self,
        *,
        session_id: int | None = None,
        subject_id: int | None = None,
        benchmark: int | None = None,
        assist: bool | None = None,
        group: SubjectGroup | None = None,
        status: TrialStatus | None = "complete",
    ) -> list[TrialRecord]:
        """Trials matching every filter given (None: any), by trial id; by default complete ones only."""
        if status is not None:
            _require_choice("trial status", status, get_args(TrialStatus))
        filters = {
            "t.session_id": session_id,
            "t.subject_id": subject_id,
            "t.benchmark": benchmark,
            "t.assist": assist,
            "j.group_name": group,
            "t.status": status,
        }
        given = {column: value for column, value in filters.items() if value is not None}
        where = " AND ".join(f"{column} = ?" for column in given) or "1"
        rows = self._read(f"{_TRIAL_QUERY} WHERE {where} ORDER BY t.trial_id", tuple(given.values()))
        return [_trial_record(row) for row in rows]

    def trial(self, trial_id: int) -> TrialRecord:
        rows = self._read(f"{_TRIAL_QUERY} WHERE t.trial_id = ?", (trial_id,))
        if not rows:
            raise StoreError(f"no trial {trial_id} in the trial store {self.folder}")
        return _trial_record(rows[0])

    def series(self, trial_id: int, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """A complete trial's series by column, in recording order: (n,) for width 1, else (n, width).

        Label columns come back as str arrays. `names` picks columns (default all).
        """
        record = self.trial(trial_id)
        if record.status != "complete" or record.n_rows is None:
            raise StoreError(f"trial {trial_id} is {record.status}; only complete trials have a series")
        listed = self._read("SELECT name FROM series WHERE trial_id = ? ORDER BY position", (trial_id,))
        available = [row["name"] for row in listed]
        wanted = available if names is None else list(names)
        for name in wanted:
            if name not in available:
                raise UnknownNameError("series column", name, available)
        rows = self._read(  # only the BLOBs asked for are read
            f"SELECT name, kind, width, labels_json, data FROM series"
            f" WHERE trial_id = ? AND name IN ({', '.join('?' * len(wanted))}) ORDER BY position",
            (trial_id, *wanted),
        )
        arrays = {}
        for row in rows:
            values = _decode_column(row["data"], _DTYPES[row["kind"]], row["width"], record.n_rows)
            if row["kind"] == "label":
                values = np.array(json.loads(row["labels_json"]), dtype=str)[values]
            arrays[row["name"]] = values
        return arrays

    def events(self, trial_id: int) -> list[TrialEvent]:
        self.trial(trial_id)
        rows = self._read("SELECT t_s, kind, data_json FROM events WHERE trial_id = ? ORDER BY seq", (trial_id,))
        return [TrialEvent(t_s=row["t_s"], kind=row["kind"], data=json.loads(row["data_json"])) for row in rows]

    def rate_workload(self, trial_id: int, rating: WorkloadRating, *, rater: str, synthetic: bool = False) -> None:
        """The workload rating of a complete trial, once: an :class:`OwsRating` or a :class:`TlxRating`.

        `rater` says who rated (a page's client id; ``model`` for a modelled rating, `synthetic` True).
        One transaction: the ``workload_ratings`` row, the summary's ``workload`` (the OWS rating or
        the raw TLX; the report and other readers read it), ``workload_scale`` and
        ``workload_synthetic``, and the metrics (``workload_ows``; ``workload_tlx_raw``,
        ``workload_tlx_weighted`` with weights, ``workload_tlx.<subscale>``). A trial already rated
        (another tab, another process) keeps its first rating: the insert is refused by the table's
        key and an :class:`AlreadyRatedError` says so.
        """
        if not isinstance(rating, (OwsRating, TlxRating)):
            raise StoreError(f"a workload rating is an OwsRating or a TlxRating (twinscope.app.trials.workload_scales), got {rating!r}")
        if not isinstance(rater, str) or not rater:
            raise StoreError(f"rater names who rated the trial (a client id, or 'model'), got {rater!r}")
        table = rating.as_table()
        weighted = rating.weighted if isinstance(rating, TlxRating) else None
        with self._write() as db:
            row = db.execute("SELECT status, summary_json FROM trials WHERE trial_id = ?", (trial_id,)).fetchone()
            if row is None:
                raise StoreError(f"no trial {trial_id} in the trial store {self.folder}")
            if row["status"] != "complete":
                raise StoreError(f"trial {trial_id} is {row['status']}; only a complete trial can be rated")
            inserted = db.execute(
                "INSERT INTO workload_ratings VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (trial_id) DO NOTHING",
                (trial_id, rating.scale, json.dumps(table), rating.workload, weighted, bool(synthetic), time.time(), rater),
            )
            if inserted.rowcount != 1:
                first = db.execute(
                    "SELECT scale, workload, rater, rated_unix_s FROM workload_ratings WHERE trial_id = ?", (trial_id,)
                ).fetchone()
                when = time.strftime("%H:%M:%S", time.localtime(first["rated_unix_s"]))
                raise AlreadyRatedError(
                    f"trial {trial_id} was already rated ({first['scale']}, workload {first['workload']:g}, by {first['rater']} at {when});"
                    " a trial keeps its first rating, this one was not stored"
                )
            summary = json.loads(row["summary_json"] or "{}")
            summary.update(workload=rating.workload, workload_scale=rating.scale, workload_synthetic=bool(synthetic))
            db.execute("UPDATE trials SET summary_json = ? WHERE trial_id = ?", (json.dumps(summary), trial_id))
            db.executemany("INSERT OR REPLACE INTO metrics VALUES (?, ?, ?)", [(trial_id, *item) for item in rating.metrics().items()])

    def workload_rating(self, trial_id: int) -> StoredRating | None:
        """A trial's stored workload rating, None if it has none."""
        self.trial(trial_id)
        rows = self._read("SELECT * FROM workload_ratings WHERE trial_id = ?", (trial_id,))
        return _stored_rating(rows[0]) if rows else None

    def workload_ratings(self, session_id: int) -> dict[int, StoredRating]:
        """The workload ratings of a session's trials, by trial id."""
        self._require_session(session_id)
        rows = self._read(
            "SELECT w.* FROM workload_ratings w JOIN trials t USING (trial_id) WHERE t.session_id = ? ORDER BY trial_id", (session_id,)
        )
        return {row["trial_id"]: _stored_rating(row) for row in rows}

    def metrics(self, trial_id: int) -> dict[str, float]:
        """Metrics by name (NaN stored as NULL reads back as NaN)."""
        self.trial(trial_id)
        rows = self._read("SELECT name, value FROM metrics WHERE trial_id = ? ORDER BY name", (trial_id,))
        return {row["name"]: math.nan if row["value"] is None else row["value"] for row in rows}

    def integrity_check(self) -> bool:
        """SQLite's integrity check says "ok" and no foreign key dangles."""
        return [tuple(row) for row in self._read("PRAGMA integrity_check")] == [("ok",)] and not self._read("PRAGMA foreign_key_check")

    # --- internals -------------------------------------------------------------------------------

    def _connection(self) -> sqlite3.Connection:
        if os.getpid() != self._owner_pid:
            raise StoreError(f"this TrialStore was opened by process {self._owner_pid}; open the store again here")
        return self._db

    def _read(self, sql: str, parameters: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
        try:
            return self._connection().execute(sql, parameters).fetchall()
        except sqlite3.Error as exc:
            raise StoreError(f"trial store {self.database_path}: {exc}") from exc

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One ``BEGIN IMMEDIATE`` transaction; rolled back on any exception."""
        db = self._connection()
        try:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                raise
        except sqlite3.Error as exc:
            raise StoreError(f"trial store {self.database_path}: {exc}") from exc

    def _require_session(self, session_id: int) -> None:
        if not self._read("SELECT 1 FROM sessions WHERE session_id = ?", (session_id,)):
            raise StoreError(f"no session {session_id} in the trial store {self.folder}")

    def _require_subject(self, session_id: int, subject_id: int | None) -> None:
        """The session exists, and the subject (if any) is one of its subjects."""
        self._require_session(session_id)
        if subject_id is None:
            return
        owner = self._read("SELECT session_id FROM subjects WHERE subject_id = ?", (subject_id,))
        if not owner:
            raise StoreError(f"no subject {subject_id} in the trial store {self.folder}")
        if owner[0]["session_id"] != session_id:
            raise StoreError(f"subject {subject_id} belongs to session {owner[0]['session_id']}, not {session_id}")

    def _mark_incomplete(self, trial_id: int, note: str, ended_unix_s: float | None) -> None:
        """A running trial becomes incomplete (a trial that is no longer running is left as it is)."""
        with self._write() as db:
            db.execute(
                "UPDATE trials SET status = 'incomplete', status_note = ?, ended_unix_s = ? WHERE trial_id = ? AND status = 'running'",
                (note, ended_unix_s, trial_id),
            )

    def _mark_dead_writers(self) -> tuple[int, ...]:
        running = self._read(
            "SELECT trial_id, writer_pid, writer_identity FROM trials WHERE status = 'running' AND writer_host = ?",
            (self._host,),
        )
        dead = [row for row in running if not _writer_alive(row["writer_pid"], row["writer_identity"])]
        for row in dead:  # when the writer died is unknown: ended_unix_s stays empty
            note = f"writer process {row['writer_pid']} on {self._host} ended before the trial finished"
            self._mark_incomplete(row["trial_id"], note, ended_unix_s=None)
        return tuple(row["trial_id"] for row in dead)


_ROW_COLUMNS = "session_id, subject_id, benchmark, assist, trainee, seed, scene, trial_index, synthetic"


def _row_values(session_id: int, subject_id: int | None, row: TrialRow) -> tuple[Any, ...]:
    """The values of :data:`_ROW_COLUMNS`."""
    return (session_id, subject_id, row.benchmark, bool(row.assist), row.trainee, row.seed, row.scene, row.trial_index, bool(row.synthetic))


def _row_id(cursor: sqlite3.Cursor) -> int:
    assert cursor.lastrowid is not None  # an INSERT into a rowid table always sets it
    return cursor.lastrowid


def _prepare_database(db: sqlite3.Connection, database: Path) -> None:
    """Check that `database` is an empty file or a twinscope store this code can read, then set it up.

    The checks only read, so a refused file is left as it was. Several processes may set up one new
    store at the same time: the schema is created once, inside a write transaction.
    """
    try:  # one statement, so one consistent snapshot while another process may be creating the schema
        version, application_id, n_objects = db.execute(
            "SELECT (SELECT user_version FROM pragma_user_version),"
            " (SELECT application_id FROM pragma_application_id), (SELECT count(*) FROM sqlite_schema)"
        ).fetchone()
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{database} is not a twinscope trial store: {exc}") from exc
    if n_objects and application_id != APPLICATION_ID:
        raise StoreError(f"{database} is an SQLite database of another program, not a twinscope trial store")
    if version > SCHEMA_VERSION:
        raise StoreError(
            f"the trial store {database} has schema version {version}, newer than version {SCHEMA_VERSION}"
            " that this twinscope reads; use a newer twinscope or another store folder"
        )
    try:
        _switch_to_wal(db)
        db.execute("PRAGMA synchronous = FULL")
        db.execute("PRAGMA foreign_keys = ON")
        if 0 < version < SCHEMA_VERSION:
            _migrate(db)
        if version == 0:
            db.execute("BEGIN IMMEDIATE")
            try:
                if db.execute("PRAGMA user_version").fetchone()[0] == 0:  # not created meanwhile by another process
                    for statement in _SCHEMA.split(";"):
                        if statement.strip():
                            db.execute(statement)
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
    except sqlite3.Error as exc:
        raise StoreError(f"cannot set up the trial store {database}: {exc}") from exc


_REBUILT_TABLES = ("trials", "sessions")  # CHECKs changed since version 1 ('aborted', 'failed'); a column with a CHECK (4)


def _migrate(db: sqlite3.Connection) -> None:
    """An older store -> :data:`SCHEMA_VERSION`, in one transaction: a crash leaves the old store as it was.

    The target is ``_SCHEMA`` itself (built in memory to read it). A table the old store lacks is
    created. SQLite cannot change a CHECK in place, so each table of :data:`_REBUILT_TABLES` is
    rebuilt (created anew, its rows copied, new columns at their defaults, the old one dropped, the
    new one renamed) with foreign keys off while it runs; every other table gains the columns it
    lacks (``ALTER TABLE ADD COLUMN``, NULL in the old rows); then the missing indexes are created
    and the foreign keys checked.
    """
    with closing(sqlite3.connect(":memory:")) as target:
        target.executescript(_SCHEMA)
        tables = dict(target.execute("SELECT name, sql FROM sqlite_schema WHERE type = 'table'").fetchall())
        indexes = dict(target.execute("SELECT name, sql FROM sqlite_schema WHERE type = 'index' AND sql IS NOT NULL").fetchall())
        columns = {table: target.execute(f"PRAGMA table_info({table})").fetchall() for table in tables}
    db.execute("PRAGMA foreign_keys = OFF")  # a no-op inside a transaction: set before it begins
    db.execute("BEGIN IMMEDIATE")
    try:
        if db.execute("PRAGMA user_version").fetchone()[0] < SCHEMA_VERSION:  # not migrated meanwhile by another process
            for table, sql in tables.items():
                have = [row[1] for row in db.execute(f"PRAGMA table_info({table})")]
                if not have:
                    db.execute(sql)
                elif table in _REBUILT_TABLES:
                    kept = ", ".join(have)
                    db.execute(sql.replace(f"CREATE TABLE {table}", f"CREATE TABLE {table}_new", 1))
                    db.execute(f"INSERT INTO {table}_new ({kept}) SELECT {kept} FROM {table}")
                    db.execute(f"DROP TABLE {table}")
                    db.execute(f"ALTER TABLE {table}_new RENAME TO {table}")
                else:
                    for _, name, kind, *_ in columns[table]:
                        if name not in have:
                            db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {kind}")
            present = {row[0] for row in db.execute("SELECT name FROM sqlite_schema WHERE type = 'index'")}
            for name, sql in indexes.items():
                if name not in present:
                    db.execute(sql)
            if db.execute("PRAGMA foreign_key_check").fetchall():
                raise sqlite3.IntegrityError("the migrated store fails its foreign-key check")
            db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        db.execute("COMMIT")
    except BaseException:
        db.execute("ROLLBACK")
        raise
    finally:
        db.execute("PRAGMA foreign_keys = ON")


def _switch_to_wal(db: sqlite3.Connection) -> None:
    """``PRAGMA journal_mode = WAL``, retried: SQLite does not apply the busy timeout to it."""
    deadline = time.monotonic() + BUSY_TIMEOUT_S
    while True:
        try:
            db.execute("PRAGMA journal_mode = WAL")
            return
        except sqlite3.OperationalError as exc:
            if exc.sqlite_errorcode & 0xFF not in (sqlite3.SQLITE_BUSY, sqlite3.SQLITE_LOCKED) or time.monotonic() > deadline:
                raise
            time.sleep(0.01)
