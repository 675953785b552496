"""The network haptic device over loopback: round trip, losses, and the safety promises, with ``device-sim``.

This process is the station: it listens on a free loopback port and runs trials in real time with
the ``network`` backend (:func:`twinscope.app.trials.live.run_live_trial`), real-time scheduling
where permitted. ``twinscope device-sim`` runs as a separate process (a scripted intermediate trainee
on its virtual device, benchmark two, assistance on). Two trials:

1. ``seconds`` long: the round trip and the losses. Midway the device goes silent for 50 ms
   (its input goes stale at the station), and near the end it presses its e-stop button;
2. a station stall: one tick 3 s in sleeps 60 ms (longer than ``[safety] stall_after``).

Figures: ``rtt_ms_p50`` / ``rtt_ms_p99`` (device clock: from sending a datagram to the reply carrying
the force computed from it), ``lost`` (datagrams sent that never reached the station), ``late``
(answered after more than 2 ms), ``force_limit_violations`` (replies over the device's limits),
``stale_to_zero_ms`` (the station: from the input going stale to a zero output), ``stall_cutout_ms``
(the device: from the last reply before the stall to its zero force; the device's watchdog does it,
as a Force Dimension device's firmware does, and the station aborts the trial when it resumes),
``estop_ticks`` (replies answering the e-stop datagram or later that still carried a force), the
trials' outcomes and the machine's load when the bench started.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from twinscope.app.devices.network import NetworkDevice
from twinscope.app.trials.live import run_live_trial
from twinscope.app.trials.pacing import raise_priority
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialLoop, TrialSpec, warm_up

STALL_AT_S = 3.0  # into the second trial [s]
STALL_S = 0.06  # [s]


def _stall_once(loop: TrialLoop) -> None:
    if loop.ticks == round(STALL_AT_S / loop.dt):
        time.sleep(STALL_S)


def run(seconds: float = 20.0) -> dict[str, Any]:
    load = os.getloadavg()[0]
    scheduling = raise_priority(True)
    spec = TrialSpec(benchmark=2, assist=True, trainee="device-sim", seed=0, operator="person", time_limit_s=seconds)
    stall_spec = TrialSpec(benchmark=2, assist=True, trainee="device-sim", seed=1, operator="person", time_limit_s=seconds)
    warm_up()
    with tempfile.TemporaryDirectory(prefix="twinscope-bench-device-") as folder, TrialStore.open(Path(folder)) as store:
        with NetworkDevice("127.0.0.1", 0, connect_timeout_s=60.0) as device:
            host, port = device.address
            report_path = Path(folder) / "device-sim.json"
            sim = subprocess.Popen(
                [
                    sys.executable, "-m", "twinscope.app.cli", "device-sim", "--station", f"{host}:{port}", "--trials", "2",
                    "--silence-at", f"{seconds / 2:g}", "--silence-for", "0.05", "--estop-at", f"{seconds - 2.0:g}",
                    "--report", str(report_path),
                ],
                stdout=subprocess.DEVNULL,
            )  # fmt: skip
            try:
                session = store.create_session("twinscope bench device", "simulated")
                first = run_live_trial(store, session, spec, device)
                received = device.counts.received
                pause = time.perf_counter() + 0.5
                while time.perf_counter() < pause:  # between trials: the station answers idle
                    device.idle()
                    time.sleep(0.001)
                second = run_live_trial(store, session, stall_spec, device, after_tick=_stall_once)
                end = time.perf_counter() + 1.0
                while sim.poll() is None and time.perf_counter() < end:
                    device.idle()
                    time.sleep(0.001)
                sim.wait(timeout=10.0)
            finally:
                if sim.poll() is None:
                    sim.kill()
                    sim.wait()
        report = json.loads(report_path.read_text())
    return {
        "rtt_ms_p50": report["rtt_ms_p50"],
        "rtt_ms_p99": report["rtt_ms_p99"],
        "rtt_ms_max": report["rtt_ms_max"],
        "sent": report["sent"],
        "lost": report["sent"] - device.counts.received,
        "late": report["late"],
        "answered": report["answered"],
        "force_limit_violations": report["force_limit_violations"],
        "nonfinite_replies": report["nonfinite_replies"],
        "stale_to_zero_ms": first["safety"]["stale_to_zero_max_ms"],
        "stale_episodes": first["safety"]["stale_episodes"],
        "stall_cutout_ms": report["watchdog_cut_ms_max"],
        "estop_ticks": report["estop_replies_with_force"],
        "first_trial": f"{first['outcome']}: {first['abort_reason'] or 'time limit'}",
        "first_trial_datagrams_received": received,
        "second_trial": f"{second['outcome']}: {second['abort_reason']}",
        "station_period_us_p99": first["station"]["period_us_p99"],
        "station_overruns": first["station"]["overruns"],
        "force_max_N": report["force_max_N"],
        "scheduling": scheduling,
        "load_average_1min": load,
    }
