"""A virtual haptic device modelled on the Force Dimension sigma.7: a 6-DoF handle plus a grip.

The handle is a rigid body (effective mass, isotropic rotational inertia, viscous damping) moved by
the hand's wrench and, when assistance is on, by the rendered fixture wrench; the grip is a one-DoF
lever. The device's actuators saturate the rendered wrench at its force, torque and grip-force
limits (the hand is not limited). The workspace is bounded by stiff, damped, push-only walls: a
sphere for translation, a limit on each component of the rotation vector for rotation, and end stops
for the grip. One tick of ``dt`` is a semi-implicit (symplectic) Euler step: velocities first from
the forces at the current state, then positions from the new velocities. The walls are integrated
implicitly (backward Euler along their normal), so a wall never returns more energy than it took.
The tick's arithmetic is one compiled kernel, :func:`twinscope.app.operator.device_kernel.device_step`.
At construction the walls must be resolved in time (omega dt <= 0.5 with omega = sqrt(stiffness /
inertia): a bounce spans at least six ticks) and the explicit damping must stay far inside its
stability bound.

Frames: ``device`` is fixed to the device base, origin at the centre of the translational workspace,
x toward the operator, y to the operator's right, z up (Force Dimension's convention). ``handle`` is
the handle's frame; at rest it coincides with ``device``. ``T_device_handle`` is its 4x4 pose.
Wrenches are ``[f; m]`` in device axes, the moment about the handle origin [N, N m]. The grip angle is
0 when the grip is fully closed [rad]; grip forces are at the finger pads, positive opening [N].

Parameters come from the device's description file (:func:`twinscope.twin.device.load_device`, re-exported
here): every number in the file, checked when it loads.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from twinscope.app.operator.device_kernel import DEVICE, STATE, device_step
from twinscope.twin.device import DeviceParameters, GripParameters, RotationParameters, TranslationParameters, device_names, load_device
from twinscope.twin.errors import InvalidCommandError, ParameterError
from twinscope.twin.spatial import log3

# A wall contact resolved over several ticks (omega dt), and explicit damping far inside the
# stability bound of 2 (damping / inertia dt; margin for the hand's damping added on top).
_MAX_OMEGA_DT = 0.5
_MAX_DAMPING_DT = 0.5
_ZERO_WRENCH = np.zeros(6)  # the rendered wrench of every tick without assistance (shared: read-only)
_ZERO_WRENCH.flags.writeable = False


class DeviceState(NamedTuple):
    """The device after a tick (copies; device frame)."""

    T_device_handle: np.ndarray  # 4x4 handle pose
    v_device_handle: np.ndarray  # (3,) linear velocity of the handle origin [m/s]
    w_device_handle: np.ndarray  # (3,) angular velocity, device axes [rad/s]
    grip_angle: float  # [rad], 0 closed
    grip_velocity: float  # [rad/s]
    rendered_wrench: np.ndarray  # (6,) rendered [f; m] actually applied, after the actuator limits [N, N m]
    rendered_grip_force: float  # rendered grip force actually applied [N], positive opening
    at_workspace_limit: bool  # a translation or rotation wall pushed on the handle this tick


class VirtualDevice:
    """The simulated device; :meth:`step` advances it by one tick of dt [s]."""

    def __init__(self, params: DeviceParameters, dt: float = 0.001) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ParameterError(f"device dt [s] must be a positive finite number, got {dt!r}")
        self.params = params
        self.dt = dt
        tr, rot, grip = params.translation, params.rotation, params.grip
        checks = (
            ("translation wall", tr.mass, tr.wall_stiffness, tr.damping + tr.wall_damping),
            ("rotation wall", rot.inertia, rot.wall_stiffness, rot.damping + rot.wall_damping),
            ("grip end stop", grip.inertia, grip.wall_stiffness, grip.damping + grip.wall_damping),
        )
        for what, inertia, stiffness, damping in checks:
            omega_dt, damping_dt = math.sqrt(stiffness / inertia) * dt, damping / inertia * dt
            if omega_dt > _MAX_OMEGA_DT or damping_dt > _MAX_DAMPING_DT:
                raise ParameterError(
                    f"device {params.name!r}: the {what} is too stiff or too damped for dt = {dt:g} s "
                    f"(omega dt = {omega_dt:.3g}, damping dt / inertia = {damping_dt:.3g}; both must be <= 0.5 "
                    "so that a contact spans several ticks)"
                )
        self._device = np.zeros(1, DEVICE)  # parameters and state: see device_kernel
        record = self._device[0]
        record["dt"] = dt
        for name, section in (("translation", tr), ("rotation", rot), ("grip", grip)):
            for field in DEVICE[name].names or ():
                if field != "free_trace":  # every other field is the parameter of its name
                    record[name][field] = getattr(section, field)
        # Below this rotation angle (trace of R above 1 + 2 cos(angle)) no rotation wall can be touched
        # within a tick (the margin covers turning up to 100 rad/s).
        record["rotation"]["free_trace"] = 1.0 + 2.0 * math.cos(max(0.0, min(rot.limits) - 100.0 * dt))
        state = self._device["state"]
        self._T = state["T_device_handle"][0]
        self._v = state["v_device_handle"][0]
        self._w = state["w_device_handle"][0]
        self._rendered = state["rendered_wrench"][0]
        self._no_render = np.zeros(6)  # the rendered-wrench input while assistance is off (never written)
        self.reset()

    def reset(self) -> DeviceState:
        """Handle at the workspace centre, at rest, axes along the device's; grip at its rest angle."""
        state = self._device["state"]
        state[0] = np.zeros((), STATE)
        self._T[:] = np.eye(4)
        state["grip_angle"] = self.params.grip.rest_angle
        return self.state

    @property
    def state(self) -> DeviceState:
        s = self._device["state"][0]
        return DeviceState(
            T_device_handle=self._T.copy(),
            v_device_handle=self._v.copy(),
            w_device_handle=self._w.copy(),
            grip_angle=float(s["grip_angle"]),
            grip_velocity=float(s["grip_velocity"]),
            rendered_wrench=self._rendered.copy(),
            rendered_grip_force=float(s["rendered_grip_force"]),
            at_workspace_limit=bool(s["at_workspace_limit"]),
        )

    def kinetic_and_wall_energy(self) -> float:
        """Kinetic energy plus the energy stored in the workspace walls [J] (for passivity checks)."""
        tr, rot, grip = self.params.translation, self.params.rotation, self.params.grip
        s = self._device["state"][0]
        v, w, g_rate = self._v, self._w, float(s["grip_velocity"])
        energy = 0.5 * tr.mass * float(v @ v) + 0.5 * rot.inertia * float(w @ w) + 0.5 * grip.inertia * g_rate**2
        depth = float(np.linalg.norm(self._T[:3, 3])) - tr.workspace_radius
        if depth > 0.0:
            energy += 0.5 * tr.wall_stiffness * depth**2
        for angle, limit in zip(log3(self._T), rot.limits, strict=True):
            excess = abs(angle) - limit
            if excess > 0.0:
                energy += 0.5 * rot.wall_stiffness * excess**2
        g = float(s["grip_angle"])
        for excess in (grip.angle_min - g, g - grip.angle_max):
            if excess > 0.0:
                energy += 0.5 * grip.wall_stiffness * excess**2
        return energy

    def step(
        self,
        hand_wrench: np.ndarray,
        hand_grip_force: float,
        rendered_wrench: np.ndarray | None = None,
        rendered_grip_force: float = 0.0,
    ) -> DeviceState:
        """Advance one tick under the hand's wrench [N, N m] and grip force [N], plus the rendered ones.

        Pass `rendered_wrench` (device axes, [f; m]) only when assistance is on; it is limited to the
        device's force and torque limits keeping its direction, the grip force to its limit.
        """
        if hand_wrench.shape != (6,):
            raise InvalidCommandError(f"the hand wrench must have 6 entries [f; m], got {hand_wrench.size}")
        if rendered_wrench is None:
            at_limit, grip, grip_rate, grip_render = device_step(
                self._device, hand_wrench, hand_grip_force, self._no_render, rendered_grip_force
            )
            rendered = _ZERO_WRENCH
        else:
            if rendered_wrench.shape != (6,):
                raise InvalidCommandError(f"the rendered wrench must have 6 entries [f; m], got {rendered_wrench.size}")
            at_limit, grip, grip_rate, grip_render = device_step(
                self._device, hand_wrench, hand_grip_force, rendered_wrench, rendered_grip_force
            )
            rendered = self._rendered.copy()
        return DeviceState(self._T.copy(), self._v.copy(), self._w.copy(), grip, grip_rate, rendered, grip_render, at_limit)


__all__ = [
    "DeviceParameters",
    "DeviceState",
    "GripParameters",
    "RotationParameters",
    "TranslationParameters",
    "VirtualDevice",
    "device_names",
    "load_device",
]
