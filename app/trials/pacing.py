"""Pacing a loop to the wall clock at 1 kHz: the station's, a real-time trial's, the device simulator's.

:class:`Pacer`: sleep until :data:`SPIN_S` before the tick's deadline, then spin on the clock; a tick
that starts more than :data:`LATE_S` after its deadline is an overrun; a late tick leaves the schedule
as it was, so the next ones start as soon as they can until the loop is back on time; behind by more
than :data:`MAX_LAG_S`, the schedule is reset to now (a slip). The period is measured from tick start
to tick start (:attr:`Pacer.last_period_s`: the newest). Why these choices: docs/calibration.md#station.
"""

from __future__ import annotations

import math
import os
import time
from array import array
from dataclasses import dataclass

import numpy as np

PERIOD_S = 1e-3  # the loop's period [s]
SPIN_S = 2e-4  # sleep until this long before a deadline, then spin [s]
LATE_S = 1e-4  # a tick starting later than this after its deadline is an overrun [s]
MAX_LAG_S = 5e-3  # further behind than this, the schedule restarts from now (a slip) [s]
RATE_WINDOW = 1000  # ticks over which a loop rate is measured
RT_PRIORITY = 20  # SCHED_FIFO priority of a real-time loop's process (1..99)


@dataclass(frozen=True, kw_only=True)
class LoopRate:
    """The loop's timing over a window of ticks (people's units: us)."""

    hz: float = 0.0  # ticks per second of wall time
    period_us_p50: float = 0.0
    period_us_p99: float = 0.0
    tick_us_p50: float = 0.0
    tick_us_p99: float = 0.0
    overruns: int = 0  # since the trial started
    slips: int = 0
    scheduling: str = ""


class Pacer:
    """Sleep then spin to a fixed period; measures each period (start to start) and each tick's work."""

    def __init__(self, period_s: float = PERIOD_S, *, spin_s: float = SPIN_S, late_s: float = LATE_S, max_lag_s: float = MAX_LAG_S) -> None:
        self.period_s, self.spin_s, self.late_s, self.max_lag_s = period_s, spin_s, late_s, max_lag_s
        self.periods = array("d")  # [s]
        self.works = array("d")  # [s]
        self.overruns = 0
        self.slips = 0
        self._deadline = 0.0
        self._last = 0.0
        self.last_period_s = 0.0  # the newest period (tick start to tick start) [s]; 0 before the second tick

    def start(self) -> None:
        """The first tick is due now (after a pause too: the pause is no period)."""
        self._deadline = self._last = time.perf_counter()
        self.last_period_s = 0.0

    def wait(self) -> float:
        """Until this tick's deadline; returns the tick's start time [s, perf_counter]."""
        deadline = self._deadline
        remaining = deadline - time.perf_counter()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        now = time.perf_counter()
        while now < deadline:
            now = time.perf_counter()
        late = now - deadline
        if late > self.late_s:
            self.overruns += 1
            if late > self.max_lag_s:
                self.slips += 1
                deadline = now
        if self.works:
            self.last_period_s = now - self._last
            self.periods.append(self.last_period_s)
        self._last = now
        self._deadline = deadline + self.period_s
        return now

    def time_left(self) -> float:
        """From now to the next tick's deadline [s] (negative when the loop is behind)."""
        return self._deadline - time.perf_counter()

    def worked(self, start: float, end: float) -> None:
        self.works.append(end - start)

    def rate(self, window: int = RATE_WINDOW, scheduling: str = "") -> LoopRate:
        periods = np.frombuffer(self.periods, dtype=float)[-window:] if self.periods else np.zeros(1)
        works = np.frombuffer(self.works, dtype=float)[-window:] if self.works else np.zeros(1)
        mean = float(periods.mean())
        period_p50, period_p99 = percentiles(periods, (50.0, 99.0))
        tick_p50, tick_p99 = percentiles(works, (50.0, 99.0))
        return LoopRate(
            hz=1.0 / mean if mean > 0 else 0.0,
            period_us_p50=period_p50 * 1e6,
            period_us_p99=period_p99 * 1e6,
            tick_us_p50=tick_p50 * 1e6,
            tick_us_p99=tick_p99 * 1e6,
            overruns=self.overruns,
            slips=self.slips,
            scheduling=scheduling,
        )


def percentiles(values: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """``np.percentile(values, qs)`` (linear interpolation) from one partial sort, in a third of its time."""
    n = len(values)
    positions = [q / 100.0 * (n - 1) for q in qs]
    below = [math.floor(x) for x in positions]
    above = [min(i + 1, n - 1) for i in below]
    ordered = np.partition(values, sorted(set(below + above)))
    return [float(ordered[lo] + (ordered[hi] - ordered[lo]) * (x - lo)) for x, lo, hi in zip(positions, below, above, strict=True)]


def stall_reason(period_s: float) -> str:
    """An aborted trial's reason after a loop stall of `period_s` [s] between two ticks."""
    return f"loop stall: {period_s * 1e3:.0f} ms between two ticks (the force was cut)"


def raise_priority(realtime: bool) -> str:
    """Real-time scheduling for this process where permitted; what was granted."""
    if not realtime:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        return f"SCHED_FIFO {RT_PRIORITY}"
    except (OSError, AttributeError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal (real-time scheduling not permitted)"
