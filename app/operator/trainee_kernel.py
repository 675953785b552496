"""The arithmetic of the scripted trainee's tick, compiled (numba): the planned TCP motion and the hand's intent.

Each tick the trainee evaluates its plan (minimum-jerk submovements), maps it through its internal
model of the teleoperation, adds tremor and drift and updates the set-point offset: some sixty float
operations, which as Python bytecode cost more than the rest of the tick. The maths is that of
:mod:`twinscope.app.operator.trainee`, which calls these; see its docstring for the model.

The trainee's per-tick state lives in one float64 array ``state`` (slots below); a plan is a float64
array ``plan`` whose row 0 holds its base position [m] and the first and the past-the-last row of its
submovements, each row after it one submovement (t0 [s], duration [s], dx, dy, dz [m], world).

Legend: p_* positions [m], v_* [m/s], world frame for the plan, device frame for the intent; t is the
simulation time [s], plan_t the plan's own clock [s] (it waits while the clutch is pressed).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Slots of the state array. Constants of the trial:
A1, A2, TREMOR_GAIN = 0, 1, 2  # the tremor resonator x_n = a1 x_{n-1} + a2 x_{n-2} + gain w_n
DRIFT_DECAY = 3  # a of the smoothed Ornstein-Uhlenbeck drift
R_DW_SCALED = 4  # 9: R_device_world / motion scaling, row-major
DT, INV_DT = 13, 14  # the tick [s] and 1 / tick [1/s]
YIELD = 15  # guidance_yield * dt: the share of the handle's lead the set point takes per tick
CLUTCH_DURATION = 16  # [s]
# Set by the trainee's decisions:
DRIFT_GAIN = 17  # noise gain of the drift's source: of the fine or the gross drift amplitude
OFFSET_RATE = 18  # 3: d offset / dt of the visual servo, device [m/s]
CLUTCH_T0 = 21  # when the clutch was pressed [s]
CLUTCH_DELTA = 22  # 3: the re-centring displacement of the hand, device [m]
GRIP_FROM, GRIP_TO, GRIP_T0, GRIP_DURATION = 25, 26, 27, 28  # the grip's current minimum-jerk move [rad, s]
# Integrated each tick:
TREMOR = 29  # 6: x_{n-1} (3), x_{n-2} (3), device [m]
DRIFT = 35  # 3: the drift, device [m]
DRIFT_SOURCE = 38  # 3: its Ornstein-Uhlenbeck source, device [m]
OFFSET = 41  # 3: device position of the internal model's origin, device [m]
# Outputs of the tick:
P_PLAN = 44  # 3: planned TCP position, world [m]
V_PLAN = 47  # 3: planned TCP velocity, world [m/s]
INTENT = 50  # 3: the hand's intended handle position, device [m]
# Set by the trainee's decisions, too:
CLUTCHING = 53  # 1.0 while the clutch is pressed, else 0.0
# Then a block of unit normal draws, six a tick (tremor x y z, drift x y z), row after row:
NOISE_ROWS = 1024  # ticks a block lasts
NOISE = 54
STATE_SIZE = NOISE + 6 * NOISE_ROWS

# Row 0 of a plan array: the base position [m] in columns 0-2, then
FIRST, END = 3, 4  # the first active row, the row after the last active one


@njit(cache=True)
def min_jerk(tau: float) -> tuple[float, float]:
    """Minimum-jerk profile and its derivative at normalised time tau in [0, 1]."""
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


@njit(cache=True)
def evaluate_plan(plan: np.ndarray, t: float) -> tuple[float, float, float, float, float, float]:
    """Planned position [m] and velocity [m/s] at plan time t [s]; finished leading submovements fold into the base."""
    first, end = int(plan[0, FIRST]), int(plan[0, END])
    while first < end and t >= plan[first, 0] + plan[first, 1]:
        plan[0, 0] += plan[first, 2]
        plan[0, 1] += plan[first, 3]
        plan[0, 2] += plan[first, 4]
        first += 1
    plan[0, FIRST] = first
    x, y, z = plan[0, 0], plan[0, 1], plan[0, 2]
    vx = vy = vz = 0.0
    for i in range(first, end):
        t0, duration, dx, dy, dz = plan[i, 0], plan[i, 1], plan[i, 2], plan[i, 3], plan[i, 4]
        if t <= t0:
            continue
        if t >= t0 + duration:
            x, y, z = x + dx, y + dy, z + dz
            continue
        s, ds = min_jerk((t - t0) / duration)
        ds /= duration
        x, y, z = x + s * dx, y + s * dy, z + s * dz
        vx, vy, vz = vx + ds * dx, vy + ds * dy, vz + ds * dz
    return x, y, z, vx, vy, vz


@njit(cache=True)
def grip_intent(state: np.ndarray, t: float) -> tuple[float, float]:
    """The intended grip angle [rad] and its rate [rad/s] at time t [s]: a minimum-jerk move."""
    grip_from, grip_to, duration = state[GRIP_FROM], state[GRIP_TO], state[GRIP_DURATION]
    tau = (t - state[GRIP_T0]) / duration
    if tau <= 0.0:
        return grip_from, 0.0
    if tau >= 1.0:
        return grip_to, 0.0
    s, ds = min_jerk(tau)
    span = grip_to - grip_from
    return grip_from + s * span, ds * span / duration


@njit(cache=True)
def hand_intent(
    state: np.ndarray, plan: np.ndarray, T_device_handle: np.ndarray, row: int, t: float, plan_t: float
) -> tuple[tuple[float, float, float], tuple[float, float, float], float, float]:
    """One tick of the hand's intent: (p_intent, v_intent) device [m, m/s], grip angle and rate [rad, rad/s].

    Row `row` of the state's noise block holds this tick's draws; the state's tremor, drift, offset
    and plan outputs are updated in place, the plan's finished submovements folded.
    """
    n = NOISE + 6 * row
    w0, w1, w2, w3, w4, w5 = state[n], state[n + 1], state[n + 2], state[n + 3], state[n + 4], state[n + 5]
    clutching = state[CLUTCHING] != 0.0
    # Tremor: resonator per device axis.
    a1, a2, g = state[A1], state[A2], state[TREMOR_GAIN]
    p0, p1, p2, q0, q1, q2 = state[TREMOR], state[TREMOR + 1], state[TREMOR + 2], state[TREMOR + 3], state[TREMOR + 4], state[TREMOR + 5]
    t0, t1, t2 = a1 * p0 + a2 * q0 + g * w0, a1 * p1 + a2 * q1 + g * w1, a1 * p2 + a2 * q2 + g * w2
    state[TREMOR], state[TREMOR + 1], state[TREMOR + 2] = t0, t1, t2
    state[TREMOR + 3], state[TREMOR + 4], state[TREMOR + 5] = p0, p1, p2
    # Drift: smoothed Ornstein-Uhlenbeck per device axis.
    a = state[DRIFT_DECAY]
    c = 1.0 - a
    b = state[DRIFT_GAIN]
    u0, u1, u2 = state[DRIFT_SOURCE], state[DRIFT_SOURCE + 1], state[DRIFT_SOURCE + 2]
    d0, d1, d2 = a * state[DRIFT] + c * u0, a * state[DRIFT + 1] + c * u1, a * state[DRIFT + 2] + c * u2
    state[DRIFT], state[DRIFT + 1], state[DRIFT + 2] = d0, d1, d2
    state[DRIFT_SOURCE], state[DRIFT_SOURCE + 1], state[DRIFT_SOURCE + 2] = a * u0 + b * w3, a * u1 + b * w4, a * u2 + b * w5
    # Planned TCP motion through the internal model of the mapping.
    x, y, z, vx, vy, vz = evaluate_plan(plan, plan_t)
    state[P_PLAN], state[P_PLAN + 1], state[P_PLAN + 2] = x, y, z
    state[V_PLAN], state[V_PLAN + 1], state[V_PLAN + 2] = vx, vy, vz
    r = R_DW_SCALED
    r00, r01, r02, r10, r11, r12 = state[r], state[r + 1], state[r + 2], state[r + 3], state[r + 4], state[r + 5]
    r20, r21, r22 = state[r + 6], state[r + 7], state[r + 8]
    o0, o1, o2 = state[OFFSET], state[OFFSET + 1], state[OFFSET + 2]
    if not clutching:
        dt = state[DT]
        o0, o1, o2 = o0 + state[OFFSET_RATE] * dt, o1 + state[OFFSET_RATE + 1] * dt, o2 + state[OFFSET_RATE + 2] * dt
    b0 = r00 * x + r01 * y + r02 * z + o0
    b1 = r10 * x + r11 * y + r12 * z + o1
    b2 = r20 * x + r21 * y + r22 * z + o2
    if clutching:  # re-centring: the hand moves back to the workspace centre while the plan waits
        duration = state[CLUTCH_DURATION]
        sj, dsj = min_jerk(min(1.0, (t - state[CLUTCH_T0]) / duration))
        dsj /= duration
        e0, e1, e2 = state[CLUTCH_DELTA], state[CLUTCH_DELTA + 1], state[CLUTCH_DELTA + 2]
        b0, b1, b2 = b0 + sj * e0, b1 + sj * e1, b2 + sj * e2
        c0, c1, c2 = dsj * e0, dsj * e1, dsj * e2
    else:
        c0 = r00 * vx + r01 * vy + r02 * vz
        c1 = r10 * vx + r11 * vy + r12 * vz
        c2 = r20 * vx + r21 * vy + r22 * vz
    i0, i1, i2 = b0 + d0 + t0, b1 + d1 + t1, b2 + d2 + t2
    state[INTENT], state[INTENT + 1], state[INTENT + 2] = i0, i1, i2
    if not clutching:  # a steady push on the handle moves the hand's set point with it
        k = state[YIELD]
        o0, o1, o2 = o0 + k * (T_device_handle[0, 3] - i0), o1 + k * (T_device_handle[1, 3] - i1), o2 + k * (T_device_handle[2, 3] - i2)
        state[OFFSET], state[OFFSET + 1], state[OFFSET + 2] = o0, o1, o2
    inv_dt = state[INV_DT]
    v_intent = (c0 + (t0 - p0) * inv_dt, c1 + (t1 - p1) * inv_dt, c2 + (t2 - p2) * inv_dt)
    g_intent, g_rate = grip_intent(state, t)
    return (i0, i1, i2), v_intent, g_intent, g_rate


@njit(cache=True)
def plan_end(plan: np.ndarray) -> tuple[float, float, float]:
    """Where the plan ends when every submovement is done [m]."""
    x, y, z = plan[0, 0], plan[0, 1], plan[0, 2]
    for i in range(int(plan[0, FIRST]), int(plan[0, END])):
        x, y, z = x + plan[i, 2], y + plan[i, 3], z + plan[i, 4]
    return x, y, z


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
