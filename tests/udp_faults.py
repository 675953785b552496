"""A UDP relay between a device and the station that injects network faults (seeded): the fault-injection tests' network.

Device -> relay (``device_port``) -> station, and the station's replies back the same way. Per
datagram, device to station: loss, duplication, reordering (held back behind the next one),
truncation, oversize, a NaN written into the handle's position; both ways: loss; and delay bursts
(everything held for ``burst_s`` every ``burst_every_s``).
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

POSITION_X_OFFSET = 20  # bytes into a handle datagram: magic 4, version 2, flags 2, seq 4, sender time 8


@dataclass(frozen=True)
class Faults:
    loss: float = 0.1  # each way
    duplicate: float = 0.02
    reorder: float = 0.02
    truncate: float = 0.01
    oversize: float = 0.01
    nan: float = 0.01
    burst_every_s: float = 1.0
    burst_s: float = 0.02


@dataclass
class FaultCounts:
    from_device: int = 0
    forwarded: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    truncated: int = 0
    oversized: int = 0
    nan: int = 0
    bursts: int = 0
    replies: int = 0
    replies_lost: int = 0
    kinds: set[str] = field(default_factory=set)


class FaultyRelay:
    """Relays between a device and the station with :class:`Faults`; :meth:`run` until a deadline or `stop`."""

    def __init__(self, station: tuple[str, int], faults: Faults, seed: int = 0) -> None:
        self.station = station
        self.faults = faults
        self.rng = np.random.default_rng(seed)
        self.device_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.device_side.bind(("127.0.0.1", 0))
        self.station_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.station_side.bind(("127.0.0.1", 0))
        self.device_port = self.device_side.getsockname()[1]
        self.device: tuple[str, int] | None = None
        self.counts = FaultCounts()
        self._held: list[tuple[float, socket.socket, bytes, tuple[str, int]]] = []  # (release time, via, data, to)
        self._reordered: bytes | None = None

    def _to_station(self, data: bytes, now: float) -> None:
        f, rng, c = self.faults, self.rng, self.counts
        if rng.random() < f.loss:
            c.lost += 1
            return
        if rng.random() < f.truncate:
            data = data[: len(data) - 7]
            c.truncated += 1
        elif rng.random() < f.oversize:
            data = data + bytes(3000)
            c.oversized += 1
        elif rng.random() < f.nan:
            data = data[:POSITION_X_OFFSET] + struct.pack("<d", math.nan) + data[POSITION_X_OFFSET + 8 :]
            c.nan += 1
        if self._reordered is not None:
            self._send(self.station_side, data, self.station, now)
            self._send(self.station_side, self._reordered, self.station, now)
            self._reordered = None
            return
        if rng.random() < f.reorder:
            self._reordered = data
            c.reordered += 1
            return
        self._send(self.station_side, data, self.station, now)
        if rng.random() < f.duplicate:
            self._send(self.station_side, data, self.station, now)
            c.duplicated += 1

    def _send(self, via: socket.socket, data: bytes, to: tuple[str, int], now: float) -> None:
        f = self.faults
        phase = now % f.burst_every_s
        if phase < f.burst_s:  # a delay burst: held until it ends
            self._held.append((now - phase + f.burst_s, via, data, to))
            return
        via.sendto(data, to)
        self.counts.forwarded += 1

    def run(self, seconds: float, until: Callable[[], bool] = lambda: False) -> None:
        """Relay for up to `seconds`, or until `until()` (checked every few milliseconds)."""
        end = time.perf_counter() + seconds
        last_burst = -1
        checked = 0
        while (now := time.perf_counter()) < end:
            checked += 1
            if checked % 8 == 0 and until():
                return
            ready, _, _ = select.select((self.device_side, self.station_side), (), (), 0.0005)
            now = time.perf_counter()
            burst = int(now // self.faults.burst_every_s)
            if burst != last_burst and now % self.faults.burst_every_s < self.faults.burst_s:
                self.counts.bursts += 1
                last_burst = burst
            for sock in ready:
                try:
                    data, sender = sock.recvfrom(8192)
                except OSError:
                    continue
                if sock is self.device_side:
                    self.device = sender
                    self.counts.from_device += 1
                    self._to_station(data, now)
                elif self.device is not None:
                    self.counts.replies += 1
                    if self.rng.random() < self.faults.loss:
                        self.counts.replies_lost += 1
                    else:
                        self._send(self.device_side, data, self.device, now)
            due = [h for h in self._held if h[0] <= now]
            if due:
                self._held = [h for h in self._held if h[0] > now]
                for _, via, data, to in due:
                    via.sendto(data, to)
                    self.counts.forwarded += 1

    def close(self) -> None:
        self.device_side.close()
        self.station_side.close()
