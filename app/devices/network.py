"""The network haptic device: a documented UDP protocol at 1 kHz (docs/device-protocol.md).

A device process (a real device's driver, or ``twinscope device-sim``) sends a *handle* datagram
every millisecond; the station (:class:`NetworkDevice`, the ``network`` backend) answers every tick
with a *reply* carrying the force it renders for the newest datagram it has, and, when the device
asks for it, every :data:`VIEW_EVERY` ticks a *view* of the scene (what a person would see on the
screen: the instrument and the rings). Little-endian, fixed layouts (:data:`HANDLE`, :data:`REPLY`,
:data:`VIEW_HEAD` + :data:`VIEW_RING` per ring), each starting with a magic and the protocol version.

The station binds localhost unless told otherwise. A station that requires a token (opened to the
network) ignores datagrams without it. The first sender of a valid datagram is the device; another
sender is ignored until the device has been silent for :data:`PEER_SILENCE_S`. A datagram that is
malformed (wrong magic, version or size, a value that is not finite, a quaternion that is not a
rotation, a position out of reach) or older than the newest one (duplicated, reordered) is counted
and ignored, never rendered.

Frames: ``device`` (x toward the operator, y right, z up), positions [m], quaternions (w, x, y, z);
the view's poses in ``world``. Times are each side's own monotonic clock [s]; a reply echoes the
sender time of the datagram it answers, so the device measures the round trip on its own clock.
"""

from __future__ import annotations

import hmac
import math
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from twinscope.app.devices.interface import Backend, DeviceInput, StationState
from twinscope.app.operator.device import DeviceState
from twinscope.app.operator.trainee import Observation
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.spatial import quat_wxyz_from_matrix, rotation_from_quat_wxyz

PROTOCOL_VERSION = 1
DEFAULT_PORT = 47110
HANDLE_MAGIC, REPLY_MAGIC, VIEW_MAGIC = b"TSHD", b"TSRP", b"TSVW"
# magic, version, flags, seq, sender time [s], position (3) [m], quaternion wxyz (4), grip angle [rad], buttons, token
HANDLE = struct.Struct("<4sHHId3d4ddI64s")
# magic, version, station state, acknowledged seq, its sender time [s], station time [s], force (3) [N], torque (3) [N m], grip force [N]
REPLY = struct.Struct("<4sHHIdd3d3dd")
# magic, version, ring count, station time [s], simulation time [s], TCP position (3) and quaternion (4), gripper angle [rad]
VIEW_HEAD = struct.Struct("<4sHHdd7dd")
VIEW_RING = struct.Struct("<7d")  # a ring's position (3) and quaternion (4), in the scene's ring order
FLAG_CLUTCH, FLAG_ESTOP, FLAG_SYNTHETIC, FLAG_VIEW = 1, 2, 4, 8
STATE_CODES: dict[StationState, int] = {"idle": 0, "running": 1, "faded": 2, "estop": 3, "aborted": 4}
STATES: dict[int, StationState] = {code: name for name, code in STATE_CODES.items()}
TOKEN_BYTES = 64
VIEW_EVERY = 8  # ticks per view (125 Hz: above the trainee's 60 Hz vision)
START_FRESH_S = 0.1  # a trial starts from a datagram at most this old, else it waits for the device [s]
PEER_SILENCE_S = 1.0  # another sender may take over a device silent this long [s]
QUATERNION_TOLERANCE = 1e-3  # | |q| - 1 | above this: not a rotation
MAX_REACH_M = 1.0  # a handle further than this from the device's origin is no pose of a desk device [m]
_BUFFER = 2048  # larger datagrams are oversize (truncated by the receive into this buffer)


class DeviceLinkError(TwinscopeError):
    """The network device cannot be reached, bound or understood."""


def token_field(token: str | None) -> bytes:
    """A token as the datagram's fixed-size field (empty: zeros)."""
    data = (token or "").encode("ascii")
    if len(data) > TOKEN_BYTES:
        raise DeviceLinkError(f"a device token has at most {TOKEN_BYTES} ASCII characters, got {len(data)}")
    return data.ljust(TOKEN_BYTES, b"\0")


class HandleMessage(NamedTuple):
    """A device's datagram, decoded and checked."""

    seq: int
    sender_time_s: float
    position: tuple[float, float, float]  # [m], device frame
    wxyz: tuple[float, float, float, float]  # unit quaternion, device frame
    grip_angle: float  # [rad], 0 closed
    flags: int
    buttons: int


def encode_handle(
    seq: int, sender_time_s: float, T_device_handle: np.ndarray, grip_angle: float, flags: int, buttons: int, token: bytes
) -> bytes:
    p = T_device_handle[:3, 3]
    q = quat_wxyz_from_matrix(T_device_handle)  # reads the rotation block
    return HANDLE.pack(
        HANDLE_MAGIC, PROTOCOL_VERSION, flags, seq & 0xFFFFFFFF, sender_time_s, p[0], p[1], p[2], *q, grip_angle, buttons, token
    )


def decode_handle(data: bytes | memoryview) -> HandleMessage | str:
    """The checked message, or why it is malformed (a short reason, counted by the station)."""
    if len(data) != HANDLE.size:
        return "size"
    magic, version, flags, seq, t, px, py, pz, qw, qx, qy, qz, grip, buttons, _ = HANDLE.unpack(data)
    if magic != HANDLE_MAGIC:
        return "magic"
    if version != PROTOCOL_VERSION:
        return "version"
    if not all(map(math.isfinite, (t, px, py, pz, qw, qx, qy, qz, grip))):
        return "non-finite"
    norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        return "not a rotation"
    if px * px + py * py + pz * pz > MAX_REACH_M * MAX_REACH_M:
        return "out of reach"
    return HandleMessage(seq, t, (px, py, pz), (qw / norm, qx / norm, qy / norm, qz / norm), grip, flags, buttons)


class ReplyMessage(NamedTuple):
    state: StationState
    ack_seq: int
    echo_time_s: float  # the sender time of the datagram answered
    station_time_s: float
    force: tuple[float, float, float]  # [N], device axes
    torque: tuple[float, float, float]  # [N m]
    grip_force: float  # [N]


def decode_reply(data: bytes | memoryview) -> ReplyMessage | None:
    if len(data) != REPLY.size:
        return None
    magic, version, state, ack, echo, station_t, fx, fy, fz, mx, my, mz, grip = REPLY.unpack(data)
    if magic != REPLY_MAGIC or version != PROTOCOL_VERSION or state not in STATES:
        return None
    return ReplyMessage(STATES[state], ack, echo, station_t, (fx, fy, fz), (mx, my, mz), grip)


def encode_view(station_time_s: float, observation: Observation) -> bytes:
    # copies: writable C-ordered 4x4s, the one type the quaternion kernel was compiled for before a trial
    T = np.array(observation.T_world_tcp)
    head = VIEW_HEAD.pack(
        VIEW_MAGIC, PROTOCOL_VERSION, len(observation.T_world_rings), station_time_s, observation.t,
        T[0, 3], T[1, 3], T[2, 3], *quat_wxyz_from_matrix(T), observation.gripper_angle,
    )  # fmt: skip
    rings = b"".join(
        VIEW_RING.pack(R[0, 3], R[1, 3], R[2, 3], *quat_wxyz_from_matrix(R)) for R in map(np.array, observation.T_world_rings.values())
    )
    return head + rings


def _pose(values: Sequence[float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = values[:3]
    T[:3, :3] = rotation_from_quat_wxyz(tuple(values[3:7]))
    return T


def decode_view(data: bytes | memoryview, ring_names: Sequence[str]) -> Observation | None:
    """The scene as the station showed it (the rings named in the scene's order), or None if it is no view of it."""
    if len(data) < VIEW_HEAD.size:
        return None
    magic, version, n_rings, _, sim_t, *rest = VIEW_HEAD.unpack_from(data)
    if magic != VIEW_MAGIC or version != PROTOCOL_VERSION or n_rings != len(ring_names):
        return None
    if len(data) != VIEW_HEAD.size + n_rings * VIEW_RING.size or not all(map(math.isfinite, rest)):
        return None
    rings = {}
    for i, name in enumerate(ring_names):
        values = VIEW_RING.unpack_from(data, VIEW_HEAD.size + i * VIEW_RING.size)
        if not all(map(math.isfinite, values)):
            return None
        rings[name] = _pose(values)
    return Observation(t=sim_t, T_world_tcp=_pose(rest[:7]), gripper_angle=rest[7], T_world_rings=rings)


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT`` or ``PORT`` -> (host, port); one clear message when it is none of them."""
    host, _, port = text.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise DeviceLinkError(f"an address must be HOST:PORT with a port in 0-65535, got {text!r}")
    return (host.strip("[]") or default_host), number


@dataclass
class LinkCounts:
    """What the station's end of the link received and sent."""

    received: int = 0  # datagrams
    accepted: int = 0  # valid, from the device, with the token, newer than the newest before
    malformed: Counter[str] = field(default_factory=Counter)  # reason -> datagrams
    out_of_order: int = 0  # duplicated or reordered: not newer than the newest accepted
    refused_token: int = 0  # without the station's token
    other_sender: int = 0  # from another address while the device talks
    replies: int = 0
    views: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "received": self.received,
            "accepted": self.accepted,
            "malformed": dict(self.malformed),
            "out_of_order": self.out_of_order,
            "refused_token": self.refused_token,
            "other_sender": self.other_sender,
            "replies": self.replies,
            "views": self.views,
        }


class NetworkDevice:
    """The station's end of the UDP link (an :class:`~twinscope.app.devices.interface.OperatorDevice`)."""

    backend: Backend = "network"
    haptic = True

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        token: str | None = None,
        connect_timeout_s: float = 30.0,
        stop: Callable[[], bool] = lambda: False,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        """Bind ``host:port`` (port 0: any free one, see :attr:`address`); `token`: required in every datagram (None: none).

        :meth:`start` waits up to `connect_timeout_s` for the device, or until `stop()`.
        """
        self._token = token_field(token) if token else None
        self._clock = clock
        self.connect_timeout_s = connect_timeout_s
        self._stop = stop
        try:
            self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind((host, port))
        except OSError as exc:
            raise DeviceLinkError(f"cannot listen for the network device on UDP {host}:{port}: {exc.strerror or exc}") from None
        self._sock.setblocking(False)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 18)
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        self._buffer = bytearray(_BUFFER)
        self._view = memoryview(self._buffer)
        self.counts = LinkCounts()
        self.peer: tuple[str, int] | None = None
        self._last_rx: float | None = None  # when the newest accepted datagram arrived [s, clock]
        self._newest: HandleMessage | None = None
        self._state = DeviceState(np.eye(4), np.zeros(3), np.zeros(3), 0.0, 0.0, np.zeros(6), 0.0, False)
        self._ticks = 0
        self.synthetic = False
        _pose((0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0))  # compiles (or loads) the pose kernel now, not on a tick of a trial
        self.on_datagram: Callable[[HandleMessage], None] | None = None  # called for each accepted datagram (tests, benches)

    # ------------------------------------------------------------ receiving
    def _take(self, message: HandleMessage, sender: tuple[str, int], now: float) -> bool:
        newest = self._newest
        if sender != self.peer:
            silent = self._last_rx is None or now - self._last_rx > PEER_SILENCE_S
            if self.peer is not None and not silent:
                self.counts.other_sender += 1
                return False
            self.peer, newest = sender, None
        if newest is not None and message.seq <= newest.seq:
            self.counts.out_of_order += 1
            return False
        self._newest, self._last_rx = message, now
        self.counts.accepted += 1
        return True

    def poll(self) -> bool:
        """Read every datagram waiting; whether a new one was accepted."""
        sock, buffer, counts = self._sock, self._view, self.counts
        got = False
        now = self._clock()
        while True:
            try:
                n, sender = sock.recvfrom_into(buffer)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable from an earlier reply: nothing to read
                continue
            counts.received += 1
            message = decode_handle(buffer[:n]) if n < _BUFFER else "size"
            if isinstance(message, str):
                counts.malformed[message] += 1
                continue
            if self._token is not None and not hmac.compare_digest(bytes(buffer[HANDLE.size - TOKEN_BYTES : HANDLE.size]), self._token):
                counts.refused_token += 1
                continue
            if self._take(message, sender[:2], now):
                got = True
                if self.on_datagram is not None:
                    self.on_datagram(message)
        newest = self._newest
        if got and newest is not None:
            T = self._state.T_device_handle
            T[:3, 3] = newest.position
            T[:3, :3] = rotation_from_quat_wxyz(newest.wxyz)
            self.synthetic = bool(newest.flags & FLAG_SYNTHETIC)
        return got

    def wait_for_device(self, timeout_s: float, stop: Callable[[], bool] = lambda: False) -> bool:
        """Until a device's datagram arrives; DeviceLinkError after `timeout_s`; False if `stop()` came first."""
        deadline = self._clock() + timeout_s
        while not self.poll():
            if stop():
                return False
            if self._clock() > deadline:
                host, port = self.address
                refused = f"; {self.counts.refused_token} datagrams came without the right token" if self.counts.refused_token else ""
                malformed = f"; {sum(self.counts.malformed.values())} were malformed" if self.counts.malformed else ""
                raise DeviceLinkError(
                    f"no haptic device sent a datagram to UDP {host}:{port} within {timeout_s:g} s{refused}{malformed}: "
                    f"start it (twinscope device-sim --station {host}:{port}) or check its address and token"
                )
            time.sleep(0.0005)
        return True

    def idle(self) -> None:
        """Between trials: read, and answer the device that the station is idle (force zero)."""
        self.poll()
        self.render(np.zeros(6), 0.0, "idle")

    # ------------------------------------------------------------ the operator-device interface
    def _input(self) -> DeviceInput:
        message = self._newest
        age = math.inf if self._last_rx is None else self._clock() - self._last_rx
        if message is None:
            return DeviceInput(self._state, False, False, age, np.zeros(6))
        state = self._state._replace(T_device_handle=self._state.T_device_handle.copy(), grip_angle=message.grip_angle)
        return DeviceInput(state, bool(message.flags & FLAG_CLUTCH), bool(message.flags & FLAG_ESTOP), age, np.zeros(6))

    def start(self, observation: Observation) -> DeviceInput:
        """The handle at the trial's start: waits for the device's first datagram if none came yet."""
        self._ticks = 0
        if not self.poll() and (self._last_rx is None or self._clock() - self._last_rx > START_FRESH_S):
            self.wait_for_device(self.connect_timeout_s, self._stop)
        return self._input()

    def read(self) -> DeviceInput:
        self.poll()
        return self._input()

    def render(self, wrench_device: np.ndarray, grip_force: float, state: StationState) -> None:
        peer, message = self.peer, self._newest
        if peer is None or message is None:
            return
        f = wrench_device.tolist()
        data = REPLY.pack(
            REPLY_MAGIC, PROTOCOL_VERSION, STATE_CODES[state], message.seq, message.sender_time_s, self._clock(), *f, grip_force
        )
        try:
            self._sock.sendto(data, peer)
            self.counts.replies += 1
        except OSError:
            pass  # the device is gone: its datagrams stop, the input goes stale

    def observe(self, observation: Observation) -> None:
        self._ticks += 1
        message = self._newest
        if self.peer is None or message is None or not message.flags & FLAG_VIEW or self._ticks % VIEW_EVERY:
            return
        try:
            self._sock.sendto(encode_view(self._clock(), observation), self.peer)
            self.counts.views += 1
        except OSError:
            pass

    def counters(self) -> dict[str, Any]:
        return self.counts.as_dict()

    def close(self) -> None:
        if self._sock.fileno() >= 0:
            self.render(np.zeros(6), 0.0, "idle")
            self._sock.close()

    def __enter__(self) -> NetworkDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
