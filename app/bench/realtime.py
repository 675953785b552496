"""Real time of the training station: loop period and tick time at 1 kHz, without and with a browser.

The station runs as `twinscope serve` runs it (the simulation process, the viser server, the UI
thread) on a free local port. Scripted trials (benchmark two, assistance on, the intermediate
preset, seeds 0, 1, ...) run back to back: first for `baseline_seconds` of ticking with no browser,
then for `seconds` with a real headless Chromium showing the page (WebGL on the CPU) in its first view,
the endoscope's (``client_views``). Only ticks
inside trials count (not the store writes between them).

Figures: ``period_us_p50``, ``period_us_p99`` and ``overruns`` (ticks that started more than 0.1 ms
after their deadline; a late tick keeps the schedule, so the ticks catching up after it count too)
with the browser connected; ``tick_us_p99_without_client`` and ``tick_us_p99_with_client``
(the time of `TrialLoop.tick`); ``tick_p99_ratio`` (with / without); the scheduling the simulation
got and the machine's load average when the bench started.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from twinscope.app.station.headless import chromium_page, wait_for_station
from twinscope.app.station.page import StationUi, start_viser, stop_viser
from twinscope.app.station.runner import Station, StationError, StationSettings

TRIAL_LIMIT_S = 180.0


class TimeHistogram:
    """Times [us] counted in 1 us bins: percentiles and a count in constant memory, however long the run."""

    def __init__(self, max_us: int = 200_000) -> None:
        self.counts = np.zeros(max_us + 1, dtype=np.int64)  # the last bin holds everything longer

    def add(self, times_us: np.ndarray) -> None:
        bins = np.clip(np.rint(times_us), 0, len(self.counts) - 1).astype(np.int64)
        self.counts += np.bincount(bins, minlength=len(self.counts))

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def percentile(self, q: float) -> float:
        """The q-th percentile [us]: the smallest time (to the microsecond) with at least q % of the times at or below it."""
        cumulative = np.cumsum(self.counts)
        return float(np.searchsorted(cumulative, q / 100.0 * cumulative[-1]))


def scripted(seed: int, time_limit_s: float) -> StationSettings:
    """The bench's trials: benchmark two, assistance on, the intermediate preset."""
    return StationSettings(seed=seed, time_limit_s=time_limit_s)


def run_trials(
    station: Station, seconds: float, first_seed: int, settings: Callable[[int, float], StationSettings] = scripted
) -> tuple[TimeHistogram, TimeHistogram, dict[str, Any]]:
    """Trials back to back until `seconds` of ticking; periods [us], ticks [us], counts (trials, overruns, slips, next seed,
    outcomes, abort reasons). `settings(seed, time_limit_s)`: the next trial's."""
    counts: dict[str, Any] = {"trials": 0, "overruns": 0, "slips": 0, "seed": first_seed, "outcomes": {}, "abort_reasons": []}
    periods, ticks = TimeHistogram(), TimeHistogram()
    done = threading.Event()
    result: dict[str, Any] = {}

    def listener(kind: str, payload: Any) -> None:
        if kind in ("finished", "aborted", "refused", "fatal", "gone"):
            result.clear()
            result.update(kind=kind, **payload)
            done.set()

    station.listen(listener)
    try:
        return _trials_until(station, seconds, settings, done, result, periods, ticks, counts)
    finally:
        station.unlisten(listener)


def _trials_until(
    station: Station,
    seconds: float,
    settings: Callable[[int, float], StationSettings],
    done: threading.Event,
    result: dict[str, Any],
    periods: TimeHistogram,
    ticks: TimeHistogram,
    counts: dict[str, Any],
) -> tuple[TimeHistogram, TimeHistogram, dict[str, Any]]:
    remaining = seconds
    while remaining > 0.05:
        done.clear()
        station.start(settings(counts["seed"], min(TRIAL_LIMIT_S, max(1.0, remaining))))
        if not done.wait(remaining + 120.0):
            raise StationError("a bench trial did not end in time")
        if result["kind"] != "finished" and not (result["kind"] == "aborted" and result.get("status") == "complete"):
            raise StationError(f"a bench trial ended with {result['kind']}: {result.get('message') or result.get('reason')}")
        periods.add(result["periods_us"])
        ticks.add(result["ticks_us"])
        remaining -= result["summary"]["duration_s"]
        loop = result["summary"]["station"]
        counts["overruns"] += loop["overruns"]
        counts["slips"] += loop["slips"]
        counts["trials"] += 1
        counts["seed"] += 1
        outcome = result["summary"]["outcome"]
        counts["outcomes"][outcome] = counts["outcomes"].get(outcome, 0) + 1
        if outcome == "aborted":
            counts["abort_reasons"].append(result["summary"]["abort_reason"])
    return periods, ticks, counts


def run(seconds: float = 60.0, baseline_seconds: float = 30.0) -> dict[str, Any]:
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="twinscope-bench-realtime-") as folder:
        store = Path(folder)
        station = Station(store, label="twinscope bench realtime")
        station.open()
        server = start_viser("127.0.0.1", 0)
        ui = StationUi(server, station, store, "dlr")
        ui_thread = threading.Thread(target=ui.run, name="twinscope-ui", daemon=True)
        ui_thread.start()
        try:
            quiet_periods, quiet_ticks, quiet = run_trials(station, baseline_seconds, 0)
            with chromium_page(f"http://127.0.0.1:{server.get_port()}/") as page:
                wait_for_station(page)
                clients = len(server.get_clients())
                views = sorted(set(ui.client_views().values()))  # the page opens on the endoscope view
                periods, ticks, counts = run_trials(station, seconds, quiet["seed"])
                page.screenshot()  # the page still draws at the end
        finally:
            ui.stop()
            ui_thread.join(timeout=5.0)
            station.close()
            stop_viser(server)
    quiet_p99 = quiet_ticks.percentile(99)
    with_p99 = ticks.percentile(99)
    return {
        "period_us_p50": periods.percentile(50),
        "period_us_p99": periods.percentile(99),
        "overruns": counts["overruns"],
        "slips": counts["slips"],
        "tick_us_p99_without_client": quiet_p99,
        "tick_us_p99_with_client": with_p99,
        "tick_p99_ratio": with_p99 / quiet_p99 if quiet_p99 > 0 else float("nan"),
        "period_us_p99_without_client": quiet_periods.percentile(99),
        "tick_us_p50_without_client": quiet_ticks.percentile(50),
        "tick_us_p50_with_client": ticks.percentile(50),
        "seconds_with_client": periods.n / 1e3,
        "seconds_without_client": quiet_periods.n / 1e3,
        "overruns_without_client": quiet["overruns"],
        "trials": counts["trials"] + quiet["trials"],
        "clients": clients,
        "client_views": views,
        "scheduling": station.scheduling,
        "load_average_1min": load,
        "cores": os.cpu_count() or 0,
    }
