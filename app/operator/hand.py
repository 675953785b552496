"""The hand on the haptic device's handle: one impedance law for the scripted trainee and for a person.

A hand holds the handle as a spring and damper pulling it toward the hand's intent (device frame, at
the handle origin):

    f = K (p_intent - p_handle) + D (v_intent - v_handle)
    m = K_r log(R_intent R_handle^T) - D_r w_handle
    f_grip = K_g (g_intent - g_handle) + D_g (dg_intent/dt - dg_handle/dt)

:class:`~twinscope.app.operator.trainee.ScriptedTrainee` plans the intent itself; the browser station's
:class:`~twinscope.app.station.runner.BrowserHand` takes it from the person's gizmo. Both push through
:meth:`HandImpedance.push`, so a fixture force moves the handle the same way for either.

Legend: p_* positions [m], v_* velocities [m/s], R_* rotations, g_* grip angles [rad], device frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from twinscope.twin.spatial import log3, mul3_bt

if TYPE_CHECKING:
    from twinscope.app.operator.device import DeviceState
    from twinscope.app.operator.trainee import TraineeParameters

__all__ = ["HandImpedance", "hand_wrench"]


@njit(cache=True)
def hand_wrench(
    T_device_handle: np.ndarray,
    v_device_handle: np.ndarray,
    w_device_handle: np.ndarray,
    p_intent: np.ndarray | tuple[float, float, float],
    v_intent: np.ndarray | tuple[float, float, float],
    R_intent: np.ndarray,
    stiffness: float,
    damping: float,
    rotational_stiffness: float,
    rotational_damping: float,
    wrench: np.ndarray,
) -> None:
    """The hand's wrench [f; m] on the handle into wrench (6,) [N, N m] (the law above; parameters as :class:`HandImpedance`'s)."""
    T, v, w = T_device_handle, v_device_handle, w_device_handle
    px, py, pz = p_intent
    vx, vy, vz = v_intent
    wrench[0] = stiffness * (px - T[0, 3]) + damping * (vx - v[0])
    wrench[1] = stiffness * (py - T[1, 3]) + damping * (vy - v[1])
    wrench[2] = stiffness * (pz - T[2, 3]) + damping * (vz - v[2])
    R_turn = np.empty((3, 3))
    mul3_bt(R_intent, T, R_turn)  # R_intent R_handle^T
    rx, ry, rz = log3(R_turn)
    wrench[3] = rotational_stiffness * rx - rotational_damping * w[0]
    wrench[4] = rotational_stiffness * ry - rotational_damping * w[1]
    wrench[5] = rotational_stiffness * rz - rotational_damping * w[2]


@dataclass(frozen=True, kw_only=True, slots=True)
class HandImpedance:
    """The stiffness and damping of a hand holding the handle (a trainee preset's ``hand_*`` and ``grip_*``)."""

    stiffness: float  # [N/m]
    damping: float  # [N s/m]
    rotational_stiffness: float  # [N m/rad]
    rotational_damping: float  # [N m s/rad]
    grip_stiffness: float  # [N/rad]
    grip_damping: float  # [N s/rad]

    @classmethod
    def of(cls, params: TraineeParameters) -> HandImpedance:
        """The hand of a trainee preset."""
        return cls(
            stiffness=params.hand_stiffness,
            damping=params.hand_damping,
            rotational_stiffness=params.hand_rotational_stiffness,
            rotational_damping=params.hand_rotational_damping,
            grip_stiffness=params.grip_stiffness,
            grip_damping=params.grip_damping,
        )

    def push(
        self,
        p_intent: np.ndarray | tuple[float, float, float],
        v_intent: np.ndarray | tuple[float, float, float],
        R_intent: np.ndarray,
        g_intent: float,
        g_rate_intent: float,
        device_state: DeviceState,
    ) -> tuple[np.ndarray, float]:
        """The hand's wrench on the handle (6,) [N, N m] and its force on the grip [N, positive opening].

        p_intent [m] and v_intent [m/s]: (3,) arrays or 3-tuples of floats; R_intent a 3 x 3 rotation; device frame.
        """
        wrench = np.empty(6)
        hand_wrench(
            device_state.T_device_handle, device_state.v_device_handle, device_state.w_device_handle, p_intent, v_intent, R_intent,
            self.stiffness, self.damping, self.rotational_stiffness, self.rotational_damping, wrench,
        )  # fmt: skip
        grip_force = self.grip_stiffness * (g_intent - device_state.grip_angle)
        grip_force += self.grip_damping * (g_rate_intent - device_state.grip_velocity)
        return wrench, grip_force
