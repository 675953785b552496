"""The station's session runner without a browser: pacing, snapshots, the browser hand, one trial at a
time, aborts and shutdowns stored as such, the workload rating, and `twinscope serve`'s bad input."""

from __future__ import annotations

import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_project import _twinscope
from twinscope.app.device import load_device
from twinscope.app.station import (
    NUMERIC_SIZE,
    PERIOD_S,
    BrowserHand,
    GizmoMapping,
    Pacer,
    SnapshotSlot,
    Station,
    StationError,
    StationSettings,
)
from twinscope.app.store import StoreError, TrialStore
from twinscope.app.teleop import load_teleop
from twinscope.app.trainee import TraineeParameters
from twinscope.app.trial import SERIES_COLUMNS, TrialLoop
from twinscope.twin.transforms import quat_wxyz_from_matrix

VOLATILE = ("wall_time_s", "tick_us_p50", "tick_us_p99")


def _hand_loop(assist: bool) -> tuple[TrialLoop, BrowserHand, GizmoMapping]:
    spec = StationSettings(operator="person", trainee="Anna", assist=assist).spec()
    mapping = GizmoMapping.of_spec(spec, 1.0)
    hand = BrowserHand(TraineeParameters.from_preset("intermediate"), load_device(), load_teleop(), mapping, PERIOD_S)
    return TrialLoop(spec, operator=hand), hand, mapping


def test_the_gizmo_mapping_starts_at_the_tcp_and_round_trips() -> None:
    loop, _, mapping = _hand_loop(assist=True)
    np.testing.assert_allclose(mapping.p_world_tcp0, loop.twin.state.T_world_tcp[:3, 3], atol=1e-9)
    rng = np.random.default_rng(0)
    for _ in range(5):
        T = np.eye(4)
        T[:3, 3] = rng.uniform(-0.05, 0.05, 3)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        T[:3, :3] = q * np.sign(np.linalg.det(q))
        p, R = mapping.to_world(T)
        p_back, R_back = mapping.to_device(p, R)
        np.testing.assert_allclose(p_back, T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(R_back, T[:3, :3], atol=1e-12)


def test_the_browser_hand_moves_the_instrument_and_the_pad_guard_pushes_it_back() -> None:
    """The gizmo 3 mm into the pad: without assistance the TCP goes there; with it, the repulsive box
    pushes the handle (and so the TCP) back, and the handle (the ghost) leaves the gizmo."""
    depth = {}
    for assist in (False, True):
        loop, hand, mapping = _hand_loop(assist)
        goal = mapping.p_world_tcp0.copy()
        goal[2] = loop.scene.pad.top_z - 0.003
        hand.set_input(goal, quat_wxyz_from_matrix(mapping.R_world_tcp0), 0.0, False)
        for _ in range(2500):
            loop.tick()
        p_tcp = loop.twin.state.T_world_tcp[:3, 3]
        p_ghost, _ = mapping.to_world(loop.device.state.T_device_handle)
        depth[assist] = loop.scene.pad.top_z - p_tcp[2]
        np.testing.assert_allclose(p_tcp[:2], goal[:2], atol=2e-4)  # it follows the gizmo sideways
        if assist:
            assert p_ghost[2] - goal[2] > 1e-3  # the felt push moved the handle up
        else:
            np.testing.assert_allclose(p_ghost, goal, atol=2e-4)
    assert depth[False] == pytest.approx(0.003, abs=2e-4)
    assert depth[True] < 0.5 * depth[False]


def test_the_clutch_holds_the_instrument_and_the_grip_closes_the_jaws() -> None:
    loop, hand, mapping = _hand_loop(assist=False)
    q0 = quat_wxyz_from_matrix(mapping.R_world_tcp0)
    hand.set_input(mapping.p_world_tcp0 + (0.01, 0.0, 0.0), q0, 0.0, True)
    for _ in range(1500):
        loop.tick()
    np.testing.assert_allclose(loop.twin.state.T_world_tcp[:3, 3], mapping.p_world_tcp0, atol=1e-6)
    hand.set_input(mapping.p_world_tcp0 + (0.01, 0.0, 0.0), q0, 1.0, False)
    for _ in range(1500):
        loop.tick()
    assert loop.teleop.clutch_count == 1
    assert loop.twin.state.gripper_angle < 0.01  # closed


def test_bad_settings_name_the_problem() -> None:
    with pytest.raises(StationError, match="not a preset"):
        StationSettings(operator="person", trainee="novice")
    with pytest.raises(StationError, match="motion scaling"):
        StationSettings(motion_scaling=0.0)
    with pytest.raises(Exception, match="valid trainees are"):
        StationSettings(trainee="surgeon")


def test_the_pacer_holds_its_period_and_counts_late_ticks() -> None:
    pacer = Pacer()
    pacer.start()
    for i in range(300):
        start = pacer.wait()
        if i == 150:
            time.sleep(0.004)  # one long tick
        pacer.worked(start, time.perf_counter())
    rate = pacer.rate()
    assert rate.period_us_p50 == pytest.approx(1000.0, rel=0.05)
    assert rate.overruns >= 1
    assert len(pacer.periods) == 299


def test_the_snapshot_slot_gives_the_newest_numbers_and_the_rest_only_when_it_changed() -> None:
    slot = SnapshotSlot(capacity=1024)
    assert slot.read() is None
    numbers = np.arange(NUMERIC_SIZE, dtype=float)
    slot.write(numbers, b"static-1")
    seq, got, version, static = slot.read()
    np.testing.assert_array_equal(got, numbers)
    assert static == b"static-1"
    assert slot.read(seq, version) is None  # nothing newer
    slot.write(numbers + 1.0)
    seq2, got2, version2, static2 = slot.read(seq, version)
    assert seq2 > seq and version2 == version and static2 is None and got2[0] == 1.0
    with pytest.raises(StationError, match="exceeds"):
        slot.write(numbers, b"x" * 2048)


@pytest.fixture
def station(tmp_path: Path):
    with Station(tmp_path / "store") as running:
        yield running


def _wait_for(events: list, kinds: tuple[str, ...], timeout_s: float = 120.0) -> tuple:
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        for event in events:
            if event[0] in kinds:
                return event
        time.sleep(0.05)
    raise AssertionError(f"no {kinds} event within {timeout_s} s; got {[e[0] for e in events]}")


def test_one_trial_at_a_time_is_stored_with_the_summary_twinscope_trial_gives(station: Station, tmp_path: Path) -> None:
    events: list = []
    station.listen(lambda kind, payload: events.append((kind, payload)))
    settings = StationSettings(benchmark=1, assist=False, trainee="expert", seed=4, time_limit_s=1.5)
    outcomes: list[str] = []

    def press_start() -> None:
        try:
            station.start(settings, client=threading.get_ident())
            outcomes.append("started")
        except StationError as exc:
            outcomes.append(str(exc))

    presses = [threading.Thread(target=press_start) for _ in range(2)]
    for press in presses:
        press.start()
    for press in presses:
        press.join()
    assert sorted(outcomes)[-1] == "started" and "already" in sorted(outcomes)[0]
    _, finished = _wait_for(events, ("finished", "aborted", "refused"))
    summary = finished["summary"]
    assert summary["outcome"] == "timeout" and summary["ticks"] == 1500
    assert 0.9e3 < float(np.median(finished["periods_us"])) < 1.1e3  # paced to the wall clock
    with TrialStore.open(station.store_dir) as store:
        record = store.trial(finished["trial_id"])
        series = store.series(finished["trial_id"])
        metrics = store.metrics(finished["trial_id"])
    assert record.status == "complete" and record.subject_name == "expert" and record.group == "test"
    assert record.trial_index == 1 and record.synthetic
    assert len(series["t"]) == 1500 // 4
    assert metrics["pick.duration_s"] == summary["skills"]["pick"]["duration_s"]
    headless = TrialLoop(settings.spec()).run()
    for key in VOLATILE:
        headless.pop(key), summary.pop(key)
    summary.pop("station"), summary.pop("operator")
    assert summary == headless


def test_an_aborted_trial_and_a_shutdown_are_stored_incomplete_with_the_reason(tmp_path: Path) -> None:
    events: list = []
    with Station(tmp_path / "store") as station:
        station.listen(lambda kind, payload: events.append((kind, payload)))
        station.start(StationSettings(operator="person", trainee="Ben", time_limit_s=60.0))
        _wait_for(events, ("started",))
        time.sleep(0.3)
        station.abort("the operator's browser disconnected")
        _, aborted = _wait_for(events, ("aborted",))
        events.clear()
        station.start(StationSettings(seed=1, time_limit_s=60.0))
        _, started = _wait_for(events, ("started",))
        time.sleep(0.3)
    with TrialStore.open(tmp_path / "store") as store:
        first = store.trial(aborted["trial_id"])
        second = store.trial(started["trial_id"])
    assert first.status == "incomplete" and "the operator's browser disconnected" in (first.status_note or "")
    assert second.status == "incomplete" and "shut down" in (second.status_note or "")


def test_a_persons_workload_rating_is_saved_with_the_trial(tmp_path: Path) -> None:
    loop, _, _ = _hand_loop(assist=True)
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("test", "browser")
        subject = store.add_subject(session, "Anna", "test", {"operator": "person"})
        with store.begin_trial(session, subject, benchmark=2, assist=True, trainee="Anna", seed=0, scene="dlr",
                               trial_index=1, synthetic=False, columns=SERIES_COLUMNS) as handle:
            for _ in range(10):
                loop.tick()
            summary = loop.summary() | {"workload": None, "workload_synthetic": False}
            handle.finish("timeout", summary, {})
        store.rate_workload(handle.trial_id, 13)
        record = store.trial(handle.trial_id)
        assert record.summary["workload"] == 13.0 and record.summary["workload_synthetic"] is False
        assert store.metrics(handle.trial_id)["workload_ows"] == 13.0
        with pytest.raises(StoreError, match="0 to 20"):
            store.rate_workload(handle.trial_id, 21)


def test_serve_refuses_a_port_in_use_and_a_store_that_is_not_a_folder(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run([*_twinscope(), "serve", "--port", str(port), "--store", str(tmp_path / "s")],
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert f"port {port} on 127.0.0.1 is in use" in out.stderr and "--port" in out.stderr
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    out = subprocess.run([*_twinscope(), "serve", "--port", "0", "--store", str(not_a_folder)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert f"trial store path {not_a_folder} is not a folder" in out.stderr
    assert [line for line in out.stderr.splitlines() if line.startswith("twinscope")] == [
        f"twinscope: error: trial store path {not_a_folder} is not a folder"
    ]
