"""The safety guard between the fixtures and the device: what may reach the hand.

Every tick, in this order (numbers from the device file's ``[safety]`` table,
:class:`~twinscope.twin.device.SafetyParameters`):

1. a cut (e-stop, loop stall, an aborted trial) latches the output at zero from that tick on;
2. a wrench or grip force that is not finite renders as zero (counted);
3. limits: the force, torque and grip force are scaled down to the device's limits, keeping direction;
4. rate limit: from one tick to the next the force, torque and grip force change by at most their
   rate limit times dt (a switched fixture ramps in over a few ticks instead of jolting the hand);
5. watchdog: input older than ``stale_after`` fades the output's gain linearly to zero within
   ``fade_out``; fresh input fades it back in over ``fade_in``.

The wrench is ``[f; m]`` in device axes [N, N m]; the grip force at the finger pads [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from twinscope.app.devices.interface import StationState
from twinscope.twin.device import DeviceParameters
from twinscope.twin.spatial import limit_norm


@dataclass
class GuardCounts:
    """What the guard changed, since the trial started."""

    nonfinite: int = 0  # ticks whose wrench or grip force was not finite
    limited: int = 0  # ticks scaled down to the device's limits
    rate_limited: int = 0  # ticks whose change was held to the rate limit
    faded: int = 0  # ticks with the watchdog's gain below 1 (stale input)
    stale_episodes: int = 0  # times the input went stale
    stale_to_zero_max_ms: float = 0.0  # longest time from the input going stale to a zero output [ms]


_ROUNDING = 1.0 + 1e-9  # a vector the fixtures already limited may come out a rounding error longer: not counted


class OutputGuard:
    """Limits, rate limit, watchdog and cut-out for one device; :meth:`apply` once per tick."""

    def __init__(self, device: DeviceParameters, dt: float) -> None:
        safety = device.safety
        self.safety = safety
        self.dt = dt
        self._force_limit = device.translation.force_limit
        self._torque_limit = device.rotation.torque_limit
        self._grip_limit = device.grip.force_limit
        self._force_step = safety.force_rate_limit * dt
        self._torque_step = safety.torque_rate_limit * dt
        self._grip_step = safety.grip_force_rate_limit * dt
        self._gain_down = dt / safety.fade_out
        self._gain_up = dt / safety.fade_in
        self.counts = GuardCounts()
        self.cut_reason: str | None = None
        self.gain = 1.0
        self._stale_for: float | None = None  # how long the input has been stale [s] (None: fresh)
        self._zero_noted = False  # this stale episode's time to zero is counted
        self._held = [0.0] * 6  # the rate-limited wrench before the gain
        self._held_grip = 0.0
        self.wrench = np.zeros(6)  # the output of the last tick
        self.grip_force = 0.0

    @property
    def state(self) -> StationState:
        """What the device is told: cut (``estop``, ``aborted``), ``faded`` (stale input) or ``running``."""
        if self.cut_reason is not None:
            return "estop" if self.cut_reason.startswith("e-stop") else "aborted"
        return "faded" if self.gain < 1.0 else "running"

    def cut(self, reason: str) -> None:
        """Zero the output from now on (the first reason is kept)."""
        if self.cut_reason is None:
            self.cut_reason = reason
        self.wrench[:] = 0.0
        self.grip_force = 0.0
        self._held = [0.0] * 6
        self._held_grip = 0.0
        self.gain = 0.0

    def apply(self, wrench: np.ndarray, grip_force: float, input_age_s: float) -> tuple[np.ndarray, float]:
        """This tick's output for the fixtures' `wrench` and `grip_force` with input `input_age_s` old."""
        if self.cut_reason is not None:
            return self.wrench, 0.0
        counts = self.counts
        fx, fy, fz, mx, my, mz = wrench.tolist()
        g = float(grip_force)
        if not all(map(math.isfinite, (fx, fy, fz, mx, my, mz, g))):
            counts.nonfinite += 1
            fx = fy = fz = mx = my = mz = g = 0.0
        over = (
            fx * fx + fy * fy + fz * fz > (self._force_limit * _ROUNDING) ** 2
            or mx * mx + my * my + mz * mz > (self._torque_limit * _ROUNDING) ** 2
        )
        fx, fy, fz, _ = limit_norm(fx, fy, fz, self._force_limit)
        mx, my, mz, _ = limit_norm(mx, my, mz, self._torque_limit)
        grip_limited = abs(g) > self._grip_limit
        if grip_limited:
            g = math.copysign(self._grip_limit, g)
        counts.limited += over or grip_limited
        h = self._held
        dfx, dfy, dfz, force_rated = limit_norm(fx - h[0], fy - h[1], fz - h[2], self._force_step)
        dmx, dmy, dmz, torque_rated = limit_norm(mx - h[3], my - h[4], mz - h[5], self._torque_step)
        dg = g - self._held_grip
        grip_rated = abs(dg) > self._grip_step
        if grip_rated:
            dg = math.copysign(self._grip_step, dg)
        counts.rate_limited += force_rated or torque_rated or grip_rated
        h = self._held = [h[0] + dfx, h[1] + dfy, h[2] + dfz, h[3] + dmx, h[4] + dmy, h[5] + dmz]
        self._held_grip += dg
        if input_age_s > self.safety.stale_after:
            if self._stale_for is None:  # stale since between the last tick and this one
                counts.stale_episodes += 1
                self._stale_for, self._zero_noted = input_age_s - self.safety.stale_after, False
            else:
                self._stale_for += self.dt
            self.gain = max(0.0, self.gain - self._gain_down)
            if self.gain == 0.0 and not self._zero_noted:
                counts.stale_to_zero_max_ms = max(counts.stale_to_zero_max_ms, self._stale_for * 1e3)
                self._zero_noted = True
        else:
            self._stale_for = None
            self.gain = min(1.0, self.gain + self._gain_up)
        gain = self.gain
        if gain < 1.0:
            counts.faded += 1
        out = self.wrench
        out[0], out[1], out[2], out[3], out[4], out[5] = (gain * x for x in h)
        self.grip_force = gain * self._held_grip
        return out, self.grip_force
