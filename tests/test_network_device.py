"""The network haptic device: its UDP protocol on real sockets, bad datagrams, the token, and faults end to end."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest

from twinscope.app.devices.network import (
    FLAG_CLUTCH,
    FLAG_ESTOP,
    HANDLE,
    REPLY,
    DeviceLinkError,
    NetworkDevice,
    decode_reply,
    encode_handle,
    token_field,
)
from twinscope.app.trials.store import TrialStore
from twinscope.twin.spatial import rotation_from_vector

from .udp_faults import POSITION_X_OFFSET, Faults, FaultyRelay

T = TypeVar("T")

CLI = [sys.executable, "-m", "twinscope.app.cli"]


def _pose(p: tuple[float, float, float], rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(rotvec)
    T[:3, 3] = p
    return T


@pytest.fixture
def link() -> tuple[NetworkDevice, socket.socket]:
    device = NetworkDevice("127.0.0.1", 0, connect_timeout_s=1.0)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.connect(device.address)
    client.settimeout(1.0)
    yield device, client
    client.close()
    device.close()


def _send(client: socket.socket, seq: int, T: np.ndarray, grip: float = 0.3, flags: int = 0, token: str | None = None) -> bytes:
    data = encode_handle(seq, time.perf_counter(), T, grip, flags, 0, token_field(token))
    client.send(data)
    return data


def _read_until(device: NetworkDevice, accepted: int) -> None:
    deadline = time.monotonic() + 2.0
    while (
        device.counts.accepted + sum(device.counts.malformed.values()) + device.counts.out_of_order + device.counts.refused_token < accepted
    ):
        device.poll()
        assert time.monotonic() < deadline, "the datagrams did not arrive"


def test_a_datagram_moves_the_handle_and_the_reply_carries_the_force_and_state(link: tuple[NetworkDevice, socket.socket]) -> None:
    device, client = link
    T = _pose((0.01, -0.02, 0.03), (0.1, 0.2, -0.3))
    _send(client, 7, T, grip=0.25, flags=FLAG_CLUTCH)
    _read_until(device, 1)
    reading = device.read()
    np.testing.assert_allclose(reading.state.T_device_handle, T, atol=1e-12)
    assert reading.state.grip_angle == 0.25 and reading.clutch and not reading.estop
    assert 0.0 <= reading.input_age_s < 0.5
    wrench = np.array([1.0, -2.0, 3.0, 0.01, -0.02, 0.03])
    device.render(wrench, 1.5, "faded")
    reply = decode_reply(client.recv(4096))
    assert reply is not None and reply.ack_seq == 7 and reply.state == "faded"
    assert reply.force == (1.0, -2.0, 3.0) and reply.torque == (0.01, -0.02, 0.03) and reply.grip_force == 1.5
    _send(client, 8, T, flags=FLAG_ESTOP)
    _read_until(device, 2)
    assert device.read().estop


def test_malformed_datagrams_are_counted_and_never_taken(link: tuple[NetworkDevice, socket.socket]) -> None:
    device, client = link
    good = _pose((0.01, 0.0, 0.0))
    data = _send(client, 1, good)
    _read_until(device, 1)
    version = bytearray(data)
    version[4:6] = struct.pack("<H", 99)
    nan = bytearray(encode_handle(2, 0.0, good, 0.3, 0, 0, token_field(None)))
    nan[POSITION_X_OFFSET : POSITION_X_OFFSET + 8] = struct.pack("<d", math.inf)
    skewed = bytearray(encode_handle(3, 0.0, good, 0.3, 0, 0, token_field(None)))
    skewed[44:52] = struct.pack("<d", 2.0)  # quaternion w: |q| far from 1, not a rotation
    far = encode_handle(4, 0.0, _pose((2.0, 0.0, 0.0)), 0.3, 0, 0, token_field(None))
    bad = {
        "version": bytes(version),
        "size": data[:-5],
        "magic": b"XXXX" + data[4:],
        "non-finite": bytes(nan),
        "not a rotation": bytes(skewed),
        "out of reach": far,
    }
    for payload in bad.values():
        client.send(payload)
    client.send(data + bytes(3000))  # oversize
    _read_until(device, 1 + len(bad) + 1)
    assert device.counts.malformed == {**{reason: 1 for reason in bad}, "size": 2}
    reading = device.read()
    np.testing.assert_allclose(reading.state.T_device_handle, good)
    assert device.counts.accepted == 1


def test_duplicated_and_reordered_datagrams_are_ignored(link: tuple[NetworkDevice, socket.socket]) -> None:
    device, client = link
    _send(client, 5, _pose((0.0, 0.0, 0.05)))
    _send(client, 5, _pose((0.0, 0.0, 0.01)))
    _send(client, 3, _pose((0.0, 0.0, 0.02)))
    _read_until(device, 3)
    assert device.counts.out_of_order == 2
    assert device.read().state.T_device_handle[2, 3] == 0.05


def test_a_station_with_a_token_refuses_datagrams_without_it() -> None:
    with NetworkDevice("127.0.0.1", 0, token="s3cret-token") as device, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.connect(device.address)
        client.settimeout(0.3)
        _send(client, 1, _pose((0.02, 0.0, 0.0)))
        _send(client, 2, _pose((0.02, 0.0, 0.0)), token="wrong")
        _read_until(device, 2)
        assert device.counts.refused_token == 2 and device.counts.accepted == 0 and device.peer is None
        device.render(np.ones(6), 1.0, "running")
        with pytest.raises(TimeoutError):
            client.recv(4096)  # nothing is sent to a sender without the token
        _send(client, 3, _pose((0.02, 0.0, 0.0)), token="s3cret-token")
        _read_until(device, 3)
        assert device.counts.accepted == 1 and device.read().state.T_device_handle[0, 3] == 0.02


def test_a_second_sender_is_ignored_while_the_device_talks(link: tuple[NetworkDevice, socket.socket]) -> None:
    device, client = link
    _send(client, 1, _pose((0.01, 0.0, 0.0)))
    _read_until(device, 1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.sendto(encode_handle(99, 0.0, _pose((0.05, 0.0, 0.0)), 0.3, 0, 0, token_field(None)), device.address)
        deadline = time.monotonic() + 2.0
        while device.counts.other_sender == 0:
            device.poll()
            assert time.monotonic() < deadline
    assert device.read().state.T_device_handle[0, 3] == 0.01


def test_a_device_that_never_connects_gets_one_clear_message() -> None:
    message = r"no haptic device sent a datagram to UDP 127\.0\.0\.1:\d+ within 0\.2 s: start it"
    with NetworkDevice("127.0.0.1", 0) as device, pytest.raises(DeviceLinkError, match=message):
        device.wait_for_device(0.2)


def test_the_layouts_are_the_documented_sizes() -> None:
    assert (HANDLE.size, REPLY.size) == (152, 84)
    doc = (Path(__file__).parents[1] / "docs" / "device-protocol.md").read_text()
    assert "152 bytes" in doc and "84 bytes" in doc


# ------------------------------------------------------------------ end to end, through the faults


def _start_station(store: Path, *extra: str) -> tuple[subprocess.Popen[str], int]:
    station = subprocess.Popen(
        [*CLI, "trial", "--device", "network", "--device-listen", "127.0.0.1:0", "--benchmark", "2", "--assist", "on",
         "--trainee", "Device Sim", "--seed", "0", "--store", str(store), "--json", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    assert station.stdout is not None
    line = station.stdout.readline()
    assert "the network device on UDP 127.0.0.1:" in line, line + (station.stderr.read() if station.stderr else "")
    port = int(line.split("UDP 127.0.0.1:")[1].split()[0])
    return station, port


def _device_sim(port: int, report: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, "device-sim", "--station", f"127.0.0.1:{port}", "--trials", "1", "--report", str(report), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _kill(*processes: subprocess.Popen[str]) -> None:
    for process in processes:
        if process.poll() is None:
            process.kill()


def _stored(store: Path) -> dict[str, object]:
    with TrialStore.open(store) as trials:
        (record,) = trials.trials()
        assert record.summary is not None
        return record.summary


def _unless_stalled(attempt: Callable[[int], T], *, early: Callable[[T], bool] = lambda _: False) -> T:
    """`attempt(k)` again (at most three times) while its trial ends in a loop stall, or `early(result)` (it ended
    before the test acted): the machine paused the station, and the stall guard rightly aborted it; the test is
    about something else."""
    for k in range(3):
        result = attempt(k)
        summary = result[0] if isinstance(result, tuple) else result
        if not (summary["abort_reason"].startswith("loop stall") or early(result)):
            break
    return result


def test_through_loss_delay_bursts_and_bad_datagrams_the_force_stays_bounded_and_the_trial_is_stored(tmp_path: Path) -> None:
    def attempt(k: int) -> tuple[dict[str, Any], Path, FaultyRelay]:
        store = tmp_path / f"store{k}"
        station, port = _start_station(store, "--time-limit", "12")
        relay = FaultyRelay(("127.0.0.1", port), Faults(), seed=3)
        sim = _device_sim(relay.device_port, tmp_path / "sim.json")
        try:
            relay.run(240.0, until=lambda: station.poll() is not None)
            out, err = station.communicate(timeout=30)
            sim.communicate(timeout=30)
        finally:
            _kill(station, sim)
            relay.close()
        assert station.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1]), store, relay

    summary, store, relay = _unless_stalled(attempt)
    report = json.loads((tmp_path / "sim.json").read_text())
    c = relay.counts
    assert summary["duration_s"] > 5.0, summary["abort_reason"]  # long enough for every fault to come several times
    assert 0.05 < c.lost / c.from_device < 0.15 and 0.05 < c.replies_lost / c.replies < 0.15 and c.bursts >= 5
    assert c.duplicated and c.reordered and c.truncated and c.oversized and c.nan
    # what reached the hand (the device's end): bounded, finite
    within = 1.0 + 1e-12  # a vector cut to its limit keeps direction: its norm may come out an ulp over
    assert report["force_max_N"] <= 12.0 * within and report["torque_max_Nm"] <= 0.2 * within and report["grip_force_max_N"] <= 8.0 * within
    assert report["nonfinite_replies"] == 0 and report["force_limit_violations"] == 0 and report["replies"] > 1000
    # what the station made of it
    link = summary["device_counters"]
    # the station reads only while its trial runs, so it sees a share of what the relay sent, the bad ones in proportion
    # (a bad datagram the relay duplicated arrives twice)
    bad_size, expected = link["malformed"].get("size", 0), (c.truncated + c.oversized) * link["received"] / c.forwarded
    assert 0.7 * expected <= bad_size <= c.truncated + c.oversized + c.duplicated and link["malformed"].get("non-finite", 0) >= 1
    assert link["out_of_order"] >= 1
    safety = summary["safety"]
    assert safety["nonfinite"] == 0 and summary["max_rendered_force_N"] <= 12.0 * within
    assert safety["stale_episodes"] >= 1 and safety["stale_to_zero_max_ms"] <= 10.0
    assert summary["device_backend"] == "network" and summary["synthetic"] is True
    assert summary["outcome"] in ("placed", "timeout", "aborted")
    assert _stored(store)["outcome"] == summary["outcome"]


def test_the_sender_dying_mid_trial_fades_the_force_out_and_the_trial_ends_stored(tmp_path: Path) -> None:
    def attempt(k: int) -> tuple[dict[str, Any], float, Path]:
        store = tmp_path / f"store{k}"
        station, port = _start_station(store, "--time-limit", "60")
        sim = _device_sim(port, tmp_path / f"sim{k}.json")
        ended_after = math.inf
        try:
            deadline = time.monotonic() + 240.0
            while station.poll() is None and not (store.exists() and _running(store)):
                assert time.monotonic() < deadline, "no trial ran within 240 s"
                time.sleep(0.2)
            if station.poll() is None:  # the trial runs: its sender dies 3 s into it
                time.sleep(3.0)
                os.kill(sim.pid, signal.SIGKILL)
                killed = time.monotonic()
                out, err = station.communicate(timeout=60)
                ended_after = time.monotonic() - killed
            else:  # it ended before it was seen running (CI, under load)
                out, err = station.communicate(timeout=60)
        finally:
            _kill(station, sim)
        assert station.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1]), ended_after, store

    summary, ended_after, store = _unless_stalled(attempt, early=lambda result: not math.isfinite(result[1]))
    assert summary["outcome"] == "aborted" and "the device went silent" in summary["abort_reason"], summary["abort_reason"]
    assert summary["safety"]["stale_to_zero_max_ms"] <= 10.0
    assert ended_after < 10.0
    assert _stored(store)["abort_reason"] == summary["abort_reason"]


def _running(store: Path) -> bool:
    with TrialStore.open(store) as trials:
        return bool(trials.trials(status="running"))


def test_device_sim_follows_a_recorded_handle_and_the_instrument_retraces_it(tmp_path: Path) -> None:
    """A stored trial's handle, played back by device-sim over the network, moves the instrument along the same path."""
    from twinscope.app.trials.trial import TrialSpec, run_and_store

    recorded = tmp_path / "recorded"
    with TrialStore.open(recorded) as trials:
        spec = TrialSpec(benchmark=2, assist=False, trainee="intermediate", seed=2, time_limit_s=6.0)
        original = run_and_store(trials, trials.create_session("recorded", "simulated"), None, spec)
    assert original["clutch_count"] >= 1  # the recorded clutch is played back too

    def attempt(k: int) -> dict[str, Any]:
        store = tmp_path / f"store{k}"
        station, port = _start_station(store, "--time-limit", "5.5", "--assist", "off")
        sim = _device_sim(port, tmp_path / "sim.json", "--trajectory", f"{recorded}:{original['trial_id']}")
        try:
            out, err = station.communicate(timeout=240)
            sim.communicate(timeout=30)
        finally:
            _kill(station, sim)
        assert station.returncode == 0, err
        return json.loads(out.strip().splitlines()[-1])

    summary = _unless_stalled(attempt)
    assert summary["synthetic"] is True and summary["outcome"] == "timeout", summary["abort_reason"]  # the handle played back
    assert summary["clutch_count"] == original["clutch_count"]
    assert summary["tcp_path_length_m"] == pytest.approx(original["tcp_path_length_m"], rel=0.25)
    low, high = (np.array(corner) for corner in summary["tcp_box_m"])
    original_low, original_high = (np.array(corner) for corner in original["tcp_box_m"])
    np.testing.assert_allclose(low, original_low, atol=0.005)
    np.testing.assert_allclose(high, original_high, atol=0.005)
