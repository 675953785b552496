"""The scripted trainee's tick, compiled (numba): the planned TCP motion and the hand's intent.

Each tick the trainee evaluates its plan (minimum-jerk submovements), maps it through its internal
model of the teleoperation, adds tremor and drift and updates the set-point offset; the model is
described in :mod:`twinscope.app.operator.trainee`, which calls these.

Data: :data:`TRAINEE`, one record of the trainee's per-tick constants and state (an array of shape
(1,)), its ``plan`` a :data:`PLAN`: a base position plus overlapping minimum-jerk submovements
(:data:`SUBMOVEMENT`), at most :data:`MAX_MOVES` of them active at once.

Legend: p_* positions [m], v_* velocities [m/s]; world frame for the plan, device frame for the
intent; t is the simulation time [s], plan_t the plan's own clock [s] (it waits while the clutch is
pressed).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

_F8 = np.float64
NOISE_ROWS = 1024  # ticks a block of noise draws lasts
MAX_MOVES = 32  # submovements a plan holds at once

TREMOR = np.dtype(
    [
        ("a1", _F8),  # the resonator x_n = a1 x_{n-1} + a2 x_{n-2} + gain w_n, per device axis
        ("a2", _F8),
        ("gain", _F8),  # [m]
        ("previous", _F8, (3,)),  # x_{n-1}, device [m]
        ("older", _F8, (3,)),  # x_{n-2}, device [m]
    ],
    align=True,
)
DRIFT = np.dtype(
    [
        ("decay", _F8),  # a of the smoothed Ornstein-Uhlenbeck drift d' = a d + (1 - a) u, u' = a u + gain w
        ("gain", _F8),  # noise gain of the source u: of the fine or of the gross drift amplitude [m]
        ("value", _F8, (3,)),  # d, device [m]
        ("source", _F8, (3,)),  # u, device [m]
    ],
    align=True,
)
GRIP_MOVE = np.dtype(
    [
        ("start_angle", _F8),  # [rad]
        ("end_angle", _F8),  # [rad]
        ("t0", _F8),  # [s]
        ("duration", _F8),  # [s]
    ],
    align=True,
)
CLUTCH = np.dtype(
    [
        ("pressed", np.bool_),
        ("t0", _F8),  # when it was pressed [s]
        ("duration", _F8),  # [s]
        ("delta", _F8, (3,)),  # the hand's re-centring displacement, device [m]
    ],
    align=True,
)
NOISE_DRAW = np.dtype([("tremor", _F8, (3,)), ("drift", _F8, (3,))], align=True)  # a tick's unit normal draws, device axes
SUBMOVEMENT = np.dtype([("t0", _F8), ("duration", _F8), ("delta", _F8, (3,))], align=True)  # start [s], duration [s], world [m]
PLAN = np.dtype(
    [
        ("base", _F8, (3,)),  # where the finished submovements have brought the plan, world [m]
        ("first", np.int64),  # the active submovements are moves[first:end]
        ("end", np.int64),
        ("moves", SUBMOVEMENT, (MAX_MOVES,)),
    ],
    align=True,
)
TRAINEE = np.dtype(
    [
        ("dt", _F8),  # the tick [s]
        ("R_device_world_scaled", _F8, (3, 3)),  # the internal model of the mapping: R_device_world / motion scaling
        ("yield_per_tick", _F8),  # guidance_yield dt: the share of the handle's lead the set point takes per tick
        ("offset", _F8, (3,)),  # device position of the internal model's origin [m]
        ("offset_rate", _F8, (3,)),  # d offset / dt of the visual servo, device [m/s]
        ("tremor", TREMOR),
        ("drift", DRIFT),
        ("grip", GRIP_MOVE),  # the grip's current minimum-jerk move
        ("clutch", CLUTCH),
        ("p_plan", _F8, (3,)),  # planned TCP position, world [m]
        ("v_plan", _F8, (3,)),  # planned TCP velocity, world [m/s]
        ("p_intent", _F8, (3,)),  # the hand's intended handle position, device [m]
        ("v_intent", _F8, (3,)),  # and velocity, device [m/s]
        ("plan", PLAN),  # the planned TCP motion, on the plan's clock
        ("noise", NOISE_DRAW, (NOISE_ROWS,)),  # a block of draws, one a tick
    ],
    align=True,
)


@njit(cache=True)
def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk profile and its derivative at normalised time tau in [0, 1]."""
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


@njit(cache=True)
def _evaluate(p: Any, t: float) -> tuple[float, float, float, float, float, float]:  # p: a PLAN record
    moves, base = p.moves, p.base
    first = p.first
    while first < p.end and t >= moves[first].t0 + moves[first].duration:
        delta = moves[first].delta
        base[0], base[1], base[2] = base[0] + delta[0], base[1] + delta[1], base[2] + delta[2]
        first += 1
    p.first = first
    x, y, z = base[0], base[1], base[2]
    vx = vy = vz = 0.0
    for i in range(first, p.end):
        move = moves[i]
        t0, duration, delta = move.t0, move.duration, move.delta
        if t <= t0:
            continue
        if t >= t0 + duration:
            x, y, z = x + delta[0], y + delta[1], z + delta[2]
            continue
        s, ds = min_jerk((t - t0) / duration)
        ds /= duration
        x, y, z = x + s * delta[0], y + s * delta[1], z + s * delta[2]
        vx, vy, vz = vx + ds * delta[0], vy + ds * delta[1], vz + ds * delta[2]
    return x, y, z, vx, vy, vz


@njit(cache=True)
def evaluate_plan(plan: np.ndarray, t: float) -> tuple[float, float, float, float, float, float]:
    """Planned position [m] and velocity [m/s] at plan time t [s] (plan: a :data:`PLAN` array of shape (1,)).

    Finished leading submovements fold into the base.
    """
    return _evaluate(plan[0], t)


@njit(cache=True)
def plan_end(plan: np.ndarray) -> tuple[float, float, float]:
    """Where the plan (a :data:`PLAN` array of shape (1,)) ends when every submovement is done [m]."""
    p = plan[0]
    x, y, z = p.base[0], p.base[1], p.base[2]
    for i in range(p.first, p.end):
        delta = p.moves[i].delta
        x, y, z = x + delta[0], y + delta[1], z + delta[2]
    return x, y, z


@njit(cache=True)
def _grip_at(grip: Any, t: float) -> tuple[float, float]:  # grip: a GRIP_MOVE record
    tau = (t - grip.t0) / grip.duration
    if tau <= 0.0:
        return grip.start_angle, 0.0
    if tau >= 1.0:
        return grip.end_angle, 0.0
    s, ds = min_jerk(tau)
    span = grip.end_angle - grip.start_angle
    return grip.start_angle + s * span, ds * span / grip.duration


@njit(cache=True)
def grip_intent(trainee: np.ndarray, t: float) -> tuple[float, float]:
    """The intended grip angle [rad] and its rate [rad/s] at time t [s]: the grip's minimum-jerk move."""
    return _grip_at(trainee[0].grip, t)


@njit(cache=True)
def hand_intent(trainee: np.ndarray, T_device_handle: np.ndarray, row: int, t: float, plan_t: float) -> tuple[float, float]:
    """One tick of the hand's intent into the record's p_intent and v_intent; returns the grip angle and rate [rad, rad/s].

    Draw `row` of the record's noise block is this tick's; the tremor, drift, offset and plan
    outputs are updated in place, the plan's finished submovements folded; trainee is a :data:`TRAINEE`
    array of shape (1,).
    """
    h = trainee[0]
    draw = h.noise[row]
    w, n = draw.tremor, draw.drift
    tremor, drift, clutch = h.tremor, h.drift, h.clutch
    # Tremor: resonator per device axis.
    previous, older = tremor.previous, tremor.older
    p0, p1, p2 = previous[0], previous[1], previous[2]
    t0 = tremor.a1 * p0 + tremor.a2 * older[0] + tremor.gain * w[0]
    t1 = tremor.a1 * p1 + tremor.a2 * older[1] + tremor.gain * w[1]
    t2 = tremor.a1 * p2 + tremor.a2 * older[2] + tremor.gain * w[2]
    previous[0], previous[1], previous[2] = t0, t1, t2
    older[0], older[1], older[2] = p0, p1, p2
    # Drift: smoothed Ornstein-Uhlenbeck per device axis.
    a = drift.decay
    d, u = drift.value, drift.source
    d0, d1, d2 = a * d[0] + (1.0 - a) * u[0], a * d[1] + (1.0 - a) * u[1], a * d[2] + (1.0 - a) * u[2]
    d[0], d[1], d[2] = d0, d1, d2
    u[0], u[1], u[2] = a * u[0] + drift.gain * n[0], a * u[1] + drift.gain * n[1], a * u[2] + drift.gain * n[2]
    # Planned TCP motion through the internal model of the mapping.
    x, y, z, vx, vy, vz = _evaluate(h.plan, plan_t)
    h.p_plan[0], h.p_plan[1], h.p_plan[2] = x, y, z
    h.v_plan[0], h.v_plan[1], h.v_plan[2] = vx, vy, vz
    R, offset, dt = h.R_device_world_scaled, h.offset, h.dt
    o0, o1, o2 = offset[0], offset[1], offset[2]
    if not clutch.pressed:
        rate = h.offset_rate
        o0, o1, o2 = o0 + rate[0] * dt, o1 + rate[1] * dt, o2 + rate[2] * dt
    b0 = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + o0
    b1 = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + o1
    b2 = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + o2
    if clutch.pressed:  # re-centring: the hand moves back to the workspace centre while the plan waits
        sj, dsj = min_jerk(min(1.0, (t - clutch.t0) / clutch.duration))
        dsj /= clutch.duration
        e = clutch.delta
        b0, b1, b2 = b0 + sj * e[0], b1 + sj * e[1], b2 + sj * e[2]
        c0, c1, c2 = dsj * e[0], dsj * e[1], dsj * e[2]
    else:
        c0 = R[0, 0] * vx + R[0, 1] * vy + R[0, 2] * vz
        c1 = R[1, 0] * vx + R[1, 1] * vy + R[1, 2] * vz
        c2 = R[2, 0] * vx + R[2, 1] * vy + R[2, 2] * vz
    i0, i1, i2 = b0 + d0 + t0, b1 + d1 + t1, b2 + d2 + t2
    h.p_intent[0], h.p_intent[1], h.p_intent[2] = i0, i1, i2
    h.v_intent[0], h.v_intent[1], h.v_intent[2] = c0 + (t0 - p0) / dt, c1 + (t1 - p1) / dt, c2 + (t2 - p2) / dt
    if not clutch.pressed:  # a steady push on the handle moves the hand's set point with it
        k, T = h.yield_per_tick, T_device_handle
        y0, y1, y2 = k * (T[0, 3] - i0), k * (T[1, 3] - i1), k * (T[2, 3] - i2)
        # but not back against the planned motion: the hand keeps pressing on along its way
        back, speed2 = y0 * c0 + y1 * c1 + y2 * c2, c0 * c0 + c1 * c1 + c2 * c2
        if back < 0.0 and speed2 > 0.0:
            y0, y1, y2 = y0 - back / speed2 * c0, y1 - back / speed2 * c1, y2 - back / speed2 * c2
        offset[0], offset[1], offset[2] = o0 + y0, o1 + y1, o2 + y2
    return _grip_at(h.grip, t)


@njit(cache=True)
def seen_poses(
    T_world_tcp: np.ndarray, T_world_ring: np.ndarray
) -> tuple[bool, tuple[float, float, float], tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """What a video frame shows of two 4x4 poses: (all entries finite, p_tcp, x_tcp, p_ring, z_ring), world.

    x_tcp is the jaws' closing direction (the TCP's x axis), z_ring the ring's axis.
    """
    finite = True
    for i in range(4):
        for j in range(4):
            finite = finite and math.isfinite(T_world_tcp[i, j]) and math.isfinite(T_world_ring[i, j])
    T, R = T_world_tcp, T_world_ring
    return finite, (T[0, 3], T[1, 3], T[2, 3]), (T[0, 0], T[1, 0], T[2, 0]), (R[0, 3], R[1, 3], R[2, 3]), (R[0, 2], R[1, 2], R[2, 2])


__all__ = [
    "CLUTCH",
    "DRIFT",
    "GRIP_MOVE",
    "MAX_MOVES",
    "NOISE_DRAW",
    "NOISE_ROWS",
    "PLAN",
    "SUBMOVEMENT",
    "TRAINEE",
    "TREMOR",
    "evaluate_plan",
    "grip_intent",
    "hand_intent",
    "min_jerk",
    "plan_end",
    "seen_poses",
]
