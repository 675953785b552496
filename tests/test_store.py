"""Trial store: round trips, filters, refusals that leave files untouched, concurrent writers, kills."""

from __future__ import annotations

import multiprocessing
import os
import pickle
import shutil
import signal
import sqlite3
import subprocess
import sys
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from twinscope.app.trials.store import (
    APPLICATION_ID,
    DATABASE_NAME,
    SCHEMA_VERSION,
    FinishedTrial,
    SeriesColumn,
    SeriesRecorder,
    StoreError,
    TrialHandle,
    TrialRecording,
    TrialRow,
    TrialStore,
)
from twinscope.app.trials.workload_scales import OwsRating, TlxRating, TlxWeights
from twinscope.twin.errors import TwinscopeError, UnknownNameError

COLUMNS = (
    SeriesColumn(name="t", kind="float64"),
    SeriesColumn(name="tcp_pose", width=7),
    SeriesColumn(name="gripper_angle"),
    SeriesColumn(name="sct_state", kind="label"),
    SeriesColumn(name="rendered_wrench", width=6),
)
STATES = ("init_state", "start_state", "close_to_ring", "ring_grasped", "transition_with_spline")


def make_rows(seed: int, n_rows: int) -> list[dict[str, Any]]:
    """Rows of a made-up trial at 1 kHz, the same for the same seed."""
    rng = np.random.default_rng(seed)
    pose = rng.standard_normal((n_rows, 7))
    wrench = rng.standard_normal((n_rows, 6))
    grip = rng.uniform(0.002, 0.21, n_rows)
    state = rng.integers(0, len(STATES), n_rows)
    return [
        {
            "t": 1e-3 * (i + 1),
            "tcp_pose": pose[i],
            "gripper_angle": float(grip[i]),
            "sct_state": STATES[state[i]],
            "rendered_wrench": wrench[i],
        }
        for i in range(n_rows)
    ]


def expected_series(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """What the store must give back: each column in its stored precision."""
    return {
        "t": np.array([row["t"] for row in rows], dtype=np.float64),
        "tcp_pose": np.array([row["tcp_pose"] for row in rows], dtype=np.float32).reshape(-1, 7),
        "gripper_angle": np.array([row["gripper_angle"] for row in rows], dtype=np.float32),
        "sct_state": np.array([row["sct_state"] for row in rows], dtype=str),
        "rendered_wrench": np.array([row["rendered_wrench"] for row in rows], dtype=np.float32).reshape(-1, 6),
    }


def assert_series_equal(actual: dict[str, np.ndarray], expected: dict[str, np.ndarray]) -> None:
    assert list(actual) == list(expected)
    for name, values in expected.items():
        assert actual[name].dtype.kind == values.dtype.kind, name
        assert actual[name].shape == values.shape, name
        np.testing.assert_array_equal(actual[name], values, err_msg=name)


TRIAL = {"benchmark": 2, "assist": True, "trainee": "novice", "seed": 0, "scene": "dlr", "trial_index": None}


def begin(store: TrialStore, session_id: int, subject_id: int | None = None, **fields: Any) -> TrialHandle:
    """Begin a synthetic trial with the `COLUMNS` series; `fields` override the `TRIAL` settings."""
    settings: dict[str, Any] = {**TRIAL, "synthetic": True, "columns": COLUMNS} | fields
    return store.begin_trial(session_id, subject_id, **settings)


def write_trial(store: TrialStore, session_id: int, subject_id: int | None, seed: int, n_rows: int, **fields: Any) -> int:
    """One complete trial with `make_rows(seed, n_rows)`, two events and metrics derived from the seed."""
    with begin(store, session_id, subject_id, seed=seed, **fields) as trial:
        for row in make_rows(seed, n_rows):
            trial.series.record(**row)
        trial.event(0.001, "state", {"to": "start_state"})
        trial.event(n_rows * 1e-3, "outcome", {"seed": seed})
        trial.finish("placed", {"seed": seed, "duration_s": n_rows * 1e-3}, {"force_integral_Ns": seed + 0.5})
    return trial.trial_id


def assert_trial_whole(store: TrialStore, trial_id: int, seed: int, n_rows: int) -> None:
    record = store.trial(trial_id)
    assert (record.status, record.outcome, record.n_rows, record.seed) == ("complete", "placed", n_rows, seed)
    assert record.summary == {"seed": seed, "duration_s": n_rows * 1e-3}
    assert_series_equal(store.series(trial_id), expected_series(make_rows(seed, n_rows)))
    assert [(e.kind, e.data) for e in store.events(trial_id)] == [
        ("state", {"to": "start_state"}),
        ("outcome", {"seed": seed}),
    ]
    assert store.metrics(trial_id) == {"force_integral_Ns": seed + 0.5}


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


@pytest.fixture
def store(tmp_path: Path) -> Any:
    with TrialStore.open(tmp_path / "store") as opened:
        yield opened


# --- round trips -------------------------------------------------------------------------------


def test_a_trial_reads_back_exactly(store: TrialStore) -> None:
    session = store.create_session("pilot", "simulated")
    subject = store.add_subject(session, "S01", "test", {"speed_m_s": np.float64(0.02), "tremor_hz": [8, 12]})
    rows = make_rows(seed=3, n_rows=1500)
    with begin(
        store,
        session,
        subject,
        benchmark=1,
        assist=False,
        trainee="intermediate",
        seed=3,
        trial_index=5,
        initial_rows=64,  # grows five times
    ) as trial:
        for row in rows:
            trial.series.record(**row)
        np.testing.assert_array_equal(trial.series.array("tcp_pose"), expected_series(rows)["tcp_pose"])
        trial.event(0.2, "state", {"from": "init_state", "to": "start_state", "fired_by": {"d < 0.03": 0.021}})
        trial.event(0.9, "failure", {"kind": "grasp_failure"})
        trial.finish(
            "timeout",
            {"duration_s": 1.5, "skills": {"pick": {"force_sum": np.float32(2.5)}}, "states": [["init_state", 0.0]]},
            {"force_integral_Ns": np.float64(0.75), "rcm_error_max_mm": float("nan")},
        )

    record = store.trial(trial.trial_id)
    assert (record.session_label, record.source, record.subject_name, record.group) == (
        "pilot",
        "simulated",
        "S01",
        "test",
    )
    assert (record.benchmark, record.assist, record.trainee, record.seed, record.scene) == (
        1,
        False,
        "intermediate",
        3,
        "dlr",
    )
    assert (record.trial_index, record.synthetic, record.status, record.outcome, record.n_rows) == (
        5,
        True,
        "complete",
        "timeout",
        1500,
    )
    assert record.summary == {
        "duration_s": 1.5,
        "skills": {"pick": {"force_sum": 2.5}},
        "states": [["init_state", 0.0]],
    }
    assert record.ended_unix_s is not None and record.ended_unix_s >= record.started_unix_s
    assert_series_equal(store.series(trial.trial_id), expected_series(rows))
    events = store.events(trial.trial_id)
    assert [(e.t_s, e.kind) for e in events] == [(0.2, "state"), (0.9, "failure")]
    assert events[0].data["fired_by"] == {"d < 0.03": 0.021}
    metrics = store.metrics(trial.trial_id)
    assert metrics["force_integral_Ns"] == 0.75 and np.isnan(metrics["rcm_error_max_mm"])
    assert store.subjects(session)[0].parameters == {"speed_m_s": 0.02, "tremor_hz": [8, 12]}
    assert store.integrity_check()


def test_series_columns_are_read_by_name(store: TrialStore) -> None:
    session = store.create_session("pick", "simulated")
    trial_id = write_trial(store, session, None, seed=1, n_rows=200)
    picked = store.series(trial_id, names=["sct_state", "t"])
    assert list(picked) == ["t", "sct_state"]  # recording order
    np.testing.assert_array_equal(picked["sct_state"], expected_series(make_rows(1, 200))["sct_state"])
    with pytest.raises(UnknownNameError, match="unknown series column 'tcp_pos'; valid series columns are: t, tcp_pose"):
        store.series(trial_id, names=["tcp_pos"])


def test_empty_trial_and_special_values_round_trip(store: TrialStore) -> None:
    session = store.create_session("edge", "browser")
    columns = (
        SeriesColumn(name="t", kind="float64"),
        SeriesColumn(name="force", width=3),
        SeriesColumn(name="state", kind="label"),
    )
    with begin(store, session, trainee="visitor", seed=None, synthetic=False, columns=columns) as empty:
        empty.finish("invalid", {}, {})
    assert {name: values.shape for name, values in store.series(empty.trial_id).items()} == {
        "t": (0,),
        "force": (0, 3),
        "state": (0,),
    }
    special = [np.nan, np.inf, -np.inf, -0.0, 1e-45, 3.4e38]
    with begin(store, session, trainee="visitor", seed=None, synthetic=False, columns=columns) as trial:
        for i, value in enumerate(special):
            trial.series.record(t=1e9 + i * 1e-3, force=(value, -value, i), state="é ünïcode" if i % 2 else "")
        trial.finish("placed", {}, {})
    series = store.series(trial.trial_id)
    np.testing.assert_array_equal(series["t"], 1e9 + np.arange(6) * 1e-3)  # float64 keeps sub-ms at 1e9 s
    stored = np.array([[v, -v, i] for i, v in enumerate(special)], dtype=np.float32)
    assert series["force"].tobytes() == stored.tobytes()  # bit for bit: NaN, signed zero, subnormal
    assert list(series["state"]) == ["", "é ünïcode"] * 3


def test_several_trials_are_listed_and_filtered(store: TrialStore) -> None:
    study = store.create_session("study", "simulated")
    logs = store.create_session("human logs", "human_log")
    test_subject = store.add_subject(study, "S1", "test", {})
    control_subject = store.add_subject(study, "S2", "control", {})
    ids = {
        (subject, benchmark, index): write_trial(
            store,
            study,
            subject,
            seed=10 * benchmark + index,
            n_rows=50,
            benchmark=benchmark,
            assist=index in (2, 3, 4) and subject == test_subject,
            trial_index=index,
        )
        for subject in (test_subject, control_subject)
        for benchmark in (1, 2)
        for index in (1, 2, 3, 4, 5)
    }
    vp3 = store.add_subject(logs, "VP3", "test", {})
    human = write_trial(store, logs, vp3, seed=7, n_rows=20, trainee="VP3", synthetic=False, trial_index=1)
    with begin(store, study, test_subject, benchmark=1, trial_index=1) as broken:
        broken.abandon("ring fell off the table")

    assert [t.trial_id for t in store.trials()] == sorted([*ids.values(), human])
    assert [t.trial_id for t in store.trials(session_id=logs)] == [human]
    test_group = store.trials(session_id=study, group="test", benchmark=2)
    assert [(t.subject_name, t.trial_index, t.assist) for t in test_group] == [
        ("S1", 1, False),
        ("S1", 2, True),
        ("S1", 3, True),
        ("S1", 4, True),
        ("S1", 5, False),
    ]
    assert len(store.trials(group="control", assist=True)) == 0
    assert [t.trial_id for t in store.trials(subject_id=control_subject, benchmark=1)] == [
        ids[(control_subject, 1, i)] for i in range(1, 6)
    ]
    incomplete = store.trials(status="incomplete")
    assert [(t.trial_id, t.status_note, t.outcome, t.summary) for t in incomplete] == [
        (broken.trial_id, "ring fell off the table", None, None)
    ]
    assert len(store.trials(status=None)) == len(ids) + 2
    for (_, benchmark, index), trial_id in ids.items():
        assert_trial_whole(store, trial_id, seed=10 * benchmark + index, n_rows=50)
    assert [s.label for s in store.sessions()] == ["study", "human logs"]
    assert [(s.name, s.group) for s in store.subjects(study)] == [("S1", "test"), ("S2", "control")]


# --- bad input ---------------------------------------------------------------------------------


def test_bad_rows_are_refused_with_the_column_named(store: TrialStore) -> None:
    session = store.create_session("rows", "simulated")
    trial = begin(store, session)
    good = make_rows(0, 1)[0]
    with pytest.raises(UnknownNameError, match="unknown series column 'tcp_pos'"):
        trial.series.record(**(good | {"tcp_pos": good["tcp_pose"]}))
    with pytest.raises(StoreError, match="missing: gripper_angle"):
        trial.series.record(**{k: v for k, v in good.items() if k != "gripper_angle"})
    with pytest.raises(StoreError, match="series column 'tcp_pose' in row 0: 6 values for width 7"):
        trial.series.record(**(good | {"tcp_pose": good["tcp_pose"][:6]}))
    with pytest.raises(StoreError, match="series column 'rendered_wrench' in row 0"):
        trial.series.record(**(good | {"rendered_wrench": 0.0}))  # a scalar would broadcast silently
    with pytest.raises(StoreError, match="series column 'sct_state' in row 0: label column needs a str"):
        trial.series.record(**(good | {"sct_state": 3}))
    assert trial.series.n_rows == 0
    trial.series.record(**good)
    with pytest.raises(StoreError, match="outcome 'done' is not valid; valid values are: 'placed', 'timeout', 'invalid'"):
        trial.finish("done", {}, {})  # type: ignore[arg-type]
    with pytest.raises(StoreError, match="metric 'force' is not a number"):
        trial.finish("placed", {}, {"force": "big"})  # type: ignore[dict-item]
    with pytest.raises(StoreError, match=r"trial summary: object <object object at .*> is not JSON serialisable"):
        trial.finish("placed", {"twin": object()}, {})
    trial.finish("placed", {}, {})  # the refusals above changed nothing
    assert store.trial(trial.trial_id).n_rows == 1
    with pytest.raises(StoreError, match="finished or abandoned"):
        trial.finish("placed", {}, {})
    with pytest.raises(StoreError, match="series is closed"):
        trial.series.record(**good)


@pytest.mark.parametrize(
    ("column", "message"),
    [
        ({"name": "tcp pose", "width": 7}, "'tcp pose' is not a Python identifier"),
        ({"name": "f", "width": 0}, "width 0 of series column 'f' is not valid; it must be at least 1"),
        ({"name": "state", "width": 2, "kind": "label"}, "width 2 of series column 'state' is not valid; it must be 1"),
        (
            {"name": "f", "kind": "float16"},
            "kind of series column 'f' 'float16' is not valid; valid values are: 'float32', 'float64', 'label'",
        ),
    ],
)
def test_bad_columns_are_refused(column: dict[str, Any], message: str) -> None:
    with pytest.raises(StoreError, match=message):
        SeriesColumn(**column)


def test_repeated_column_names_are_refused() -> None:
    with pytest.raises(StoreError, match="repeated: t"):
        SeriesRecorder((SeriesColumn(name="t"), SeriesColumn(name="x"), SeriesColumn(name="t", kind="float64")))


def test_bad_choices_and_ids_are_refused(store: TrialStore) -> None:
    with pytest.raises(StoreError, match="session source 'lab' is not valid; valid values are: 'simulated', 'human_log', 'browser'"):
        store.create_session("x", "lab")  # type: ignore[arg-type]
    one = store.create_session("one", "simulated")
    two = store.create_session("two", "simulated")
    with pytest.raises(StoreError, match="subject group 'treatment' is not valid; valid values are: 'test', 'control', None"):
        store.add_subject(one, "S1", "treatment", {})  # type: ignore[arg-type]
    subject = store.add_subject(one, "S1", "test", {})
    with pytest.raises(StoreError, match="session 1 already has a subject named 'S1'"):
        store.add_subject(one, "S1", "control", {})
    with pytest.raises(StoreError, match="no session 9 in the trial store"):
        store.add_subject(9, "S9", None, {})
    with pytest.raises(StoreError, match="benchmark 3 is not valid; valid values are: 1, 2"):
        begin(store, one, subject, benchmark=3)
    with pytest.raises(StoreError, match=f"subject {subject} belongs to session {one}, not {two}"):
        begin(store, two, subject)
    with pytest.raises(StoreError, match="trial_index 0 must be at least 1"):
        begin(store, one, subject, trial_index=0)
    with pytest.raises(StoreError, match="no trial 5 in the trial store"):
        store.series(5)
    with pytest.raises(StoreError, match="trial status 'done' is not valid"):
        store.trials(status="done")  # type: ignore[arg-type]
    assert store.trials(status=None) == []  # nothing was half-created


def test_a_trial_left_by_an_exception_is_incomplete_with_the_reason(store: TrialStore) -> None:
    session = store.create_session("oops", "simulated")
    with pytest.raises(RuntimeError, match="physics exploded"), begin(store, session, benchmark=1) as trial:
        trial.series.record(**make_rows(0, 1)[0])
        raise RuntimeError("physics exploded")
    record = store.trial(trial.trial_id)
    assert (record.status, record.status_note) == ("incomplete", "RuntimeError: physics exploded")
    with pytest.raises(StoreError, match=f"trial {trial.trial_id} is incomplete; only complete trials have a series"):
        store.series(trial.trial_id)


def _new_schema_store(folder: Path) -> None:
    with TrialStore.open(folder) as store:
        write_trial(store, store.create_session("old", "simulated"), None, seed=0, n_rows=100)
    with closing(sqlite3.connect(folder / DATABASE_NAME)) as db:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")


def _other_program_database(folder: Path) -> None:
    folder.mkdir()
    with closing(sqlite3.connect(folder / DATABASE_NAME)) as db:
        db.execute("CREATE TABLE notes (text TEXT)")
        db.execute("INSERT INTO notes VALUES ('mine')")
        db.commit()


def _not_a_database(folder: Path) -> None:
    folder.mkdir()
    (folder / DATABASE_NAME).write_bytes(b"these are not the trials you are looking for\n" * 200)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            _new_schema_store,
            f"has schema version {SCHEMA_VERSION + 1}, newer than version {SCHEMA_VERSION} that this twinscope reads",
        ),
        (_other_program_database, "is an SQLite database of another program, not a twinscope trial store"),
        (_not_a_database, "is not a twinscope trial store: file is not a database"),
    ],
)
def test_a_foreign_store_file_is_refused_and_left_byte_identical(tmp_path: Path, make: Any, message: str) -> None:
    folder = tmp_path / "store"
    make(folder)
    before = folder_bytes(folder)
    with pytest.raises(StoreError) as refused:
        TrialStore.open(folder)
    text = str(refused.value)
    assert message in text and str(folder / DATABASE_NAME) in text and "\n" not in text
    assert folder_bytes(folder) == before


def test_a_store_path_that_is_a_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_text("subject,trial\n")
    with pytest.raises(StoreError, match=f"trial store path {path} is not a folder"):
        TrialStore.open(path)
    with pytest.raises(StoreError, match=f"cannot create the trial store folder {path / 'store'}: Not a directory"):
        TrialStore.open(path / "store")
    assert path.read_text() == "subject,trial\n"


# Opens the store in argv[1] and prints the refusal: run in a process that sees the folder read-only.
_OPEN_STORE = """
import sys
from twinscope.app.trials.store import StoreError, TrialStore
try:
    TrialStore.open(sys.argv[1]).close()
except StoreError as exc:
    print(exc)
    sys.exit(3)
"""
# In a private mount namespace: the folder bind-mounted onto itself read-only, then the command after it.
_READ_ONLY_MOUNT = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" && shift && exec "$@"'


def _through_a_read_only_mount(folder: Path) -> subprocess.CompletedProcess[str]:
    """Open the store in `folder` seen through a read-only mount, where root too cannot write.

    Root makes the mount namespace itself; any other user makes it in a user namespace where it is
    root (``unshare --map-root-user``). Skips where neither is permitted (a container without them).
    """
    namespace = ["--mount", "--propagation", "private"] if os.geteuid() == 0 else ["--user", "--map-root-user", "--mount"]
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("a read-only mount needs util-linux's unshare and mount")
    probe = subprocess.run(["unshare", *namespace, "--", "sh", "-c", _READ_ONLY_MOUNT, "sh", str(folder), "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no private read-only mount here: {probe.stderr.decode().strip()}")
    command = [sys.executable, "-c", _OPEN_STORE, str(folder)]
    return subprocess.run(
        ["unshare", *namespace, "--", "sh", "-c", _READ_ONLY_MOUNT, "sh", str(folder), *command], capture_output=True, text=True
    )


def test_a_read_only_store_folder_is_refused_untouched(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    with TrialStore.open(folder) as store:
        write_trial(store, store.create_session("s", "simulated"), None, seed=0, n_rows=10)
    before = folder_bytes(folder)
    opened = _through_a_read_only_mount(folder)
    assert (opened.returncode, opened.stdout, opened.stderr) == (3, f"trial store {folder} is not writable\n", "")
    assert folder_bytes(folder) == before
    with TrialStore.open(folder) as store:  # the same folder, writable again
        assert [t.seed for t in store.trials()] == [0]


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores permission bits (the read-only mount above holds root too)")
def test_a_store_folder_without_write_permission_is_refused_untouched(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    with TrialStore.open(folder) as store:
        write_trial(store, store.create_session("s", "simulated"), None, seed=0, n_rows=10)
    before = folder_bytes(folder)
    folder.chmod(0o555)
    try:
        with pytest.raises(StoreError, match=f"trial store {folder} is not writable"):
            TrialStore.open(folder)
    finally:
        folder.chmod(0o755)
    assert folder_bytes(folder) == before


# --- writer liveness, concurrency, kills -------------------------------------------------------


def test_a_running_trial_of_a_live_writer_is_left_alone(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path / "store") as first:
        session = first.create_session("live", "simulated")
        trial = begin(first, session, benchmark=1, seed=4)
        for row in make_rows(4, 30):
            trial.series.record(**row)
        with TrialStore.open(tmp_path / "store") as second:
            assert second.recovered == ()
            assert [t.status for t in second.trials(status=None)] == ["running"]
        trial.event(0.001, "state", {"to": "start_state"})
        trial.event(0.03, "outcome", {"seed": 4})
        trial.finish("placed", {"seed": 4, "duration_s": 0.03}, {"force_integral_Ns": 4.5})
        assert_trial_whole(first, trial.trial_id, seed=4, n_rows=30)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="process identity needs Linux /proc")
def test_a_reused_pid_does_not_keep_a_trial_running(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path / "store") as store:
        session = store.create_session("reuse", "simulated")
        trial = begin(store, session, benchmark=1)
        # pretend an earlier process with this pid began it: same pid, another start time
        store._db.execute("UPDATE trials SET writer_identity = 'another-boot:1' WHERE trial_id = ?", (trial.trial_id,))
        with TrialStore.open(tmp_path / "store") as reopened:
            assert reopened.recovered == (trial.trial_id,)
            assert f"writer process {os.getpid()} on " in (reopened.trial(trial.trial_id).status_note or "")
        with pytest.raises(StoreError, match=f"trial {trial.trial_id} is no longer running"):
            trial.finish("placed", {}, {})
        assert store.trial(trial.trial_id).status == "incomplete"
        assert store.integrity_check()


def _write_trials_concurrently(folder: Path, worker: int, start: Any) -> None:
    start.wait()  # both processes open the fresh store and write at the same time
    with TrialStore.open(folder) as store:
        session = store.create_session(f"worker {worker}", "simulated")
        subject = store.add_subject(session, f"S{worker}", "test", {"worker": worker})
        for k in range(4):
            write_trial(store, session, subject, seed=100 * worker + k, n_rows=2000, trial_index=k + 1)


def test_two_processes_write_into_one_store_at_once(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    spawn = multiprocessing.get_context("spawn")
    start = spawn.Barrier(2)
    workers = [spawn.Process(target=_write_trials_concurrently, args=(folder, w, start)) for w in (1, 2)]
    for process in workers:
        process.start()
    for process in workers:
        process.join(timeout=120)
    assert [process.exitcode for process in workers] == [0, 0]
    with TrialStore.open(folder) as store:
        assert store.integrity_check()
        trials = store.trials(status=None)
        seeds = [trial.seed for trial in trials if trial.seed is not None]
        assert sorted(seeds) == [100, 101, 102, 103, 200, 201, 202, 203] and len(trials) == len(seeds)
        for seed, trial in zip(seeds, trials, strict=True):
            assert trial.subject_name == f"S{seed // 100}" and trial.trial_index == seed % 100 + 1
            assert_trial_whole(store, trial.trial_id, seed=seed, n_rows=2000)


def _die_mid_trial(folder: Path, where: str) -> None:
    """Write one whole trial, begin another and SIGKILL this process while recording or committing it."""
    store = TrialStore.open(folder)
    session = store.create_session("doomed", "simulated")
    write_trial(store, session, None, seed=5, n_rows=3000)
    trial = begin(store, session, seed=6)
    for row in make_rows(6, 3000):
        trial.series.record(**row)
    trial.event(1.0, "state", {"to": "ring_grasped"})
    if where == "recording":
        os.kill(os.getpid(), signal.SIGKILL)
    db = store._db
    changes_before = db.total_changes

    def kill_inside_the_commit() -> int:
        # the trial's UPDATE is done and at least one series row is inserted, COMMIT not yet run
        if db.in_transaction and db.total_changes > changes_before + 1:
            os.kill(os.getpid(), signal.SIGKILL)
        return 0

    db.set_progress_handler(kill_inside_the_commit, 20)
    trial.finish("placed", {"seed": 6}, {"force_integral_Ns": 6.5})


@pytest.mark.parametrize("where", ["recording", "committing"])
def test_a_killed_writer_loses_only_its_trial(tmp_path: Path, where: str) -> None:
    folder = tmp_path / "store"
    process = multiprocessing.get_context("spawn").Process(target=_die_mid_trial, args=(folder, where))
    process.start()
    process.join(timeout=120)
    assert process.exitcode == -signal.SIGKILL
    with TrialStore.open(folder) as store:
        assert store.integrity_check()
        whole, killed = store.trials(status=None)
        assert store.recovered == (killed.trial_id,)
        assert_trial_whole(store, whole.trial_id, seed=5, n_rows=3000)
        assert (killed.status, killed.seed, killed.outcome, killed.n_rows) == ("incomplete", 6, None, None)
        assert f"writer process {process.pid} on " in (killed.status_note or "")
        assert store.events(killed.trial_id) == [] and store.metrics(killed.trial_id) == {}
        assert store._db.execute("SELECT count(*) FROM series WHERE trial_id = ?", (killed.trial_id,)).fetchone()[0] == 0
        assert store.trials() == [whole]
    with TrialStore.open(folder) as again:
        assert again.recovered == ()  # marked once, for good


def test_store_errors_are_twinscope_errors() -> None:
    assert issubclass(StoreError, TwinscopeError)


# --- trials recorded away from the store (a worker), added by the driver -----------------------

ROW = TrialRow(benchmark=2, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=None, synthetic=True)


def record_trial(seed: int, n_rows: int, outcome: Any = "placed") -> FinishedTrial:
    """A trial recorded in memory like `write_trial` records into the store, sealed."""
    recording = TrialRecording(COLUMNS, initial_rows=64)
    for row in make_rows(seed, n_rows):
        recording.series.record(**row)
    recording.event(0.001, "state", {"to": "start_state"})
    recording.event(n_rows * 1e-3, "outcome", {"seed": seed})
    return recording.seal(outcome, {"seed": seed, "duration_s": n_rows * 1e-3}, {"force_integral_Ns": seed + 0.5})


def _record_in_a_worker(seed: int, n_rows: int, results: Any) -> None:
    results.put(record_trial(seed, n_rows))  # pickled through the queue's pipe


def test_a_trial_recorded_in_another_process_is_added_bit_exact(store: TrialStore) -> None:
    spawn = multiprocessing.get_context("spawn")
    results = spawn.Queue()
    worker = spawn.Process(target=_record_in_a_worker, args=(7, 3000, results))
    worker.start()
    finished = results.get(timeout=120)
    worker.join(timeout=60)
    assert worker.exitcode == 0
    assert finished.writer_pid == worker.pid and finished.started_unix_s <= finished.ended_unix_s
    assert all(isinstance(column[5], bytes) for column in finished.columns)
    session = store.create_session("sweep", "simulated")
    subject = store.add_subject(session, "S1", "test", {})
    trial_id = store.add_finished(session, subject, ROW, pickle.loads(pickle.dumps(finished)), key="k7")
    assert trial_id is not None
    record = store.trial(trial_id)
    assert (record.status, record.outcome, record.n_rows, record.trial_key, record.subject_name) == ("complete", "placed", 3000, "k7", "S1")
    assert (record.started_unix_s, record.ended_unix_s) == (finished.started_unix_s, finished.ended_unix_s)
    assert record.summary == {"seed": 7, "duration_s": 3.0}
    assert_series_equal(store.series(trial_id), expected_series(make_rows(7, 3000)))
    assert [(e.t_s, e.kind, e.data) for e in store.events(trial_id)] == [
        (0.001, "state", {"to": "start_state"}),
        (3.0, "outcome", {"seed": 7}),
    ]
    assert store.metrics(trial_id) == {"force_integral_Ns": 7.5}
    writer = store._db.execute("SELECT writer_host, writer_pid FROM trials WHERE trial_id = ?", (trial_id,)).fetchone()
    assert tuple(writer) == (finished.writer_host, worker.pid) and worker.pid != os.getpid()
    assert store.integrity_check()


def test_a_recording_refuses_bad_input_and_stays_open() -> None:
    recording = TrialRecording(COLUMNS)
    recording.series.record(**make_rows(0, 1)[0])
    with pytest.raises(StoreError, match="an event needs a non-empty kind"):
        recording.event(0.0, "")
    with pytest.raises(StoreError, match="outcome 'done' is not valid; valid values are: 'placed', 'timeout', 'invalid', 'aborted'"):
        recording.seal("done", {}, {})  # type: ignore[arg-type]
    with pytest.raises(StoreError, match="metric 'force' is not a number"):
        recording.seal("placed", {}, {"force": "big"})  # type: ignore[dict-item]
    finished = recording.seal("timeout", {}, {"rcm_error_max_mm": float("nan"), "pick.duration_s": np.float32(2.5)})
    assert (finished.outcome, finished.n_rows, finished.metrics) == ("timeout", 1, (("rcm_error_max_mm", None), ("pick.duration_s", 2.5)))
    with pytest.raises(StoreError, match="already sealed or discarded"):
        recording.seal("placed", {}, {})
    with pytest.raises(StoreError, match="series is closed"):
        recording.series.record(**make_rows(0, 1)[0])


def test_a_key_is_stored_once_and_the_database_holds_it(store: TrialStore) -> None:
    session = store.create_session("sweep", "simulated")
    first = store.add_finished(session, None, ROW, record_trial(1, 50), key="stiffness=300/seed=1")
    assert first is not None
    assert store.add_finished(session, None, ROW, record_trial(2, 60), key="stiffness=300/seed=1") is None
    assert store.add_finished(session, None, ROW, record_trial(3, 70, "aborted"), key="stiffness=300/seed=1") is None
    (only,) = store.trials(status=None)
    assert (only.trial_id, only.summary, only.n_rows) == (first, {"seed": 1, "duration_s": 0.05}, 50)
    assert store._db.execute("SELECT count(*) FROM series").fetchone()[0] == len(COLUMNS)  # nothing of the refused ones
    assert store._db.execute("SELECT count(*) FROM events").fetchone()[0] == 2
    with pytest.raises(sqlite3.IntegrityError, match=r"UNIQUE constraint failed: trials\.trial_key"):
        store._db.execute(  # a writer that does not ask first: the unique index refuses a second final trial
            "INSERT INTO trials (session_id, benchmark, assist, trainee, scene, synthetic, status, outcome, started_unix_s,"
            " writer_host, writer_pid, trial_key) VALUES (?, 2, 1, 'novice', 'dlr', 1, 'complete', 'timeout', 0, 'h', 1, ?)",
            (session, "stiffness=300/seed=1"),
        )
    unkeyed = [store.add_finished(session, None, ROW, record_trial(4, 10)) for _ in range(2)]
    assert None not in unkeyed and len(store.trials()) == 3  # trials outside a keyed run are never refused


def test_aborted_and_failed_trials_of_a_key_are_kept_until_a_final_one(store: TrialStore) -> None:
    session = store.create_session("sweep", "simulated")
    other = store.create_session("another sweep", "simulated")
    aborted = [store.add_finished(session, None, ROW, record_trial(k, 20, "aborted"), key="a") for k in (1, 2)]
    failed = store.add_failed(session, None, ROW, key="a", reason="worker died: KilledWorker")
    final = store.add_finished(session, None, ROW, record_trial(3, 20, "timeout"), key="a")  # a timeout is final
    late = store.add_failed(session, None, ROW, key="a", reason="a rerun of a lost worker's task failed")  # final still wins
    assert None not in aborted and final is not None
    store.add_finished(session, None, ROW, record_trial(4, 20, "aborted"), key="b")
    store.add_failed(session, None, ROW, key="c", reason="ValueError: bad stiffness")
    store.add_failed(session, None, ROW, key="d", reason="ValueError: bad stiffness")
    store.add_finished(session, None, ROW, record_trial(5, 20, "aborted"), key="d")  # the latest attempt counts
    store.add_finished(other, None, ROW, record_trial(6, 20), key="e")
    assert store.keyed(session) == {"a": "final", "b": "aborted", "c": "failed", "d": "aborted"}
    assert store.keyed(other) == {"e": "final"}
    assert [t.trial_id for t in store.trials(session_id=session, status=None) if t.trial_key == "a"] == [*aborted, failed, final, late]
    assert store.keyed(store.create_session("empty", "simulated")) == {}


def test_a_failed_trial_is_listed_with_its_reason(store: TrialStore) -> None:
    session = store.create_session("sweep", "simulated")
    subject = store.add_subject(session, "S1", "control", {})
    row = TrialRow(benchmark=1, assist=False, trainee="intermediate", seed=9, scene="peg_transfer", trial_index=3, synthetic=True)
    trial_id = store.add_failed(session, subject, row, key="k9", reason="RuntimeError: physics exploded")
    (failed,) = store.trials(status="failed")
    assert (failed.trial_id, failed.status, failed.status_note, failed.trial_key) == (
        trial_id,
        "failed",
        "RuntimeError: physics exploded",
        "k9",
    )
    assert (failed.outcome, failed.summary, failed.n_rows, failed.subject_name, failed.group) == (None, None, None, "S1", "control")
    assert (failed.benchmark, failed.assist, failed.trainee, failed.seed, failed.scene, failed.trial_index) == (
        1,
        False,
        "intermediate",
        9,
        "peg_transfer",
        3,
    )
    assert store.trials() == [] and store.trials(status="incomplete") == []
    with pytest.raises(StoreError, match=f"trial {trial_id} is failed; only complete trials have a series"):
        store.series(trial_id)
    with pytest.raises(StoreError, match="a failed trial needs a reason"):
        store.add_failed(session, subject, row, key="k9", reason="")
    with TrialStore.open(store.folder) as reopened:
        assert reopened.recovered == () and reopened.trial(trial_id).status == "failed"  # no writer to judge


def test_trial_rows_and_added_trials_refuse_bad_input(store: TrialStore) -> None:
    with pytest.raises(StoreError, match="benchmark 3 is not valid; valid values are: 1, 2"):
        TrialRow(benchmark=3, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=None, synthetic=True)
    with pytest.raises(StoreError, match="trial_index 0 must be at least 1"):
        TrialRow(benchmark=1, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=0, synthetic=True)
    one = store.create_session("one", "simulated")
    two = store.create_session("two", "simulated")
    subject = store.add_subject(one, "S1", "test", {})
    finished = record_trial(0, 5)
    with pytest.raises(StoreError, match=f"subject {subject} belongs to session {one}, not {two}"):
        store.add_finished(two, subject, ROW, finished, key="k")
    with pytest.raises(StoreError, match="no session 9 in the trial store"):
        store.add_failed(9, None, ROW, key="k", reason="x")
    assert store.trials(status=None) == []


def _race_for_keys(folder: Path, worker: int, keys: list[str], start: Any, results: Any) -> None:
    with TrialStore.open(folder) as store:
        (session,) = (s.session_id for s in store.sessions())
        finished = [record_trial(100 * worker + k, 500) for k in range(len(keys))]
        for key, trial in zip(keys, finished, strict=True):
            start.wait(timeout=60)  # both processes add this key's trial at the same moment
            results.put((worker, key, store.add_finished(session, None, ROW, trial, key=key)))


def test_two_processes_racing_to_add_one_key_store_it_once(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    with TrialStore.open(folder) as store:
        store.create_session("sweep", "simulated", run_key="race")
    keys = [f"seed={k}" for k in range(8)]
    spawn = multiprocessing.get_context("spawn")
    start, results = spawn.Barrier(2), spawn.Queue()
    workers = [spawn.Process(target=_race_for_keys, args=(folder, w, keys, start, results)) for w in (1, 2)]
    for process in workers:
        process.start()
    try:
        outcomes = [results.get(timeout=60) for _ in range(2 * len(keys))]
        for process in workers:
            process.join(timeout=60)
    finally:
        for process in workers:
            process.kill()  # no-op for one that ended; ends one stuck after the other failed
    assert [process.exitcode for process in workers] == [0, 0]
    with TrialStore.open(folder) as store:
        trials = store.trials(status=None)
        assert sorted(t.trial_key or "" for t in trials) == keys  # one trial per key
        for key in keys:
            won = [(worker, trial_id) for worker, k, trial_id in outcomes if k == key and trial_id is not None]
            assert len(won) == 1, key
            ((worker, trial_id),) = won
            seed = 100 * worker + keys.index(key)
            assert store.trial(trial_id).summary == {"seed": seed, "duration_s": 0.5}
            assert_series_equal(store.series(trial_id), expected_series(make_rows(seed, 500)))
        assert store.integrity_check()


# --- sessions of keyed runs ----------------------------------------------------------------------


def test_a_keyed_run_finds_its_session_and_subjects_again(store: TrialStore) -> None:
    plain = store.create_session("twinscope trial", "simulated")
    spec = {"scene": "dlr", "stiffness_N_m": [0.0, 300.0], "seeds": 20, "presets": ["novice"]}
    sweep = store.create_session("sweep", "simulated", run_key="3f2a", spec=spec | {"ratio": np.float64(0.5)})
    assert (store.session_of_run("3f2a"), store.session_of_run("other")) == (sweep, None)
    with pytest.raises(StoreError, match=f"already has session {sweep} for run key '3f2a'"):
        store.create_session("sweep again", "simulated", run_key="3f2a")
    with pytest.raises(StoreError, match=r"spec of session 'bad': .* is not JSON serialisable"):
        store.create_session("bad", "simulated", run_key="bad", spec={"twin": object()})
    records = store.sessions()
    assert [(r.session_id, r.run_key, r.spec) for r in records] == [(plain, None, None), (sweep, "3f2a", spec | {"ratio": 0.5})]
    subject = store.add_subject(sweep, "novice-01", None, {})
    assert (store.subject_id(sweep, "novice-01"), store.subject_id(sweep, "novice-02"), store.subject_id(plain, "novice-01")) == (
        subject,
        None,
        None,
    )
    with pytest.raises(StoreError, match="no session 9 in the trial store"):
        store.subject_id(9, "novice-01")


# --- migrations ----------------------------------------------------------------------------------

# The schema of version 2 as it shipped (git show a001154:app/trials/store.py).
V2_SCHEMA = f"""
CREATE TABLE sessions (
    session_id INTEGER PRIMARY KEY,
    label TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('simulated', 'human_log', 'browser')),
    created_unix_s REAL NOT NULL
);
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
    status TEXT NOT NULL CHECK (status IN ('running', 'complete', 'incomplete')),
    status_note TEXT,
    outcome TEXT CHECK (outcome IN ('placed', 'timeout', 'invalid', 'aborted')),
    n_rows INTEGER,
    summary_json TEXT,
    started_unix_s REAL NOT NULL,
    ended_unix_s REAL,
    writer_host TEXT NOT NULL,
    writer_pid INTEGER NOT NULL,
    writer_identity TEXT,
    CHECK ((status = 'complete') = (outcome IS NOT NULL)),
    FOREIGN KEY (session_id, subject_id) REFERENCES subjects (session_id, subject_id)
);
CREATE INDEX trials_by_status ON trials (status);
CREATE INDEX trials_by_session ON trials (session_id, subject_id);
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
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = 2;
"""
V1_SCHEMA = V2_SCHEMA.replace(", 'aborted'", "").replace("user_version = 2", "user_version = 1")


def _old_store(folder: Path, schema: str) -> list[Any]:
    """A store of an old `schema` in `folder` holding real trials (written by today's code, copied column by column).

    Returns the trials as today's store reads them from where they were written.
    """
    source = folder.parent / f"{folder.name}-source"
    with TrialStore.open(source) as store:
        session = store.create_session("old study", "simulated")
        ann = store.add_subject(session, "Ann", "test", {"speed_m_s": 0.02})
        for index, seed in enumerate((3, 4), start=1):
            write_trial(store, session, ann, seed=seed, n_rows=400, trial_index=index)
        with begin(store, session, ann, trial_index=3) as broken:
            broken.abandon("ring fell off the table")
        if "'aborted'" in schema:
            with begin(store, session, ann, trial_index=4) as stopped:
                stopped.series.record(**make_rows(5, 1)[0])
                stopped.finish("aborted", {"abort_reason": "e-stop"}, {})
        written = store.trials(status=None)
    folder.mkdir()
    with closing(sqlite3.connect(folder / DATABASE_NAME, isolation_level=None)) as db:
        db.executescript(schema)
        db.execute("ATTACH DATABASE ? AS source", (str(source / DATABASE_NAME),))
        for (table,) in db.execute("SELECT name FROM main.sqlite_schema WHERE type = 'table'").fetchall():
            columns = ", ".join(row[1] for row in db.execute(f"PRAGMA main.table_info({table})"))
            db.execute(f"INSERT INTO main.{table} ({columns}) SELECT {columns} FROM source.{table}")
        db.execute("DETACH DATABASE source")
    return written


def _schema_of(database: Path) -> dict[str, Any]:
    """Every table's columns (name, type, not null, default, primary key) and every index's definition."""
    with closing(sqlite3.connect(database)) as db:
        tables = [row[0] for row in db.execute("SELECT name FROM sqlite_schema WHERE type = 'table' ORDER BY name")]
        indexes = db.execute("SELECT name, tbl_name, sql FROM sqlite_schema WHERE type = 'index' ORDER BY name").fetchall()
        return {
            "tables": {table: [row[1:] for row in db.execute(f"PRAGMA table_info({table})")] for table in tables},
            "indexes": indexes,
            "version": db.execute("PRAGMA user_version").fetchone()[0],
        }


@pytest.mark.parametrize("schema", [V1_SCHEMA, V2_SCHEMA], ids=["version 1", "version 2"])
def test_an_old_store_is_migrated_keeping_every_trial(tmp_path: Path, schema: str) -> None:
    folder = tmp_path / "old"
    written = _old_store(folder, schema)
    with closing(sqlite3.connect(folder / DATABASE_NAME)) as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == (2 if "'aborted'" in schema else 1)
        with pytest.raises(sqlite3.IntegrityError):  # the old schema refuses the new status
            db.execute(
                "INSERT INTO trials (session_id, benchmark, assist, trainee, scene, synthetic, status, started_unix_s, writer_host,"
                " writer_pid) VALUES (1, 2, 1, 'novice', 'dlr', 1, 'failed', 0, 'h', 1)"
            )
    with TrialStore.open(folder) as store:
        assert store.trials(status=None) == written  # every field, trial_key None
        assert [(s.label, s.run_key, s.spec) for s in store.sessions()] == [("old study", None, None)]
        for trial, seed in zip(store.trials(), (3, 4), strict=False):
            assert_trial_whole(store, trial.trial_id, seed=seed, n_rows=400)
        assert store.integrity_check()
        ann = store.subject_id(1, "Ann")
        assert ann is not None
        assert store.add_finished(1, ann, ROW, record_trial(6, 10), key="k") is not None
        assert store.add_finished(1, ann, ROW, record_trial(7, 10), key="k") is None
        store.add_failed(1, ann, ROW, key="j", reason="KilledWorker")
        store.add_finished(1, ann, ROW, record_trial(8, 10, "aborted"), key="j")
        assert store.keyed(1) == {"k": "final", "j": "aborted"}
        store.create_session("sweep", "simulated", run_key="r1", spec={"seeds": 2})
        assert store.session_of_run("r1") == 2
    with TrialStore.open(tmp_path / "fresh"):
        pass
    assert _schema_of(folder / DATABASE_NAME) == _schema_of(tmp_path / "fresh" / DATABASE_NAME)  # as if created today


def test_a_migration_that_fails_leaves_the_old_store_as_it_was(tmp_path: Path) -> None:
    """The migration's foreign-key check fails (a trial of a subject that is not there): nothing of it stays."""
    folder = tmp_path / "old"
    _old_store(folder, V2_SCHEMA)
    database = folder / DATABASE_NAME
    with closing(sqlite3.connect(database, isolation_level=None)) as db:  # foreign keys are off by default
        db.execute("UPDATE trials SET subject_id = 99 WHERE trial_id = 1")
        before = db.execute("SELECT * FROM trials ORDER BY trial_id").fetchall(), db.execute("SELECT * FROM sessions").fetchall()
    schema = _schema_of(database)
    with pytest.raises(StoreError, match=f"cannot set up the trial store {database}: the migrated store fails its foreign-key check"):
        TrialStore.open(folder)
    assert _schema_of(database) == schema and schema["version"] == 2
    with closing(sqlite3.connect(database)) as db:
        assert (db.execute("SELECT * FROM trials ORDER BY trial_id").fetchall(), db.execute("SELECT * FROM sessions").fetchall()) == before
        assert {row[0] for row in db.execute("SELECT name FROM sqlite_schema")} >= {"trials", "trials_by_status"}
        assert "trials_new" not in {row[0] for row in db.execute("SELECT name FROM sqlite_schema")}


# The schema of version 3 as it shipped (git show dad8633:app/trials/store.py).
V3_SCHEMA = f"""
CREATE TABLE sessions (
    session_id INTEGER PRIMARY KEY,
    label TEXT NOT NULL,
    source TEXT NOT NULL CHECK (source IN ('simulated', 'human_log', 'browser')),
    created_unix_s REAL NOT NULL,
    run_key TEXT,
    spec_json TEXT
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
CREATE UNIQUE INDEX trials_final_by_key ON trials (trial_key) WHERE trial_key IS NOT NULL AND status = 'complete' AND outcome != 'aborted';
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
PRAGMA application_id = {APPLICATION_ID};
PRAGMA user_version = 3;
"""


def test_a_version_3_store_is_migrated_and_its_trials_can_be_rated(tmp_path: Path) -> None:
    folder = tmp_path / "old"
    written = _old_store(folder, V3_SCHEMA)
    assert _schema_of(folder / DATABASE_NAME)["version"] == 3
    assert "workload_ratings" not in _schema_of(folder / DATABASE_NAME)["tables"]
    with TrialStore.open(folder) as store:
        assert store.trials(status=None) == written
        assert [(s.label, s.workload_scale) for s in store.sessions()] == [("old study", "ows")]  # the paper's scale
        first = store.trials()[0].trial_id
        assert_trial_whole(store, first, seed=3, n_rows=400)
        store.rate_workload(first, OwsRating(overall=9), rater="tab-1")
        assert store.trial(first).summary == {
            "seed": 3,
            "duration_s": 0.4,
            "workload": 9.0,
            "workload_scale": "ows",
            "workload_synthetic": False,
        }
        assert store.integrity_check()
    with TrialStore.open(tmp_path / "fresh"):
        pass
    assert _schema_of(folder / DATABASE_NAME) == _schema_of(tmp_path / "fresh" / DATABASE_NAME)  # as if created today


# --- workload ratings ----------------------------------------------------------------------------

TLX = {"mental_demand": 60, "physical_demand": 25, "temporal_demand": 40, "performance": 15, "effort": 55, "frustration": 10}
WEIGHTS = {"mental_demand": 5, "physical_demand": 1, "temporal_demand": 3, "performance": 2, "effort": 4, "frustration": 0}


def test_a_tlx_rating_lands_in_its_table_the_summary_and_the_metrics(store: TrialStore) -> None:
    session = store.create_session("browser", "browser", workload_scale="nasa-tlx")
    assert store.session(session).workload_scale == "nasa-tlx"
    trial = write_trial(store, session, None, seed=1, n_rows=10)
    rating = TlxRating(**TLX, weights=TlxWeights(**WEIGHTS))
    store.rate_workload(trial, rating, rater="client-7")
    raw = (60 + 25 + 40 + 15 + 55 + 10) / 6  # 34.17
    weighted = (5 * 60 + 1 * 25 + 3 * 40 + 2 * 15 + 4 * 55 + 0 * 10) / 15  # 46.33
    stored = store.workload_rating(trial)
    assert stored is not None and (stored.rating, stored.synthetic, stored.rater) == (rating, False, "client-7")
    assert store.workload_ratings(session) == {trial: stored}
    summary = store.trial(trial).summary
    assert summary is not None
    assert (summary["workload"], summary["workload_scale"], summary["workload_synthetic"]) == (pytest.approx(raw), "nasa-tlx", False)
    metrics = store.metrics(trial)
    assert metrics["workload_tlx_raw"] == pytest.approx(raw) and metrics["workload_tlx_weighted"] == pytest.approx(weighted)
    assert {name: metrics[f"workload_tlx.{name}"] for name in TLX} == TLX
    assert metrics["force_integral_Ns"] == 1.5  # the trial's own metrics stay


def test_a_trial_is_rated_once_and_bad_requests_are_refused(store: TrialStore) -> None:
    session = store.create_session("browser", "browser")
    trial = write_trial(store, session, None, seed=2, n_rows=10)
    store.rate_workload(trial, OwsRating(overall=12), rater="tab-a")
    with pytest.raises(
        StoreError, match=rf"trial {trial} was already rated \(ows, workload 12, by tab-a at .*\); a trial keeps its first rating"
    ):
        store.rate_workload(trial, OwsRating(overall=3), rater="tab-b")
    assert store.metrics(trial)["workload_ows"] == 12.0 and store.trial(trial).summary["workload"] == 12.0  # type: ignore[index]
    with begin(store, session) as running:
        with pytest.raises(StoreError, match=f"trial {running.trial_id} is running; only a complete trial can be rated"):
            store.rate_workload(running.trial_id, OwsRating(overall=3), rater="tab-a")
        running.abandon("test")
    with pytest.raises(StoreError, match="a workload rating is an OwsRating or a TlxRating"):
        store.rate_workload(trial, 13, rater="tab-a")  # type: ignore[arg-type]
    with pytest.raises(StoreError, match="no trial 999"):
        store.rate_workload(999, OwsRating(overall=3), rater="tab-a")
    with pytest.raises(StoreError, match="workload scale 'tlx' is not valid; valid values are: 'ows', 'nasa-tlx'"):
        store.create_session("x", "browser", workload_scale="tlx")  # type: ignore[arg-type]
    with pytest.raises(StoreError, match="workload scale 'raw' is not valid"):
        store.set_workload_scale(session, "raw")  # type: ignore[arg-type]
    store.set_workload_scale(session, "nasa-tlx")
    assert store.session(session).workload_scale == "nasa-tlx"
    assert [row[0] for row in store._read("SELECT count(*) FROM workload_ratings")] == [1]


def _rate_in_race(folder: Path, worker: int, trial_id: int, start: Any, results: Any) -> None:
    """One of two processes rating the same trial at the same moment; reports stored or the refusal."""
    with TrialStore.open(folder) as store:
        rating = TlxRating(**{**TLX, "effort": 5 * worker})
        start.wait(timeout=60)
        try:
            store.rate_workload(trial_id, rating, rater=f"tab-{worker}")
            results.put((worker, None))
        except StoreError as exc:
            results.put((worker, str(exc)))


def test_two_processes_rating_one_trial_store_one_rating(tmp_path: Path) -> None:
    folder = tmp_path / "store"
    with TrialStore.open(folder) as store:
        session = store.create_session("browser", "browser", workload_scale="nasa-tlx")
        trial = write_trial(store, session, None, seed=4, n_rows=10)
    spawn = multiprocessing.get_context("spawn")
    start, results = spawn.Barrier(2), spawn.Queue()
    workers = [spawn.Process(target=_rate_in_race, args=(folder, w, trial, start, results)) for w in (1, 2)]
    for process in workers:
        process.start()
    try:
        outcomes = dict(results.get(timeout=60) for _ in workers)
        for process in workers:
            process.join(timeout=60)
    finally:
        for process in workers:
            process.kill()
    assert [process.exitcode for process in workers] == [0, 0]
    winners = [worker for worker, refusal in outcomes.items() if refusal is None]
    assert len(winners) == 1
    (winner,) = winners
    (refusal,) = [message for message in outcomes.values() if message is not None]
    assert refusal.startswith(f"trial {trial} was already rated (nasa-tlx, ") and f"by tab-{winner} at" in refusal
    with TrialStore.open(folder) as store:
        assert store._read("SELECT rater FROM workload_ratings")[0]["rater"] == f"tab-{winner}"
        assert len(store._read("SELECT * FROM workload_ratings")) == 1
        assert store.metrics(trial)["workload_tlx.effort"] == 5 * winner  # the winner's answers, not a mix
        assert store.integrity_check()
