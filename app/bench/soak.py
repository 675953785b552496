"""A long run of the station with a network haptic device and a browser: timing and memory over minutes.

The station runs as ``twinscope serve --device network`` runs it (the simulation process, the viser
server, the UI thread) on free local ports, with ``twinscope device-sim`` (a scripted intermediate
trainee) as the device and one headless Chromium showing the page. A person's trials (the device
drives them) run back to back for ``minutes`` of ticking (benchmark two, assistance on, at most
180 s each). Memory is the resident set of the simulation process and of this server process,
after the first trial (everything loaded and compiled) and at the end; the bench keeps its own
figures in constant memory (1 us histograms), so the growth is the station's.

Figures: ``period_us_p50``, ``period_us_p99``, ``overruns``, ``slips`` over all ticks, the trials and
their outcomes, ``rss_growth_mib`` (simulation plus server, end minus after the first trial) and each
part, the device's round trip as ``device-sim`` measured it, the scheduling and the machine's load.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

from twinscope.app.bench.realtime import run_trials
from twinscope.app.devices.choice import DeviceChoice
from twinscope.app.station.headless import chromium_page, wait_for_station
from twinscope.app.station.page import StationUi, start_viser, stop_viser
from twinscope.app.station.runner import Station, StationSettings

FIRST_TRIAL_S = 20.0  # the trial after which memory is first measured [s]


def rss_mib(pid: int) -> float:
    """The resident set of a process [MiB] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _sample(sim_pid: int, samples: list[tuple[float, float]], done: threading.Event) -> None:
    """The simulation's and this process's resident sets [MiB], once a minute, until `done`."""
    while not done.wait(60.0):
        samples.append((round(rss_mib(sim_pid), 1), round(rss_mib(os.getpid()), 1)))


def _person(seed: int, time_limit_s: float) -> StationSettings:
    return StationSettings(operator="person", trainee="device-sim", seed=seed, time_limit_s=time_limit_s)


def run(minutes: float = 1.0) -> dict[str, Any]:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="twinscope-bench-soak-") as folder:
        store = Path(folder)
        listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a free UDP port for the device
        listen.bind(("127.0.0.1", 0))
        port = listen.getsockname()[1]
        listen.close()
        station = Station(store, label="twinscope bench soak", device=DeviceChoice("network", "127.0.0.1", port))
        station.open()
        assert station.sim_pid is not None
        host = "127.0.0.1"
        report_path = store / "device-sim.json"
        sim = subprocess.Popen(
            [sys.executable, "-m", "twinscope.app.cli", "device-sim", "--station", f"{host}:{port}", "--report", str(report_path)],
            stdout=subprocess.DEVNULL,
        )
        server = start_viser("127.0.0.1", 0)
        ui = StationUi(server, station, store, "dlr")
        ui_thread = threading.Thread(target=ui.run, name="twinscope-ui", daemon=True)
        ui_thread.start()
        try:
            with chromium_page(f"http://127.0.0.1:{server.get_port()}/") as page:
                wait_for_station(page)
                first_periods, _, first = run_trials(station, FIRST_TRIAL_S, 0, _person)
                rss_start = (rss_mib(station.sim_pid), rss_mib(os.getpid()))
                sampling = threading.Event()
                samples: list[tuple[float, float]] = []
                sampler = threading.Thread(target=_sample, args=(station.sim_pid, samples, sampling), daemon=True)
                sampler.start()
                periods, ticks, counts = run_trials(station, minutes * 60.0, first["seed"], _person)
                sampling.set()
                sampler.join()
                rss_end = (rss_mib(station.sim_pid), rss_mib(os.getpid()))
                clients = len(server.get_clients())
                page.screenshot()  # the page still draws at the end
        finally:
            ui.stop()
            ui_thread.join(timeout=5.0)
            station.close()
            stop_viser(server)
            sim.terminate()
            sim.wait(timeout=10.0)
        device = json.loads(report_path.read_text()) if report_path.exists() else {}
    return {
        "period_us_p50": periods.percentile(50),
        "period_us_p99": periods.percentile(99),
        "overruns": counts["overruns"],
        "slips": counts["slips"],
        "tick_us_p99": ticks.percentile(99),
        "seconds": periods.n / 1e3,
        "trials": counts["trials"],
        "outcomes": counts["outcomes"],
        "abort_reasons": counts["abort_reasons"],
        "rss_growth_mib": (rss_end[0] - rss_start[0]) + (rss_end[1] - rss_start[1]),
        "rss_simulation_mib": [rss_start[0], rss_end[0]],
        "rss_server_mib": [rss_start[1], rss_end[1]],
        "rss_each_minute_mib": samples,  # (simulation, server)
        "device_rtt_ms_p50": device.get("rtt_ms_p50"),
        "device_rtt_ms_p99": device.get("rtt_ms_p99"),
        "device_force_limit_violations": device.get("force_limit_violations"),
        "first_trial_period_us_p99": first_periods.percentile(99),
        "clients": clients,
        "scheduling": station.scheduling,
        "load_average_1min": load,
        "cores": os.cpu_count() or 0,
    }
