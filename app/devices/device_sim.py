"""``twinscope device-sim``: a reference device process speaking the network protocol (:mod:`twinscope.app.devices.network`).

It holds a virtual device (:class:`~twinscope.app.operator.device.VirtualDevice`) on its own 1 kHz
clock. The handle is moved by a scripted trainee's hand (it looks at the station's view datagrams as
a person looks at the screen, and never reads anything else of the station) or follows a recorded
handle trajectory (a stored trial's ``device_pose`` and ``device_grip``). Every tick it sends a handle
datagram and applies the newest reply's force; like a Force Dimension device's firmware watchdog,
it zeroes its force when no reply came for the device file's ``[safety] device_watchdog``.

For the fault-injection tests and ``bench device`` it can go silent for a while (the station sees its
input go stale) and press its e-stop button. :class:`DeviceSimReport` is what it measured: the round
trip from a datagram to the reply carrying its force, the largest forces it was sent, its watchdog's
cut-outs, the e-stop's answer.
"""

from __future__ import annotations

import json
import math
import select
import socket
import time
from array import array
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from twinscope.app.devices.network import (
    FLAG_CLUTCH,
    FLAG_ESTOP,
    FLAG_SYNTHETIC,
    FLAG_VIEW,
    DeviceLinkError,
    decode_reply,
    decode_view,
    encode_handle,
    token_field,
)
from twinscope.app.operator.device import VirtualDevice, load_device
from twinscope.app.operator.teleop import load_teleop
from twinscope.app.operator.trainee import Observation, OperatorAction, ScriptedTrainee, TraineeParameters
from twinscope.app.trials.pacing import MAX_LAG_S, PERIOD_S, percentiles
from twinscope.app.trials.store import TrialStore
from twinscope.scope.sct import load_benchmarks
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.scene import load_scene
from twinscope.twin.spatial import rotation_from_quat_wxyz

STATION_SILENCE_S = 2.0  # the station answered, then nothing for this long: it has gone, stop [s]
LATE_S = 2e-3  # a round trip longer than this is late [s]
_HANDS_OFF = OperatorAction(np.zeros(6), 0.0, False)


@dataclass(frozen=True, kw_only=True)
class DeviceSimSettings:
    """What the device simulator does (the CLI's options)."""

    station: tuple[str, int]  # the station's UDP address
    token: str | None = None
    scene: str = "dlr"  # the scene the station runs (the trainee knows its layout, the view its ring order)
    sct: str | None = None
    benchmark: int = 2
    trainee: str = "intermediate"  # a trainee preset
    seed: int = 0
    trajectory: tuple[Path, int] | None = None  # (store folder, trial id): follow its recorded handle instead
    device: str = "sigma7"
    seconds: float | None = None  # stop after this long [s] (None: when the station goes silent, or a signal)
    trials: int | None = None  # stop after this many trials have ended
    connect_timeout_s: float = 60.0
    silence_at_s: float | None = None  # into each trial: stop sending for silence_for_s (the input goes stale)
    silence_for_s: float = 0.05
    estop_at_s: float | None = None  # into each trial: press the e-stop button


@dataclass
class DeviceSimReport:
    """What the device simulator measured (its own clock)."""

    sent: int = 0  # handle datagrams
    replies: int = 0  # replies received
    answered: int = 0  # datagrams a reply acknowledged
    late: int = 0  # answered after more than LATE_S
    rtt_ms_p50: float = 0.0
    rtt_ms_p99: float = 0.0
    rtt_ms_max: float = 0.0
    force_max_N: float = 0.0  # largest force a reply asked for
    torque_max_Nm: float = 0.0
    grip_force_max_N: float = 0.0
    nonfinite_replies: int = 0
    force_limit_violations: int = 0  # replies asking more than the device's force, torque or grip-force limit
    watchdog_cuts: int = 0  # times no reply came for device_watchdog and the force was zeroed
    watchdog_cut_ms_max: float = 0.0  # the longest time from the last reply to the device's zero force [ms]
    estop_replies_with_force: int = 0  # replies answering the e-stop datagram or later that still carried a force
    trials: int = 0  # trials the station ran with this device
    states: dict[str, int] = field(default_factory=dict)  # replies per station state
    synthetic: bool = True  # a model moved the handle (the scripted trainee, or a recorded model trial played back)
    stopped_by: str = ""


class _Trajectory:
    """A stored trial's handle: pose and grip over time (linear between rows, quaternions renormalised)."""

    def __init__(self, store: Path, trial_id: int) -> None:
        with TrialStore.open(store) as trials:
            columns = trials.series(trial_id)
            self.synthetic = trials.trial(trial_id).synthetic  # a model's motion played back is still a model's
        missing = {"t", "device_pose", "device_grip", "clutch"} - set(columns)
        if missing:
            raise TwinscopeError(
                f"trial {trial_id} of {store} has no {', '.join(sorted(missing))} in its series (stored by an older twinscope?): "
                "no handle trajectory to follow"
            )
        self.t = columns["t"]
        self.pose = columns["device_pose"]
        self.grip = columns["device_grip"].reshape(-1)
        self.clutch = columns["clutch"].reshape(-1) > 0.5
        if len(self.t) < 2:
            raise TwinscopeError(f"trial {trial_id} of {store} has fewer than two rows: no trajectory to follow")

    def at(self, t: float) -> tuple[np.ndarray, float, bool]:
        """The handle's pose, grip angle [rad] and clutch at `t` [s] into the trial (held at the ends)."""
        i = int(np.clip(np.searchsorted(self.t, t) - 1, 0, len(self.t) - 2))
        a = float(np.clip((t - self.t[i]) / (self.t[i + 1] - self.t[i]), 0.0, 1.0))
        row = (1.0 - a) * self.pose[i] + a * self.pose[i + 1]
        T = np.eye(4)
        T[:3, 3] = row[:3]
        q = row[3:7] / np.linalg.norm(row[3:7])
        T[:3, :3] = rotation_from_quat_wxyz(tuple(q))
        return T, float((1.0 - a) * self.grip[i] + a * self.grip[i + 1]), bool(self.clutch[i if a < 0.5 else i + 1])


class DeviceSim:
    """The device process's state; :meth:`run` until stopped."""

    def __init__(self, settings: DeviceSimSettings) -> None:
        self.settings = settings
        self.scene = load_scene(settings.scene)
        self.benchmark = load_benchmarks(settings.sct if settings.sct is not None else self.scene.info.sct)[settings.benchmark]
        self.device_params = load_device(settings.device)
        self.teleop = load_teleop("dlr")
        self.trainee_params = TraineeParameters.from_preset(settings.trainee)
        self.ring_names = [ring.name for ring in self.scene.rings]
        self.trajectory = _Trajectory(*settings.trajectory) if settings.trajectory is not None else None
        self.device = VirtualDevice(self.device_params, PERIOD_S)
        if self.trajectory is None:
            self._warm_up()
        self.report = DeviceSimReport()
        self._token = token_field(settings.token)
        host, port = settings.station
        try:
            self.sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.connect((host, port))
        except OSError as exc:
            raise DeviceLinkError(f"cannot reach the station at UDP {host}:{port}: {exc.strerror or exc}") from None
        self.sock.setblocking(False)
        self._rtt = array("d")
        self._clock = time.perf_counter
        self._buffer = bytearray(4096)
        self._arrivals: list[tuple[bytes, float]] = []  # datagrams received since the last tick, with their arrival times

    def _drain(self, now: float) -> None:
        """Take every datagram waiting, arrived (at the latest) `now`."""
        while True:
            try:
                n = self.sock.recv_into(self._buffer)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # the station's port is closed (ICMP): as silence
                return
            self._arrivals.append((bytes(self._buffer[:n]), now))

    def _listen_until(self, deadline: float) -> float:
        """Wait for the tick's deadline, taking each datagram as it arrives (its arrival ends a round trip); returns now."""
        while True:
            now = self._clock()
            if now >= deadline:
                return now
            if select.select((self.sock,), (), (), deadline - now)[0]:  # microseconds: poll() would round to milliseconds
                self._drain(self._clock())

    def _warm_up(self) -> None:
        """A second of the trainee at the scene's start on a spare device: its kernels load now, not in a trial's first ticks."""
        scene, device = self.scene, VirtualDevice(self.device_params, PERIOD_S)
        rings = {}
        for ring in scene.rings:
            rings[ring.name] = np.eye(4)
            rings[ring.name][:3, 3] = ring.center
        observation = Observation(t=0.0, T_world_tcp=np.array(scene.start.T_world_tcp), gripper_angle=0.5, T_world_rings=rings)
        trainee = ScriptedTrainee(
            self.trainee_params, scene, self.benchmark.along_path, np.random.default_rng(0),
            mapping=self.teleop, device=self.device_params, dt=PERIOD_S,
        )  # fmt: skip
        state = device.reset()
        action = trainee.reset(observation, state)
        for tick in range(1, 1000):
            state = device.step(action.hand_wrench, action.hand_grip_force, np.zeros(6), 0.0)
            action = trainee.step(observation._replace(t=tick * PERIOD_S), state)

    def _limits_exceeded(self, force: float, torque: float, grip: float) -> bool:
        p = self.device_params
        eps = 1e-6
        return force > p.translation.force_limit + eps or torque > p.rotation.torque_limit + eps or grip > p.grip.force_limit + eps

    def run(self, stop: Callable[[], str | None] = lambda: None) -> DeviceSimReport:
        """Tick at 1 kHz until `seconds`, `trials`, the station's silence or `stop()` returns a reason."""
        s, report, device = self.settings, self.report, self.device
        watchdog = self.device_params.safety.device_watchdog
        started = self._clock()
        seq = 0
        last_reply_rx: float | None = None
        last_ack = -1
        force = np.zeros(6)
        grip_force = 0.0
        cut = False
        running_since: float | None = None  # this trial's start [s, clock]
        estop_seq: int | None = None
        trainee: ScriptedTrainee | None = None
        view: tuple[Observation, float] | None = None  # the newest view and when it arrived
        action = _HANDS_OFF
        state = device.reset()
        report.synthetic = self.trajectory is None or self.trajectory.synthetic
        deadline = started
        while True:
            deadline += PERIOD_S
            now = self._listen_until(deadline)
            if now - deadline > MAX_LAG_S:
                deadline = now  # far behind: the schedule restarts from now
            reason = stop()
            if reason is None and s.seconds is not None and now - started >= s.seconds:
                reason = "the time given"
            if reason is None and s.trials is not None and report.trials >= s.trials:
                reason = f"{report.trials} trial(s) ended"
            if reason is None and last_reply_rx is not None and now - last_reply_rx > STATION_SILENCE_S:
                reason = "the station went silent"
            if reason is None and last_reply_rx is None and now - started > s.connect_timeout_s:
                host, port = s.station
                raise DeviceLinkError(
                    f"no reply from the station at UDP {host}:{port} within {s.connect_timeout_s:g} s: is it running "
                    "(twinscope trial --device network, or serve --device network) and is the token right?"
                )
            if reason is not None:
                report.stopped_by = reason
                break
            # ---- replies and views, each with its arrival time
            self._drain(now)
            arrivals, self._arrivals = self._arrivals, []
            for data, arrived in arrivals:
                reply = decode_reply(data)
                if reply is None:
                    seen = decode_view(data, self.ring_names)
                    if seen is not None:
                        view = (seen, arrived)
                    continue
                report.replies += 1
                report.states[reply.state] = report.states.get(reply.state, 0) + 1
                last_reply_rx = arrived
                values = (*reply.force, *reply.torque, reply.grip_force)
                if not all(map(math.isfinite, values)):
                    report.nonfinite_replies += 1
                    force[:], grip_force = 0.0, 0.0
                    continue
                f = math.sqrt(sum(x * x for x in reply.force))
                m = math.sqrt(sum(x * x for x in reply.torque))
                report.force_max_N, report.torque_max_Nm = max(report.force_max_N, f), max(report.torque_max_Nm, m)
                report.grip_force_max_N = max(report.grip_force_max_N, abs(reply.grip_force))
                report.force_limit_violations += self._limits_exceeded(f, m, abs(reply.grip_force))
                if reply.ack_seq > last_ack:
                    last_ack = reply.ack_seq
                    rtt = arrived - reply.echo_time_s
                    self._rtt.append(rtt)
                    report.late += rtt > LATE_S
                if estop_seq is not None and reply.ack_seq >= estop_seq and (f > 0.0 or m > 0.0 or reply.grip_force != 0.0):
                    report.estop_replies_with_force += 1
                force[:3], force[3:], grip_force = reply.force, reply.torque, reply.grip_force
                if reply.state == "running" or reply.state == "faded":
                    if running_since is None:  # a trial began: the hand takes the handle where it is
                        running_since, estop_seq, trainee, action = now, None, None, _HANDS_OFF
                elif running_since is not None:  # the trial ended
                    running_since, trainee, action = None, None, _HANDS_OFF
                    report.trials += 1
                cut = False
            if last_reply_rx is not None and now - last_reply_rx > watchdog and not cut:
                cut = True
                report.watchdog_cuts += 1
                report.watchdog_cut_ms_max = max(report.watchdog_cut_ms_max, (now - last_reply_rx) * 1e3)
            if cut:
                force[:], grip_force = 0.0, 0.0
            # ---- the hand, the device, the datagram
            into = now - running_since if running_since is not None else 0.0
            flags = 0
            if self.trajectory is not None:
                T, grip, clutch = self.trajectory.at(into) if running_since is not None else self.trajectory.at(0.0)
                flags |= (FLAG_CLUTCH if clutch else 0) | (FLAG_SYNTHETIC if self.trajectory.synthetic else 0)
            else:
                state = device.step(action.hand_wrench, action.hand_grip_force, force, grip_force)
                T, grip = state.T_device_handle, state.grip_angle
                flags |= FLAG_VIEW | FLAG_SYNTHETIC | (FLAG_CLUTCH if action.clutch_pressed else 0)
            if running_since is not None and s.estop_at_s is not None and into >= s.estop_at_s:
                flags |= FLAG_ESTOP
                if estop_seq is None:
                    estop_seq = seq
            silent = running_since is not None and s.silence_at_s is not None and s.silence_at_s <= into < s.silence_at_s + s.silence_for_s
            if not silent:
                try:
                    self.sock.send(encode_handle(seq, now, T, grip, flags, 0, self._token))
                    report.sent += 1
                except OSError:
                    pass  # nobody listens yet (ICMP): keep sending
                seq += 1
            if self.trajectory is None and running_since is not None and view is not None:
                seen, at = view
                observation = seen._replace(t=seen.t + (self._clock() - at))
                if trainee is None:
                    rng = np.random.default_rng([s.seed, report.trials])
                    trainee = ScriptedTrainee(
                        self.trainee_params, self.scene, self.benchmark.along_path, rng,
                        mapping=self.teleop, device=self.device_params, dt=PERIOD_S,
                    )  # fmt: skip
                    action = trainee.reset(observation, state)
                else:
                    action = trainee.step(observation, state)
        self.sock.close()
        rtt = np.frombuffer(self._rtt, dtype=float) * 1e3
        report.answered = len(rtt)
        if len(rtt):
            report.rtt_ms_p50, report.rtt_ms_p99 = percentiles(rtt, (50.0, 99.0))
            report.rtt_ms_max = float(rtt.max())
        return report


def write_report(report: DeviceSimReport, path: Path | None) -> None:
    """The report as JSON (to `path`, written whole or not at all), and nothing when `path` is None."""
    if path is None:
        return
    temporary = path.with_name(path.name + ".part")
    temporary.write_text(json.dumps(asdict(report), indent=1))
    temporary.replace(path)
