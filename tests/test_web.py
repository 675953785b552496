"""`twinscope serve` in a real headless Chromium: the page draws the scene, a person's trial is aborted
and stored as such when their tab closes, a second tab sees the trial live and cannot start another,
and a benchmark-two trial started from the page's controls reaches `placed` and is stored with the
summary `twinscope trial` gives for the same seed; a stored trial and a replayed human log play back
with the fixtures they had."""

from __future__ import annotations

import dataclasses
import io
import json
import queue
import re
import signal
import subprocess
import threading
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.test_project import _twinscope
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.trials.store import TrialStore

VOLATILE = ("wall_time_s", "tick_us_p50", "tick_us_p99")
SEED = 1
SMALL = {"width": 640, "height": 480}  # the extra tabs: software WebGL costs CPU per pixel


@pytest.fixture
def server(tmp_path: Path):
    """`twinscope serve` on a free port; (url, store, process); stopped with SIGTERM afterwards."""
    store = tmp_path / "store"
    process = subprocess.Popen(
        [*_twinscope(), "serve", "--port", "0", "--store", str(store)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()  # type: ignore[union-attr]
    url = None
    deadline = time.time() + 120.0
    seen = []
    while url is None and time.time() < deadline:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            assert process.poll() is None, "".join(seen)
            continue
        seen.append(line)
        found = re.search(r"open (http://127\.0\.0\.1:\d+/)", line)
        url = found.group(1) if found else None
    assert url, "".join(seen)
    try:
        yield url, store, process, lines
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()


def _choose(page: Any, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def _field(page: Any, label: str) -> Any:
    """The input of a labelled row (viser links the label of a text input to nothing)."""
    return page.locator(".mantine-Flex-root", has=page.get_by_text(label, exact=True)).last.locator("input").first


def _not_blank(png: bytes) -> None:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
    scene = image[:, : image.shape[1] * 2 // 3]  # left of the panel
    colours = len(np.unique(scene.reshape(-1, 3), axis=0))
    assert colours > 200, colours
    assert scene.std() > 10.0


def test_the_station_in_a_real_browser(server: tuple, tmp_path: Path) -> None:
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from twinscope.app.station.headless import chromium_page, wait_for_station

    url, store, process, _ = server
    reference = subprocess.Popen(  # the same trial headless, meanwhile
        [
            *_twinscope(),
            "trial",
            "--benchmark",
            "2",
            "--assist",
            "on",
            "--trainee",
            "intermediate",
            "--seed",
            str(SEED),
            "--store",
            str(tmp_path / "reference"),
            "--json",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    with chromium_page(url, viewport={"width": 1100, "height": 760}, timeout_s=120.0) as page:
        wait_for_station(page)
        _not_blank(page.screenshot())

        # A person's trial in a second tab; the tab closes mid-trial: aborted, stored as such.
        person = page.context.browser.new_page(viewport=SMALL)
        person.set_default_timeout(120_000)
        person.goto(url)
        wait_for_station(person)
        _choose(person, "Operator", "me (gizmo)")
        _field(person, "Your name").fill("Dana")
        _field(person, "Your name").press("Tab")
        time.sleep(0.5)
        person.get_by_role("button", name="Start").click()
        page.get_by_text("running · trial").first.wait_for(timeout=60_000)
        person.close()
        page.get_by_text("the operator's browser disconnected").first.wait_for(timeout=60_000)

        # Benchmark two, scripted intermediate trainee, from the page's controls.
        _choose(page, "Benchmark", "2")
        _choose(page, "Assistance", "on")
        _choose(page, "Operator", "intermediate")
        _field(page, "Seed").fill(str(SEED))
        _field(page, "Seed").press("Tab")
        time.sleep(0.5)
        watcher = page.context.browser.new_page(viewport=SMALL)
        watcher.set_default_timeout(120_000)
        watcher.goto(url)
        wait_for_station(watcher)
        page.get_by_role("button", name="Start").click()
        watcher.get_by_text("running · trial").first.wait_for(timeout=60_000)  # the second tab sees it live
        watcher.get_by_role("button", name="Start").click()  # a second person pressing start
        watcher.get_by_text("Cannot start").first.wait_for(timeout=30_000)
        assert watcher.get_by_text("already running").count() >= 1
        watcher.close()  # a watcher leaving does not stop the trial
        _not_blank(page.screenshot())
        page.get_by_text("state placed").first.wait_for(timeout=240_000)
        page.get_by_text("finished · trial").first.wait_for(timeout=30_000)

    process.send_signal(signal.SIGTERM)
    assert process.wait(timeout=60) == 143
    with TrialStore.open(store) as opened:
        records = opened.trials(status=None)
    assert len(records) == 2, records
    aborted, placed = records
    assert (aborted.status, aborted.outcome, aborted.trainee) == ("complete", "aborted", "Dana")
    assert aborted.summary is not None and aborted.summary["abort_reason"] == "the operator's browser disconnected"
    assert placed.status == "complete" and placed.outcome == "placed" and placed.seed == SEED
    assert (placed.benchmark, placed.assist, placed.trainee, placed.subject_name) == (2, True, "intermediate", "intermediate")

    out, _ = reference.communicate(timeout=600)
    assert reference.returncode == 0
    expected = json.loads(out)
    summary = dict(placed.summary or {})
    assert summary["station"]["period_us_p50"] == pytest.approx(1000.0, rel=0.05)
    for key in (*VOLATILE, "trial_id", "station", "operator"):
        expected.pop(key, None), summary.pop(key, None)
    assert summary == expected


def test_the_page_without_a_browser_draws_a_trial_and_replays_it(tmp_path: Path) -> None:
    """viser.ViserServer(port=0) and the UI thread's steps, no browser: live frames, results, the
    session table, and a replay whose arm (IK) puts the TCP where the stored trial had it."""
    import viser

    from twinscope.app.station.page import StationUi, _Replay
    from twinscope.app.station.runner import Station, StationSettings

    store = tmp_path / "store"
    with Station(store) as station:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            ui = StationUi(server, station, store, "dlr")
            done = threading.Event()
            station.listen(lambda kind, payload: done.set() if kind == "finished" else None)
            station.start(StationSettings(benchmark=2, seed=2, time_limit_s=2.0))
            deadline = time.time() + 60.0
            while not done.is_set() and time.time() < deadline:
                ui._ui_step(time.perf_counter(), 1.0 / 30.0)
                time.sleep(1.0 / 30.0)
            assert done.is_set()
            ui._ui_step(time.perf_counter() + 1.0, 1.0 / 30.0)
            assert "Trial 1: timeout" in ui.results_md.content
            assert "| 1 | intermediate | 2 | on | timeout |" in ui.session_md.content
            assert "state" in ui.state_md.content and ui.timeline_md.content.count("|") > 6
            assert len(ui._trace) > 10
            replay = _Replay(store, 1)
            frame = replay.frame(1.5)
            T_stored = replay._pose(replay.series["tcp_pose"][int(np.searchsorted(replay.t, 1.5))])
            np.testing.assert_array_equal(frame.q, replay.robot.q)  # the arm drawn is the replay's IK posture
            p_drawn = replay.robot.frame_pose("tcp")[:3, 3]
            np.testing.assert_allclose(p_drawn, T_stored[:3, 3], atol=2e-4)
        finally:
            station.close()
            server.stop()


def test_bench_realtime_reports_its_fields_with_a_browser_connected() -> None:
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from twinscope.app.bench.realtime import run

    figures = run(seconds=3.0, baseline_seconds=1.0)  # `twinscope bench realtime` runs 30 s + 60 s
    for key in ("period_us_p50", "period_us_p99", "tick_us_p99_without_client", "tick_us_p99_with_client"):
        assert isinstance(figures[key], float) and figures[key] > 0.0
    assert isinstance(figures["overruns"], int) and figures["clients"] == 1
    assert figures["period_us_p50"] == pytest.approx(1000.0, rel=0.05)
    assert figures["seconds_with_client"] == pytest.approx(3.0, abs=0.01)


def _same_fixture(live: Any, replayed: Any) -> bool:
    """Equal parameter objects: the same type and every field equal (poses to 1e-9)."""
    if type(live) is not type(replayed):
        return False
    for field in dataclasses.fields(live):
        a, b = getattr(live, field.name), getattr(replayed, field.name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            if not np.allclose(a, b, atol=1e-9):
                return False
        elif dataclasses.is_dataclass(a):
            if not _same_fixture(a, b):
                return False
        elif a != b:
            return False
    return True


def test_a_stored_trial_replays_with_the_fixtures_it_had_at_each_moment(tmp_path: Path) -> None:
    """The trial loop's fixtures after every state change, rebuilt by the replay from the stored
    state events and series: the same kinds, poses and parameters, and none missing."""
    from twinscope.app.station.page import _Replay
    from twinscope.app.station.runner import StationSettings
    from twinscope.app.trials.trial import SERIES_COLUMNS, TrialLoop

    settings = StationSettings(benchmark=1, trainee="expert", seed=3, time_limit_s=9.0)
    loop = TrialLoop(settings.spec())
    live = [(0.0, loop.engine.state, loop.pipeline.fixtures)]
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("replay test", "simulated")
        handle = store.begin_trial(
            session,
            None,
            benchmark=1,
            assist=True,
            trainee="expert",
            seed=3,
            scene="dlr",
            trial_index=None,
            synthetic=True,
            columns=SERIES_COLUMNS,
        )
        loop.attach(handle)
        while loop.advance():
            if loop.engine.state != live[-1][1]:
                live.append((loop.t, loop.engine.state, loop.pipeline.fixtures))
        handle.finish(loop.outcome, loop.summary(), {})
    assert any(len(fixtures) >= 2 for _, _, fixtures in live), live  # the ring's attractor came on
    replay = _Replay(tmp_path, handle.trial_id)
    assert [s.state for s in replay.fixture_sets] == [state for _, state, _ in live]
    np.testing.assert_allclose([s.t for s in replay.fixture_sets], [t for t, _, _ in live], atol=1e-9)
    for t, state, fixtures in live:
        replayed = replay.fixtures_at(t + 0.002)
        assert replayed.state == state
        assert len(replayed.fixtures) == len(fixtures), (state, replayed.fixtures, fixtures)
        assert all(_same_fixture(a, b) for a, b in zip(fixtures, replayed.fixtures, strict=True)), state


def test_a_human_log_replay_is_offered_and_played_with_its_fixtures(tmp_path: Path, dlr_dataset: Path) -> None:
    """`twinscope replay` stores a logged trial; the station's replay list names it, loads it and,
    at a moment of the log's close_to_ring, draws the pad guard and the ring's attractor."""
    import viser

    from twinscope.app.analysis.replay import replay_trial
    from twinscope.app.station.page import StationUi
    from twinscope.app.station.runner import Station

    store = tmp_path / "store"
    with TrialStore.open(store) as opened:
        trial_id = replay_trial(dlr_dataset / "VP9" / "VP9_spline_with_1", store=opened)["trial_id"]
        entered = next(e.t_s for e in opened.events(trial_id) if e.kind == "state" and e.data["state"] == "close_to_ring")
    with Station(store, realtime=False) as station:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            ui = StationUi(server, station, store, "dlr")
            choice = next(o for o in ui.replay_choice.options if o.startswith(f"#{trial_id} "))
            assert "VP9" in choice and "human log replay" in choice
            ui.replay_choice.value = choice
            ui._on_replay_load(_NoClient())
            assert ui._replay is not None and ui._replay.trial_id == trial_id
            ui._replay_t, ui._replay_playing = entered + 0.1, False
            ui._ui_step(time.perf_counter() + 1.0, 0.0)
            assert "Active fixtures: pad_guard, ring_attractor" in ui.state_md.content
            assert len(ui._fixture_nodes) == 2  # the box and the cylinder
            ui._replay_t = 0.1
            ui._ui_step(time.perf_counter() + 2.0, 0.0)
            assert "Active fixtures: none" in ui.state_md.content and ui._fixture_nodes == []
        finally:
            station.close()
            server.stop()


class _NoClient:
    """A GUI event from no browser (a test pressing a button)."""

    client = None
    client_id = None


def test_a_browser_leaving_mid_trial_aborts_only_a_persons_own_trial(tmp_path: Path) -> None:
    """No browser needed: the disconnect callback with client ids. A watcher leaving changes nothing;
    the person's own tab leaving aborts their trial, stored as such; a scripted trial whose starter
    leaves runs to its end and is stored complete."""
    from types import SimpleNamespace

    import viser

    from twinscope.app.station.page import StationUi
    from twinscope.app.station.runner import Station, StationSettings

    store = tmp_path / "store"
    events: list[tuple[str, dict]] = []

    def wait_for(kind: str) -> dict:
        deadline = time.time() + 60.0
        while time.time() < deadline:
            ui._ui_step(time.perf_counter(), 1.0 / 30.0)
            for got, payload in events:
                if got == kind:
                    return payload
            time.sleep(1.0 / 30.0)
        raise AssertionError(f"no {kind} event; got {[k for k, _ in events]}")

    with Station(store, realtime=False) as station:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            ui = StationUi(server, station, store, "dlr")
            station.listen(lambda kind, payload: events.append((kind, payload)))
            station.start(StationSettings(operator="person", trainee="Eve", time_limit_s=60.0), client=5)
            wait_for("started")
            while ui._snapshot is None or ui._snapshot.phase != "running":
                ui._ui_step(time.perf_counter(), 1.0 / 30.0)
            ui._on_disconnect(SimpleNamespace(client_id=7))  # a watcher
            time.sleep(0.3)
            assert station.phase == "running"
            ui._on_disconnect(SimpleNamespace(client_id=5))  # the person
            aborted = wait_for("aborted")
            assert aborted["reason"] == "the operator's browser disconnected" and aborted["status"] == "complete"
            assert "browser disconnected" in ui.results_md.content  # (the page's text is HTML-escaped)
            events.clear()
            station.start(StationSettings(benchmark=1, trainee="expert", time_limit_s=1.0), client=6)
            wait_for("started")
            ui._on_disconnect(SimpleNamespace(client_id=6))
            wait_for("finished")
            assert not any(kind == "aborted" for kind, _ in events)
        finally:
            station.close()
            server.stop()
    with TrialStore.open(store) as opened:
        person, scripted = opened.trials(status=None)
    assert (person.status, person.outcome) == ("complete", "aborted")
    assert person.summary is not None and person.summary["abort_reason"] == "the operator's browser disconnected"
    assert scripted.status == "complete" and scripted.outcome == "timeout"


def _shipped(*parts: str) -> dict[str, Any]:
    """A shipped TOML file as written (the test's own reading)."""
    from importlib import resources

    return tomllib.loads(resources.files("twinscope.assets").joinpath(*parts).read_text())


def test_the_panel_picks_the_peg_transfer_scene_and_a_short_trial_runs_on_it_with_every_ring(tmp_path: Path) -> None:
    """In a real browser: choosing peg_transfer redraws the scene with its three rings and offers its SCT
    set's one benchmark with its description; a 3 s scripted trial runs on it (ring 1 of 3) and is stored
    with the scene; the rings drawn are where the simulation has them."""
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from twinscope.app.station.headless import chromium_page, wait_for_station
    from twinscope.app.station.page import StationUi, start_viser, stop_viser
    from twinscope.app.station.runner import Station

    scene = _shipped("scenes", "peg_transfer.toml")
    benchmarks = _shipped("sct", "peg_transfer", "benchmarks.toml")["benchmark"]
    rings = [ring["name"] for ring in scene["rings"]]
    store = tmp_path / "store"
    finished: list[dict[str, Any]] = []
    with Station(store) as station:
        station.listen(lambda kind, payload: finished.append(payload) if kind == "finished" else None)
        server = start_viser("127.0.0.1", 0)
        ui = StationUi(server, station, store, "dlr")
        ui_thread = threading.Thread(target=ui.run, daemon=True)
        ui_thread.start()
        try:
            with chromium_page(f"http://127.0.0.1:{server.get_port()}/", viewport=SMALL, timeout_s=120.0) as page:
                wait_for_station(page)
                assert list(ui.view.rings) == ["ring"]  # dlr's one ring
                _choose(page, "Scene", "peg_transfer")
                deadline = time.time() + 60.0
                while (ui.view.key != "peg_transfer" or ui._snapshot is None or ui._snapshot.settings.scene != "peg_transfer") and (
                    time.time() < deadline
                ):
                    time.sleep(0.1)
                assert ui.view.scene.name == "peg_transfer" and list(ui.view.rings) == rings and len(rings) == 3
                assert tuple(ui.benchmark.options) == tuple(benchmarks) == ("1",)
                assert benchmarks["1"]["description"] in ui.tasks_md.content
                assert ui.time_limit.value == pytest.approx(180.0 * len(scene["roles"]["steps"]))
                _field(page, "Time limit [s]").fill("3")
                _field(page, "Time limit [s]").press("Tab")
                time.sleep(0.5)
                page.get_by_role("button", name="Start").click()
                page.get_by_text("ring 1 of 3").first.wait_for(timeout=60_000)
                page.get_by_text("finished · trial").first.wait_for(timeout=120_000)
                _not_blank(page.screenshot())
                time.sleep(1.0)  # the UI thread draws the last snapshot
                snapshot = ui._snapshot
                assert snapshot is not None and snapshot.phase == "finished"
                assert snapshot.settings.spec().scene == "peg_transfer" and snapshot.settings.benchmark == 1
                assert list(snapshot.T_world_rings) == rings
                for name in rings:
                    drawn = np.asarray(ui.view.rings[name].position)
                    np.testing.assert_allclose(drawn, snapshot.T_world_rings[name][:3, 3], atol=1e-4)
                assert tuple(ui.view.pins[scene["roles"]["steps"][0]["goal_pin"]].color) == (200, 60, 60)  # the goal pin, red
        finally:
            ui.stop()
            ui_thread.join(timeout=5.0)
            station.close()
            stop_viser(server)
    [payload] = finished
    with TrialStore.open(store) as opened:
        record = opened.trial(payload["trial_id"])
    assert record.scene == "peg_transfer" and record.benchmark == 1 and record.status == "complete"
    summary = record.summary or {}
    assert (summary["sct"], summary["steps_total"], summary["duration_s"]) == ("peg_transfer", 3, pytest.approx(3.0))


def test_a_stored_peg_transfer_trial_replays_every_ring_where_the_series_last_had_it(tmp_path: Path) -> None:
    """A peg-transfer trial that placed its first ring: in the replay the first ring stays on its pin
    once its step is done, the second ring is where it rested until its step began and then the
    series' ring, and the third (its step never began) at its scene position; the goal pin follows."""
    from twinscope.app.station.page import _Replay
    from twinscope.app.trials.trial import TrialSpec, run_and_store

    scene = _shipped("scenes", "peg_transfer.toml")
    (first, second, third) = scene["roles"]["steps"]
    pins = {pin["name"]: pin for pin in scene["pins"]}
    centers = {ring["name"]: np.array(ring["center"]) for ring in scene["rings"]}
    spec = TrialSpec(scene="peg_transfer", benchmark=1, assist=True, trainee="expert", seed=0, time_limit_s=26.0)
    with TrialStore.open(tmp_path) as store:
        summary = run_and_store(store, store.create_session("replay test", "simulated"), None, spec)
        [placed_at] = [e.t_s for e in store.events(summary["trial_id"]) if e.kind == "task_step"]
    assert summary["steps_placed"] == 1
    replay = _Replay(tmp_path, summary["trial_id"])
    before, after = replay.frame(placed_at - 1.0), replay.frame(summary["duration_s"])
    assert (before.goal_pin, after.goal_pin) == (first["goal_pin"], second["goal_pin"])
    pin = pins[first["goal_pin"]]
    for frame in (replay.frame(placed_at + 0.5), after):  # the first ring on its pin, around it
        p = frame.T_world_rings[first["ring"]][:3, 3]
        assert np.linalg.norm(p[:2] - np.array(pin["base"][:2])) < 2e-3
        assert pin["base"][2] <= p[2] <= pin["base"][2] + pin["height"]
    rows = replay.series["ring_pose"]
    start_row = int(np.searchsorted(replay.t, placed_at - 1e-9))
    np.testing.assert_allclose(before.T_world_rings[second["ring"]][:3, 3], rows[start_row][:3], atol=1e-12)
    np.testing.assert_allclose(after.T_world_rings[second["ring"]][:3, 3], rows[-1][:3], atol=1e-12)
    np.testing.assert_allclose(after.T_world_rings[third["ring"]][:3, 3], centers[third["ring"]], atol=1e-12)
    assert np.linalg.norm(before.T_world_rings[second["ring"]][:2, 3] - centers[second["ring"]][:2]) < 1.5e-3  # still at rest


def test_the_panel_offers_the_shipped_scenes_and_the_one_given_to_serve(tmp_path: Path) -> None:
    from importlib import resources

    from twinscope.app.station.page import SceneChoice, scene_choices

    shipped = sorted(
        p.name.removesuffix(".toml") for p in resources.files("twinscope.assets").joinpath("scenes").iterdir() if p.name.endswith(".toml")
    )
    assert {"dlr", "peg_transfer"} <= set(shipped)
    assert scene_choices("dlr") == tuple(SceneChoice(label=name, scene=name, sct=None) for name in shipped)
    assert scene_choices("dlr", "dlr") == scene_choices("peg_transfer", "peg_transfer") == scene_choices()  # a scene's own set
    copy = tmp_path / "my_pad.toml"
    copy.write_text(resources.files("twinscope.assets").joinpath("scenes", "peg_transfer.toml").read_text())
    given, *rest = scene_choices(str(copy))
    assert given == SceneChoice(label=str(copy.resolve()), scene=str(copy.resolve()), sct=None)
    assert [c.label for c in rest] == shipped
    other, *_ = scene_choices("dlr", "peg_transfer")
    assert other == SceneChoice(label="dlr · SCT set peg_transfer", scene="dlr", sct="peg_transfer")
