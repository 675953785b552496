"""Access to the station and its e-stop: `twinscope serve` off loopback refuses pages and websockets
without the access token; only the tab that started a person's trial drives, pauses or aborts it;
the E-STOP button and the Escape key end a running trial from any tab, stored as aborted."""

from __future__ import annotations

import queue
import re
import signal
import subprocess
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from tests.test_project import _twinscope
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.trials.store import TrialStore

HOST = "127.0.0.2"  # a loopback address that is not one of loopback's names: the station requires the token
SMALL = {"width": 640, "height": 480}  # the second tab: software WebGL costs CPU per pixel


class _Serve:
    """`twinscope serve` in a subprocess: its printed address, its output, stopped with SIGTERM."""

    def __init__(self, *args: str) -> None:
        self.process = subprocess.Popen([*_twinscope(), "serve", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(line) for line in self.process.stdout], daemon=True).start()  # type: ignore[union-attr]

    def address(self, pattern: str, timeout_s: float = 120.0) -> re.Match[str]:
        seen: list[str] = []
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                assert self.process.poll() is None, "".join(seen)
                continue
            seen.append(line)
            found = re.search(pattern, line)
            if found:
                return found
        raise AssertionError("".join(seen))

    def stop(self) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        try:
            return self.process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.process.kill()
            raise


def _get(url: str, cookie: str | None = None) -> tuple[int, str, dict[str, str]]:
    """(status, body's first line, headers) of a GET."""
    request = urllib.request.Request(url, headers={"Cookie": cookie} if cookie else {})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, response.read().decode("utf-8", "replace").split("\n")[0], dict(response.headers)
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode().split("\n")[0], dict(exc.headers)


def test_serve_on_a_non_loopback_name_refuses_pages_and_websockets_without_the_token(tmp_path: Path) -> None:
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    serve = _Serve("--host", HOST, "--port", "0", "--store", str(tmp_path / "store"))
    try:
        found = serve.address(rf"open (http://{re.escape(HOST)}:(\d+)/)\?token=([A-Za-z0-9_-]+) in a browser")
        root, port, token = found.group(1), int(found.group(2)), found.group(3)
        assert len(token) >= 43
        status, body, _ = _get(root)
        assert (status, body) == (
            403,
            "twinscope serve: the access token is missing; open the address twinscope serve printed (with ?token=...)",
        )
        status, body, _ = _get(root + "?token=" + token[:-1] + ("A" if token[-1] != "A" else "B"))
        assert (status, body) == (
            403,
            "twinscope serve: the access token is wrong; open the address twinscope serve printed (with ?token=...)",
        )
        status, body, headers = _get(root + "?token=" + token)
        assert status == 200 and body.lower().startswith("<!doctype html")
        cookie = headers["Set-Cookie"].split(";")[0]
        assert cookie == f"twinscope-token-{port}={token}"
        assert "HttpOnly" in headers["Set-Cookie"] and "SameSite=Strict" in headers["Set-Cookie"]
        assert _get(root, cookie)[0] == 200  # the page again, with the cookie only
        assert _get(root, f"twinscope-token-{port}=wrong-token-value")[0] == 403

        protocol = f"viser-v{viser.__version__}"
        ws = f"ws://{HOST}:{port}/"
        for refused in ({}, {"additional_headers": {"Cookie": f"twinscope-token-{port}=x"}}):
            with pytest.raises(InvalidStatus, match="HTTP 403"):
                connect(ws, subprotocols=[protocol], open_timeout=30, **refused)  # type: ignore[arg-type]
        for accepted in ({"uri": ws + "?token=" + token}, {"uri": ws, "additional_headers": {"Cookie": cookie}}):
            uri = accepted.pop("uri")
            with connect(uri, subprotocols=[protocol], open_timeout=30, **accepted) as client:  # type: ignore[arg-type]
                assert client.subprotocol == protocol
                assert len(client.recv(timeout=30)) > 0  # viser's scene comes
    finally:
        assert serve.stop() == 143  # SIGTERM: 128 + 15


def test_serve_on_loopback_needs_no_token_unless_given_one(tmp_path: Path) -> None:
    from twinscope.app.station.page import start_viser, stop_viser

    server = start_viser("127.0.0.1", 0)
    try:
        assert _get(f"http://127.0.0.1:{server.get_port()}/")[0] == 200
    finally:
        stop_viser(server)
    server = start_viser("127.0.0.1", 0, "a-token-given-by-me")
    try:
        assert _get(f"http://127.0.0.1:{server.get_port()}/")[0] == 403
        assert _get(f"http://127.0.0.1:{server.get_port()}/?token=a-token-given-by-me")[0] == 200
    finally:
        stop_viser(server)
    out = subprocess.run([*_twinscope(), "serve", "--help"], capture_output=True, text=True, timeout=60, check=True)
    shown = " ".join(out.stdout.split())  # argparse wraps lines
    assert "(default 127.0.0.1, this machine only; any other address requires the access token)" in shown
    assert "--token TOKEN the access token to require" in shown and "the red E-STOP button" in shown
    out = subprocess.run(
        [*_twinscope(), "serve", "--host", HOST, "--port", "0", "--token", "short", "--store", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert [line for line in out.stderr.splitlines() if line.startswith("twinscope")] == [
        "twinscope: error: --token must be 16 to 64 characters long, got 5"
    ]
    assert not (tmp_path / "s").exists()


class _Tab(SimpleNamespace):
    """A browser tab as the page's callbacks see it: its id, and the notifications it was shown."""

    def __init__(self, client_id: int) -> None:
        super().__init__(client_id=client_id, notes=[])

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


def test_only_the_tab_that_started_a_persons_trial_drives_it_and_any_tab_stops_it(tmp_path: Path) -> None:
    """No browser: the page's callbacks with client ids. Another tab's hand, pause and abort reach
    nothing (the simulation's count of hand inputs stays), its moves are undone, it is told once;
    the driver's do reach it; the other tab's E-STOP ends the trial, stored with the reason."""
    import viser

    from twinscope.app.station.page import StationUi
    from twinscope.app.station.runner import Station, StationSettings

    store = tmp_path / "store"
    events: list[tuple[str, dict]] = []
    driver, other = _Tab(3), _Tab(4)

    def until(check: Any, what: str) -> None:
        deadline = time.time() + 60.0
        while time.time() < deadline:
            ui._ui_step(time.perf_counter(), 1.0 / 30.0)
            if check():
                return
            time.sleep(1.0 / 30.0)
        raise AssertionError(f"{what}; events {[k for k, _ in events]}")

    def inputs() -> int:
        assert ui._snapshot is not None
        return ui._snapshot.hand_inputs

    with Station(store, realtime=False) as station:
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            ui = StationUi(server, station, store, "dlr")
            station.listen(lambda kind, payload: events.append((kind, payload)))
            ui._estop(other, 4, "E-STOP button", quiet=False)
            assert other.notes == [("Nothing to stop", "no trial is running")]
            other.notes.clear()
            station.start(StationSettings(operator="person", trainee="Ada", time_limit_s=60.0), client=driver.client_id)
            until(lambda: ui._snapshot is not None and ui._snapshot.phase == "running", "the trial did not start")
            until(lambda: ui.estop_button.visible, "no E-STOP button")  # shown on the started event (the station's thread)
            start = ui._hand_sent
            assert start is not None

            ui.grip.value, ui.clutch.value = 0.7, True  # the other tab moved the shared controls
            ui._on_hand(other, "The grip and clutch")  # type: ignore[arg-type]
            ui.gizmo.position = (0.5, 0.5, 0.5)
            ui._on_hand(other, "Moving the gizmo")  # type: ignore[arg-type]
            ui._on_pause(SimpleNamespace(client=other, client_id=4))  # type: ignore[arg-type]
            ui._on_abort(SimpleNamespace(client=other, client_id=4))  # type: ignore[arg-type]
            assert (ui.grip.value, ui.clutch.value) == (start.grip, start.clutch)  # undone
            assert tuple(ui.gizmo.position) == pytest.approx(start.p_world)
            assert len(other.notes) == 1 and other.notes[0][0] == "Watching" and "E-STOP works" in other.notes[0][1]
            time.sleep(0.5)
            until(lambda: ui._snapshot is not None and ui._snapshot.t > 0.5, "the trial did not go on")
            assert inputs() == 0 and not ui._snapshot.paused and station.phase == "running"

            ui.grip.value = 0.4
            ui._on_hand(driver, "The grip and clutch")  # type: ignore[arg-type]
            until(lambda: inputs() == 1, "the driver's hand did not reach the simulation")
            ui._on_pause(SimpleNamespace(client=driver, client_id=3))  # type: ignore[arg-type]
            until(lambda: ui._snapshot is not None and ui._snapshot.paused, "the driver could not pause")
            assert driver.notes == []

            ui._estop(other, 4, "E-STOP button", quiet=False)  # from the other tab (paused): safety before ownership
            until(lambda: any(kind == "aborted" for kind, _ in events), "the e-stop did not end the trial")
            ended = next(payload for kind, payload in events if kind == "aborted")
            summary = ended["summary"]
            assert ended["reason"] == "e-stop (E-STOP button, client 4)" and ended["status"] == "complete"
            assert summary["outcome"] == "aborted" and summary["abort_reason"] == ended["reason"]
            assert summary["safety"]["cut_reason"] is not None  # the guard cut the force
            until(lambda: "e-stop (E-STOP button, client 4). It is stored as aborted" in ui.results_md.content, "not shown")
            assert not ui.estop_button.visible and ui._driver is None
        finally:
            station.close()
            server.stop()
    with TrialStore.open(store) as opened:
        (record,) = opened.trials(status=None)
        rows = len(opened.series(record.trial_id, ("t",))["t"])
    assert (record.status, record.outcome) == ("complete", "aborted")
    assert record.summary is not None and record.summary["abort_reason"] == "e-stop (E-STOP button, client 4)"
    assert rows > 100  # stored with its series up to the e-stop


def _choose(page: Any, label: str, option: str) -> None:
    page.get_by_label(label, exact=True).click()
    page.get_by_role("option", name=option, exact=True).click()


def _field(page: Any, label: str) -> Any:
    return page.locator(".mantine-Flex-root", has=page.get_by_text(label, exact=True)).last.locator("input").first


def _checkbox(page: Any, label: str) -> Any:
    return page.locator(".mantine-Flex-root", has=page.get_by_text(label, exact=True)).last.locator("input[type=checkbox]")


def test_the_estop_button_and_the_escape_key_in_a_real_browser_with_the_token(tmp_path: Path) -> None:
    """Two tabs on 127.0.0.2, each opened with the printed address: a scripted trial stopped by the
    E-STOP button, another by the Escape key; a person's trial that the other tab cannot drive or
    pause but can e-stop. The store holds the three, aborted with the e-stop reasons."""
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from playwright.sync_api import expect

    from twinscope.app.station.headless import chromium_page, wait_for_station

    store = tmp_path / "store"
    # peg_transfer: three rings, a scripted trial of minutes (a loaded machine's browser clicks late)
    serve = _Serve("--host", HOST, "--port", "0", "--store", str(store), "--scene", "peg_transfer")
    try:
        url = serve.address(rf"open (http://{re.escape(HOST)}:\d+/\?token=[A-Za-z0-9_-]+) in a browser").group(1)
        with chromium_page(url, viewport={"width": 800, "height": 600}, timeout_s=120.0) as page:
            wait_for_station(page)  # the page's websocket got through with the cookie
            estop = page.get_by_role("button", name="E-STOP")
            assert not estop.is_visible()

            page.get_by_role("button", name="Start").click()
            page.get_by_text("running · trial 1").first.wait_for(timeout=120_000)
            estop.click()
            page.get_by_text("e-stop (E-STOP button, client").first.wait_for(timeout=120_000)
            page.get_by_text("aborted · trial 1").first.wait_for(timeout=120_000)

            page.get_by_role("button", name="Start").click()
            page.get_by_text("running · trial 2").first.wait_for(timeout=120_000)
            page.mouse.click(300, 500)  # on the scene, as while watching
            page.keyboard.press("Escape")
            page.get_by_text("e-stop (Escape key, client").first.wait_for(timeout=120_000)

            _choose(page, "Operator", "me (gizmo)")
            _field(page, "Your name").fill("Dana")
            _field(page, "Your name").press("Tab")
            time.sleep(0.5)
            other = page.context.browser.new_page(viewport=SMALL)  # a context of its own: no cookie yet
            other.set_default_timeout(120_000)
            other.goto(url)
            wait_for_station(other)
            page.get_by_role("button", name="Start").click()
            page.get_by_text("running · trial 3").first.wait_for(timeout=120_000)
            other.get_by_text("running · trial 3").first.wait_for(timeout=120_000)
            clutch, other_clutch = _checkbox(page, "Clutch pressed"), _checkbox(other, "Clutch pressed")
            other_clutch.click()
            other.get_by_text("another tab runs this person's trial").first.wait_for(timeout=120_000)
            expect(other_clutch).not_to_be_checked(timeout=120_000)  # undone in both tabs
            expect(clutch).not_to_be_checked(timeout=120_000)
            other.get_by_role("button", name="Pause / resume").click()
            time.sleep(2.0)
            clutched = re.compile("· clutch pressed")  # in the state panel (the checkbox's label has a capital C)
            assert page.get_by_text(clutched).count() == 0  # the other tab's clutch reached nothing
            assert page.get_by_text("paused · trial").count() == 0
            clutch.click()  # the driver's does
            page.get_by_text(clutched).first.wait_for(timeout=120_000)
            other.get_by_role("button", name="E-STOP").click()
            page.get_by_text("e-stop (E-STOP button, client").first.wait_for(timeout=120_000)
            page.get_by_text("aborted · trial 3").first.wait_for(timeout=120_000)
            other.close()
    finally:
        assert serve.stop() == 143  # SIGTERM: 128 + 15
    with TrialStore.open(store) as opened:
        button, key, person = opened.trials(status=None)
    for record, source in ((button, "E-STOP button"), (key, "Escape key"), (person, "E-STOP button")):
        assert (record.status, record.outcome) == ("complete", "aborted")
        assert re.fullmatch(rf"e-stop \({source}, client \d+\)", (record.summary or {})["abort_reason"]), record.summary
    assert person.trainee == "Dana"


def test_an_estop_while_a_trial_is_starting_keeps_it_from_starting_and_one_while_idle_does_nothing(tmp_path: Path) -> None:
    from tests.test_station import _in_process, _received
    from twinscope.app.station.runner import StationSettings

    with TrialStore.open(tmp_path) as store:
        simulation, events, _server = _in_process(store)
        simulation._request("estop", {"source": "Escape key, client 2", "client": 2})
        assert _received(events) == [] and simulation.abort_reason is None
        simulation._request("start", {"settings": StationSettings(seed=1), "client": 1})
        simulation._request("estop", {"source": "E-STOP button, client 2", "client": 2})
        assert simulation.pending_start is None
        [(kind, refused)] = _received(events)
        assert store.trials(status=None) == []
    assert kind == "refused" and refused["client"] == 1  # the tab that pressed start is told
    assert refused["message"] == "e-stop (E-STOP button, client 2): the trial was not started"


def test_serve_on_a_non_loopback_name_ignores_device_datagrams_without_the_token(tmp_path: Path) -> None:
    """The network device's datagrams need the page's token too: without it no reply comes, with it the station answers."""
    import socket

    from twinscope.app.devices.network import decode_reply, encode_handle, token_field

    serve = _Serve("--host", HOST, "--port", "0", "--store", str(tmp_path / "store"), "--device", "network", "--device-listen", f"{HOST}:0")
    try:
        found = serve.address(rf"\?token=([A-Za-z0-9_-]+) in a browser .*the network device on UDP {re.escape(HOST)}:(\d+)")
        token, port = found.group(1), int(found.group(2))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as device:
            device.connect((HOST, port))
            device.settimeout(0.5)
            for seq, given in enumerate((None, token[:-1] + "x")):
                device.send(encode_handle(seq, time.perf_counter(), np.eye(4), 0.3, 0, 0, token_field(given)))
                with pytest.raises(TimeoutError):
                    device.recv(4096)  # ignored, and not answered
            device.send(encode_handle(5, time.perf_counter(), np.eye(4), 0.3, 0, 0, token_field(token)))
            reply = decode_reply(device.recv(4096))
            assert reply is not None and reply.state == "idle" and reply.ack_seq == 5 and reply.force == (0.0, 0.0, 0.0)
    finally:
        assert serve.stop() == 143
