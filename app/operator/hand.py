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

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from twinscope.app.operator.device_kernel import hand_wrench

if TYPE_CHECKING:
    from twinscope.app.operator.device import DeviceState
    from twinscope.app.operator.trainee import TraineeParameters

__all__ = ["HandImpedance"]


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
        p_intent: Sequence[float],
        v_intent: Sequence[float],
        R_intent: np.ndarray,
        g_intent: float,
        g_rate_intent: float,
        device_state: DeviceState,
    ) -> tuple[np.ndarray, float]:
        """The hand's wrench on the handle (6,) [N, N m] and its force on the grip [N, positive opening].

        p_intent and v_intent are 3 numbers each, device frame (it runs every tick: one compiled kernel).
        """
        i0, i1, i2 = p_intent
        c0, c1, c2 = v_intent
        wrench = np.empty(6)
        hand_wrench(
            device_state.T_device_handle, device_state.v_device_handle, device_state.w_device_handle, R_intent,
            i0, i1, i2, c0, c1, c2,
            self.stiffness, self.damping, self.rotational_stiffness, self.rotational_damping, wrench,
        )  # fmt: skip
        grip_force = self.grip_stiffness * (g_intent - device_state.grip_angle)
        grip_force += self.grip_damping * (g_rate_intent - device_state.grip_velocity)
        return wrench, grip_force
