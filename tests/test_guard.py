"""The safety guard between the fixtures and the device: limits, rate limit, watchdog fade, cut-out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twinscope.app.devices.guard import OutputGuard
from twinscope.twin.device import load_device

DT = 1e-3
SIGMA7 = load_device("sigma7")


def _run(guard: OutputGuard, wrench: np.ndarray, grip: float, ticks: int, age_s: float = 0.0) -> list[tuple[np.ndarray, float]]:
    return [(w.copy(), g) for w, g in (guard.apply(wrench, grip, age_s) for _ in range(ticks))]


def test_the_output_never_exceeds_the_device_limits_and_ramps_at_the_rate_limit() -> None:
    guard = OutputGuard(SIGMA7, DT)
    huge = np.array([300.0, -400.0, 0.0, 3.0, 0.0, -4.0])
    out = _run(guard, huge, -50.0, 40)
    forces = [np.linalg.norm(w[:3]) for w, _ in out]
    torques = [np.linalg.norm(w[3:]) for w, _ in out]
    grips = [abs(g) for _, g in out]
    assert max(forces) <= 12.0 + 1e-9 and max(torques) <= 0.2 + 1e-12 and max(grips) <= 8.0 + 1e-12
    assert forces[-1] == pytest.approx(12.0) and torques[-1] == pytest.approx(0.2) and out[-1][1] == pytest.approx(-8.0)
    steps = np.diff([0.0, *forces])
    assert steps.max() <= 2400.0 * DT + 1e-9  # never faster than the file's force_rate_limit
    assert math.ceil(12.0 / (2400.0 * DT)) == sum(1 for f in forces if f < 12.0 - 1e-9) + 1  # full scale after 5 ticks
    np.testing.assert_allclose(out[-1][0][:3] / 12.0, huge[:3] / np.linalg.norm(huge[:3]))  # the direction kept
    assert guard.counts.limited == 40 and guard.counts.rate_limited > 0


def test_a_non_finite_wrench_renders_as_zero_and_is_counted() -> None:
    guard = OutputGuard(SIGMA7, DT)
    _run(guard, np.array([1.0, 0, 0, 0, 0, 0]), 0.0, 10)
    w, g = guard.apply(np.array([np.nan, 0, 0, 0, 0, 0]), 0.0, 0.0)
    assert np.isfinite(w).all() and np.linalg.norm(w[:3]) < 1.0  # heading to zero at the rate limit, never NaN
    w, g = guard.apply(np.zeros(6), math.inf, 0.0)
    assert np.isfinite(w).all() and math.isfinite(g)
    assert guard.counts.nonfinite == 2


def test_stale_input_fades_to_zero_within_10_ms_and_fresh_input_fades_back_in() -> None:
    guard = OutputGuard(SIGMA7, DT)
    force = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])
    _run(guard, force, 2.0, 20)
    assert guard.apply(force, 2.0, 0.002)[0][2] == pytest.approx(5.0)  # 2 ms old: still fresh
    stale = _run(guard, force, 2.0, 12, age_s=0.004)
    zero_at = next(i for i, (w, g) in enumerate(stale) if w[2] == 0.0 and g == 0.0)
    assert (zero_at + 1) * DT <= 0.010
    assert all(np.diff([w[2] for w, _ in stale[: zero_at + 1]]) < 0)
    assert guard.state == "faded"
    back = _run(guard, force, 2.0, 60)
    assert back[0][0][2] > 0.0 and back[0][0][2] < 1.0  # ramps, no jump
    assert back[-1][0][2] == pytest.approx(5.0) and guard.state == "running"


def test_a_cut_zeroes_the_output_on_the_same_tick_and_stays() -> None:
    guard = OutputGuard(SIGMA7, DT)
    force = np.array([6.0, 0.0, 0.0, 0.0, 0.1, 0.0])
    _run(guard, force, 3.0, 20)
    guard.cut("e-stop (test)")
    assert guard.state == "estop"
    for w, g in _run(guard, force, 3.0, 100):
        assert not w.any() and g == 0.0
    other = OutputGuard(SIGMA7, DT)
    other.cut("loop stall")
    assert other.state == "aborted"


def test_the_time_from_stale_input_to_zero_output_is_measured_per_episode() -> None:
    guard = OutputGuard(SIGMA7, DT)
    force = np.array([0.0, 4.0, 0.0, 0.0, 0.0, 0.0])
    _run(guard, force, 0.0, 10)
    ages = [0.0035 + i * DT for i in range(20)]  # stale 0.5 ms before the first of these ticks
    out = [guard.apply(force, 0.0, age)[0][1] for age in ages]
    ticks_to_zero = out.index(0.0) + 1
    assert guard.counts.stale_episodes == 1
    assert guard.counts.stale_to_zero_max_ms == pytest.approx(0.5 + (ticks_to_zero - 1) * 1.0)
    assert guard.counts.stale_to_zero_max_ms <= 10.0
    _run(guard, force, 0.0, 100)
    _run(guard, force, 0.0, 3, age_s=0.01)
    assert guard.counts.stale_episodes == 2  # a second episode, ended by fresh input before zero
