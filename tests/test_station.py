"""The station's session runner without a browser: pacing, snapshots, the browser hand, one trial at a
time, aborts and shutdowns stored as such, the workload rating, and `twinscope serve`'s bad input."""

from __future__ import annotations

import gc
import multiprocessing
import pickle
import socket
import subprocess
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.test_project import _twinscope
from twinscope.app.devices.simulated import SimulatedDevice
from twinscope.app.operator.device import VirtualDevice, load_device
from twinscope.app.operator.hand import HandImpedance
from twinscope.app.operator.teleop import load_teleop
from twinscope.app.operator.trainee import TraineeParameters
from twinscope.app.station.runner import (
    NUMERIC_CAPACITY,
    BrowserHand,
    GizmoMapping,
    SnapshotSchedule,
    SnapshotSlot,
    Station,
    StationError,
    StationSettings,
    _assemble,
    _Simulation,
)
from twinscope.app.trials.pacing import PERIOD_S, LoopRate, Pacer, percentiles
from twinscope.app.trials.store import StoreError, TrialStore
from twinscope.app.trials.trainees import TraineeNameError
from twinscope.app.trials.trial import SERIES_COLUMNS, TrialLoop, warm_up
from twinscope.app.trials.workload_scales import OwsRating
from twinscope.twin.spatial import quat_wxyz_from_matrix

VOLATILE = ("wall_time_s", "tick_us_p50", "tick_us_p99")


def _hand_loop(assist: bool) -> tuple[TrialLoop, BrowserHand, GizmoMapping]:
    spec = StationSettings(operator="person", trainee="Anna", assist=assist).spec()
    mapping = GizmoMapping.of_spec(spec, 1.0)
    hand = BrowserHand(TraineeParameters.from_preset("intermediate"), load_device(), load_teleop(), mapping, PERIOD_S)
    return TrialLoop(spec, SimulatedDevice("browser", hand, VirtualDevice(load_device(), PERIOD_S), synthetic=False)), hand, mapping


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
        p_ghost, _ = mapping.to_world(loop.device_state.T_device_handle)
        depth[assist] = loop.scene.pad.top_z - p_tcp[2]
        np.testing.assert_allclose(p_tcp[:2], goal[:2], atol=2e-4)  # it follows the gizmo sideways
        if assist:
            assert p_ghost[2] - goal[2] > 1e-3  # the felt push moved the handle up
        else:
            np.testing.assert_allclose(p_ghost, goal, atol=2e-4)
    assert depth[False] == pytest.approx(0.003, abs=2e-4)
    assert depth[True] < 0.5 * depth[False]


def test_the_hand_law_is_a_spring_and_damper_toward_the_intent() -> None:
    """At rest with the handle 2 mm beside the intent and the grip 0.1 rad short: K d and K_g e, nothing else."""
    params = TraineeParameters.from_preset("intermediate")
    hand = HandImpedance.of(params)
    device = VirtualDevice(load_device(), PERIOD_S).reset()
    p_intent = device.T_device_handle[:3, 3] + (0.002, 0.0, 0.0)
    wrench, grip = hand.push(p_intent, (0.0, 0.0, 0.0), device.T_device_handle[:3, :3], device.grip_angle + 0.1, 0.0, device)
    np.testing.assert_allclose(wrench, (params.hand_stiffness * 0.002, 0.0, 0.0, 0.0, 0.0, 0.0), atol=1e-12)
    assert grip == pytest.approx(params.grip_stiffness * 0.1)


def test_the_scripted_trainee_and_the_browser_hand_push_through_the_one_hand_law(monkeypatch: pytest.MonkeyPatch) -> None:
    """Both operators' actions are HandImpedance.push's output, tick by tick (no second copy of the law)."""
    pushed: list[tuple[np.ndarray, float]] = []
    law = HandImpedance.push

    def recording_push(self: HandImpedance, *args: object) -> tuple[np.ndarray, float]:
        result = law(self, *args)
        pushed.append(result)
        return result

    monkeypatch.setattr(HandImpedance, "push", recording_push)
    scripted = TrialLoop(StationSettings(trainee="novice").spec())
    person, hand, mapping = _hand_loop(assist=True)
    hand.set_input(mapping.p_world_tcp0 + (0.003, 0.0, 0.0), quat_wxyz_from_matrix(mapping.R_world_tcp0), 0.5, False)
    for loop in (scripted, person):
        pushed.clear()
        for _ in range(20):
            loop.advance()
            wrench, grip = pushed[-1]
            device = loop.device
            assert isinstance(device, SimulatedDevice)
            assert device.action.hand_wrench is wrench and device.action.hand_grip_force == grip
        assert len(pushed) == 20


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
    with pytest.raises(TraineeNameError, match="not a scripted preset's name"):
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


def test_the_loops_percentiles_are_numpys_linear_ones() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 1000, 1001):
        values = rng.exponential(1e-3, n)
        np.testing.assert_allclose(percentiles(values, (50.0, 99.0)), np.percentile(values, (50.0, 99.0)), rtol=1e-12)
        np.testing.assert_allclose(percentiles(values, (0.0, 100.0)), (values.min(), values.max()), rtol=1e-12)


def test_a_due_snapshot_waits_for_a_tick_that_leaves_time_and_stays_on_its_grid() -> None:
    """Every 20 ticks, after a tick leaving 0.4 ms; the heavy tick at each multiple of 20 passes it
    on to the next; an overloaded loop (never any time left) still gets one every 20 ticks, 19 late."""

    def published(time_left_s: Callable[[int], float]) -> list[int]:
        schedule = SnapshotSchedule(every=20, slack_s=4e-4)
        return [tick for tick in range(1, 101) if schedule.due(tick, time_left_s(tick))]

    assert published(lambda tick: 5e-4) == [20, 40, 60, 80, 100]
    assert published(lambda tick: 1e-4 if tick % 20 == 0 else 5e-4) == [21, 41, 61, 81]
    assert published(lambda tick: -1e-3) == [39, 59, 79, 99]


def test_the_snapshot_slot_gives_the_newest_numbers_and_the_rest_only_when_it_changed() -> None:
    slot = SnapshotSlot(capacity=1024)
    assert slot.read() is None
    numbers = np.arange(NUMERIC_CAPACITY - 16, dtype=float)  # a scene with one ring fewer than the slot holds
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
    with pytest.raises(StationError, match="exceed the slot"):
        slot.write(np.zeros(NUMERIC_CAPACITY + 1))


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


def test_an_aborted_trial_and_a_shutdown_are_stored_as_aborted_with_the_reason_and_their_series(tmp_path: Path) -> None:
    events: list = []
    with Station(tmp_path / "store") as station:
        station.listen(lambda kind, payload: events.append((kind, payload)))
        station.start(StationSettings(operator="person", trainee="Ben", time_limit_s=60.0))
        _wait_for(events, ("started",))
        time.sleep(0.3)
        station.abort("the operator's browser disconnected")
        _, aborted = _wait_for(events, ("aborted",))
        events.clear()
        station.start(StationSettings(operator="person", trainee="Ben", seed=1, time_limit_s=60.0))  # Ben runs his trial again
        _, started = _wait_for(events, ("started",))
        time.sleep(0.3)
    assert aborted["status"] == "complete" and aborted["summary"]["outcome"] == "aborted"
    with TrialStore.open(tmp_path / "store") as store:
        first, second = store.trial(aborted["trial_id"]), store.trial(started["trial_id"])
        series = {record.trial_id: store.series(record.trial_id)["t"] for record in (first, second)}
    for record, reason in ((first, "the operator's browser disconnected"), (second, "the station was shut down")):
        assert (record.status, record.outcome) == ("complete", "aborted")
        assert record.summary is not None and record.summary["abort_reason"] == reason
        t = series[record.trial_id]
        assert len(t) > 10 and t[-1] == pytest.approx(record.summary["duration_s"], abs=0.005)  # its series up to the abort
    assert first.trial_index == second.trial_index == 1  # an aborted trial's place in the study is run again


def test_a_persons_workload_rating_is_saved_with_the_trial(tmp_path: Path) -> None:
    loop, _, _ = _hand_loop(assist=True)
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("test", "browser")
        subject = store.add_subject(session, "Anna", "test", {"operator": "person"})
        with store.begin_trial(
            session,
            subject,
            benchmark=2,
            assist=True,
            trainee="Anna",
            seed=0,
            scene="dlr",
            trial_index=1,
            synthetic=False,
            columns=SERIES_COLUMNS,
        ) as handle:
            for _ in range(10):
                loop.tick()
            summary = loop.summary() | {"workload": None, "workload_synthetic": False}
            handle.finish("timeout", summary, {})
        store.rate_workload(handle.trial_id, OwsRating(overall=13), rater="client 1")
        record = store.trial(handle.trial_id)
        assert record.summary["workload"] == 13.0 and record.summary["workload_synthetic"] is False
        assert store.metrics(handle.trial_id)["workload_ows"] == 13.0
        with pytest.raises(StoreError, match=f"trial {handle.trial_id} was already rated"):
            store.rate_workload(handle.trial_id, OwsRating(overall=12), rater="client 2")


def test_serve_refuses_a_port_in_use_and_a_store_that_is_not_a_folder(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run(
            [*_twinscope(), "serve", "--port", str(port), "--store", str(tmp_path / "s")], capture_output=True, text=True, timeout=120
        )
    assert out.returncode == 2
    assert f"port {port} on 127.0.0.1 is in use" in out.stderr and "--port" in out.stderr
    for wrong in ("99999", "-1"):
        out = subprocess.run(
            [*_twinscope(), "serve", "--port", wrong, "--store", str(tmp_path / "s")], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 2
        assert [line for line in out.stderr.splitlines() if line.startswith("twinscope")] == [
            f"twinscope: error: --port {wrong} is no port; valid ports are 0 (any free one) to 65535"
        ]
        assert not (tmp_path / "s").exists()  # refused before the store is made
    not_a_folder = tmp_path / "file"
    not_a_folder.write_text("")
    out = subprocess.run([*_twinscope(), "serve", "--port", "0", "--store", str(not_a_folder)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert f"trial store path {not_a_folder} is not a folder" in out.stderr
    assert [line for line in out.stderr.splitlines() if line.startswith("twinscope")] == [
        f"twinscope: error: trial store path {not_a_folder} is not a folder"
    ]


def _in_process(store: TrialStore) -> tuple[_Simulation, Any, Any]:
    """The simulation process's side driven in this process: (simulation, its events' end, its requests' end)."""
    requests, server_requests = multiprocessing.Pipe(duplex=False)
    events, events_sent = multiprocessing.Pipe(duplex=False)
    simulation = _Simulation(store, store.create_session("test", "browser"), requests, events_sent, SnapshotSlot(), "normal")
    return simulation, events, server_requests  # the server's end of the requests stays open: the server is there


def _received(events: Any) -> list[tuple[str, dict]]:
    got = []
    while events.poll():
        got.append(events.recv())
    return got


def test_the_loops_rate_goes_with_the_numbers_and_leaves_the_pickled_part_alone(tmp_path: Path) -> None:
    """A new rate figure (twice a second) rewrites no pickled part; a reader gets it whole, with the scheduling."""
    with TrialStore.open(tmp_path) as store:
        simulation, _events, _server = _in_process(store)
        simulation._prepare(StationSettings())
        seq, numbers, version, static = simulation.slot.read()
        fields = pickle.loads(static)
        assert _assemble(seq, numbers, fields).rate == LoopRate(scheduling="normal")
        rate = LoopRate(
            hz=998.5,
            period_us_p50=1000.2,
            period_us_p99=1093.0,
            tick_us_p50=431.0,
            tick_us_p99=870.5,
            overruns=12,
            slips=1,
            scheduling="normal",
        )
        simulation._rate = rate
        simulation.publish()
        seq2, numbers2, version2, static2 = simulation.slot.read(seq, version)
        assert seq2 > seq and version2 == version and static2 is None
        assert _assemble(seq2, numbers2, fields).rate == rate


def test_a_trial_ticks_without_the_cyclic_collector_and_leaves_no_cycles_to_collect(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The collector is off for every tick (a collection costs a tick up to about 2 ms), on again
    after the trial; the collections then find no garbage cycles: none piled up while it was off."""
    warm_up()  # as the simulation process does before it serves its first trial
    collector_on_at_tick: set[bool] = set()
    advance = TrialLoop.advance

    def watched_advance(self: TrialLoop) -> bool:
        collector_on_at_tick.add(gc.isenabled())
        return advance(self)

    monkeypatch.setattr(TrialLoop, "advance", watched_advance)
    collected: list[int] = []

    def count(phase: str, info: dict[str, int]) -> None:
        if phase == "stop":
            collected.append(info["collected"])

    with TrialStore.open(tmp_path) as store:
        simulation, events, _server = _in_process(store)
        simulation._prepare(StationSettings(seed=2, time_limit_s=2.0))
        gc.collect()
        gc.callbacks.append(count)
        try:
            simulation.run_trial(StationSettings(seed=2, time_limit_s=2.0), client=None)
        finally:
            gc.callbacks.remove(count)
        assert [kind for kind, _ in _received(events)][-1] == "finished"
    assert collector_on_at_tick == {False} and gc.isenabled()
    assert collected and not any(collected)  # every collection during run_trial, its last one included


def test_an_unwritable_store_refuses_the_start_or_aborts_the_trial_and_the_station_goes_on(tmp_path: Path) -> None:
    """A read-only store: the start is refused saying so; read-only when a trial ends: the trial is
    aborted saying it could not be saved; writable again: the next trial is stored, the first one intact."""
    settings = StationSettings(benchmark=1, trainee="expert", time_limit_s=0.2)
    with TrialStore.open(tmp_path) as store:
        simulation, events, _server = _in_process(store)
        store._db.execute("PRAGMA query_only = ON")  # writes fail as on a read-only file system
        simulation.run_trial(settings, client=1)
        (kind, refused), *_ = [e for e in _received(events) if e[0] != "prepared"]
        assert kind == "refused" and refused["client"] == 1
        assert refused["message"].startswith("the trial was not started: trial store") and "readonly" in refused["message"]
        store._db.execute("PRAGMA query_only = OFF")
        simulation.run_trial(settings, client=1)
        assert [kind for kind, _ in _received(events)] == ["prepared", "started", "finished"]

        ticks = simulation._tick_until_done

        def ticks_then_read_only(loop: TrialLoop) -> None:
            ticks(loop)
            store._db.execute("PRAGMA query_only = ON")

        simulation._tick_until_done = ticks_then_read_only  # type: ignore[method-assign]
        simulation.run_trial(replace(settings, seed=1), client=2)
        kinds = dict(_received(events))
        aborted = kinds["aborted"]
        assert "finished" not in kinds and not simulation.shutdown
        assert aborted["reason"].startswith("the trial could not be saved: trial store") and aborted["status"] == "running"
        store._db.execute("PRAGMA query_only = OFF")
        simulation._tick_until_done = ticks  # type: ignore[method-assign]
        simulation.run_trial(replace(settings, seed=2), client=1)
        assert "finished" in dict(_received(events))
        complete = store.trials()
        assert [r.seed for r in complete] == [0, 2] and len(store.series(complete[0].trial_id)["t"]) == 50


def test_a_second_start_reaching_the_simulation_is_refused_naming_the_first(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path) as store:
        simulation, events, _server = _in_process(store)
        first, second = StationSettings(seed=1), StationSettings(benchmark=1, trainee="novice")
        simulation._request("start", {"settings": first, "client": 1})
        simulation._request("start", {"settings": second, "client": 2})
        assert simulation.pending_start == (first, 1)
        [(kind, refused)] = _received(events)
    assert kind == "refused" and refused["client"] == 2
    assert refused["message"] == "a trial (benchmark 2, intermediate) is starting; wait for it to end or abort it first"


def test_a_store_path_that_cannot_be_created_stops_serve_before_it_starts(tmp_path: Path) -> None:
    from twinscope.app.station.page import serve

    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(StoreError, match=f"cannot create the trial store folder {blocker / 'store'}: Not a directory"):
        serve(port=0, store=blocker / "store")


def _scene_text(name: str) -> str:
    return resources.files("twinscope.assets").joinpath("scenes", f"{name}.toml").read_text()


def _scene_file(name: str) -> dict[str, Any]:
    """A shipped scene's TOML as written (the test's own reading, not the scene module's)."""
    return tomllib.loads(_scene_text(name))


def test_settings_take_a_scene_and_an_sct_set_by_name_or_path_as_a_trial_spec_does(tmp_path: Path) -> None:
    """peg_transfer: its SCT set has benchmark 1 only; the default time limit is 180 s per ring moved;
    a copied scene file is kept by its absolute path; another scene keeps a benchmark only if its set has it."""
    steps = len(_scene_file("peg_transfer")["roles"]["steps"])
    settings = StationSettings(scene="peg_transfer", benchmark=1)
    spec = settings.spec()
    assert (spec.scene, spec.sct, spec.benchmark) == ("peg_transfer", None, 1)
    assert steps == 3 and settings.time_limit_s == pytest.approx(180.0 * steps)
    with pytest.raises(Exception, match=r"valid benchmarks are: 1 \(of SCT set peg_transfer\)"):
        StationSettings(scene="peg_transfer", benchmark=2)
    copy = tmp_path / "my_pad.toml"
    copy.write_text(_scene_text("peg_transfer"))
    moved = StationSettings(benchmark=2).on_scene(str(copy), None)
    assert moved.scene == moved.spec().scene == str(copy.resolve()) and moved.benchmark == 1
    assert moved.on_scene("dlr", None).benchmark == 1  # dlr's set has benchmark 1 too: kept
    assert StationSettings(benchmark=2).on_scene("dlr", "dlr").benchmark == 2
    with pytest.raises(Exception, match="does not exist"):
        StationSettings(scene=str(tmp_path / "missing.toml"))


def test_a_snapshot_carries_every_rings_pose_by_name_and_the_step_under_way(tmp_path: Path) -> None:
    """peg_transfer: the three rings of the scene file, each at its twin pose; the first step's ring and
    pin; once the first ring is placed, the second step's, and the distance is measured to its pin."""
    written = _scene_file("peg_transfer")
    with TrialStore.open(tmp_path) as store:
        simulation, _events, _server = _in_process(store)
        simulation._prepare(StationSettings(scene="peg_transfer", benchmark=1, seed=3))
        seq, numbers, version, static = simulation.slot.read()
        fields = pickle.loads(static)
        snapshot = _assemble(seq, numbers, fields)
        loop = simulation.loop
        assert loop is not None
        assert list(snapshot.T_world_rings) == [ring["name"] for ring in written["rings"]]
        for ring in written["rings"]:
            T = snapshot.T_world_rings[ring["name"]]
            np.testing.assert_array_equal(T, loop.twin.objects.pose(ring["name"]))
            np.testing.assert_allclose(T[:3, 3], ring["center"], atol=1.5e-3)  # the seeded start offset is at most 1 mm a side
        first, second = written["roles"]["steps"][:2]
        assert (snapshot.step_index, snapshot.steps_total, snapshot.ring, snapshot.goal_pin) == (0, 3, first["ring"], first["goal_pin"])
        loop._step_placed()  # as the loop does once the first ring has rested on its pin
        simulation.phase = "running"  # the pickled part is written again on a change of the step
        simulation.publish()
        seq2, numbers2, _, static2 = simulation.slot.read(seq, version)
        snapshot = _assemble(seq2, numbers2, pickle.loads(static2))
        assert (snapshot.step_index, snapshot.ring, snapshot.goal_pin) == (1, second["ring"], second["goal_pin"])
        assert snapshot.sct == "pick"
        p_tcp = loop.twin.state.T_world_tcp[:3, 3]
        p_ring = loop.twin.objects.pose(second["ring"])[:3, 3]
        assert snapshot.distance_to_target_m == pytest.approx(float(np.linalg.norm(p_tcp - p_ring)), abs=1e-12)


def test_serve_refuses_a_scene_or_sct_set_that_does_not_exist_in_one_line_before_it_starts(tmp_path: Path) -> None:
    missing = tmp_path / "no_scene.toml"
    for extra, problem in (
        (["--scene", str(missing)], f"scene file {missing} does not exist"),
        (["--sct", str(tmp_path)], "benchmarks.toml"),
        (["--scene", "peg_transfer", "--sct", "no_such_set"], "no_such_set"),
    ):
        out = subprocess.run(
            [*_twinscope(), "serve", "--port", "0", "--store", str(tmp_path / "s"), *extra], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 2, out.stderr
        lines = [line for line in out.stderr.splitlines() if line.startswith("twinscope")]  # not PyBullet's banner
        assert len(lines) == 1 and lines[0].startswith("twinscope: error: ") and problem in lines[0], out.stderr
        assert "open http" not in out.stdout
        assert not (tmp_path / "s").exists()  # before the store was even made


def test_the_benches_time_histogram_gives_the_order_statistics_to_the_microsecond() -> None:
    from twinscope.app.bench.realtime import TimeHistogram

    rng = np.random.default_rng(5)
    values = np.concatenate([rng.normal(1000.0, 20.0, 50_000), rng.exponential(300.0, 500) + 1000.0, [250_000.0]])
    histogram = TimeHistogram()
    for part in np.array_split(values, 7):
        histogram.add(part)
    assert histogram.n == len(values)
    rounded = np.minimum(np.rint(values), 200_000)
    for q in (50.0, 99.0, 99.9):
        assert histogram.percentile(q) == np.percentile(rounded, q, method="inverted_cdf")
