"""A hand on the virtual device: the ``scripted`` and ``browser`` backends.

The hand (:class:`Hand`: the scripted trainee, or the browser's gizmo through
:class:`~twinscope.app.station.runner.BrowserHand`) pushes on the virtual device's handle
(:class:`~twinscope.app.operator.device.VirtualDevice`); the rendered wrench pushes on it too. One
:meth:`SimulatedDevice.read` is one tick of the device under the hand's last action and the last
rendered wrench; :meth:`SimulatedDevice.observe` lets the hand look and decide its next action.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from twinscope.app.devices.interface import Backend, DeviceInput, StationState
from twinscope.app.operator.device import DeviceState, VirtualDevice
from twinscope.app.operator.trainee import Observation, OperatorAction


class Hand(Protocol):
    """What pushes on the virtual handle: the scripted trainee, or a person's gizmo in the browser."""

    def reset(self, observation: Observation, device_state: DeviceState) -> OperatorAction: ...

    def step(self, observation: Observation, device_state: DeviceState) -> OperatorAction: ...


class SimulatedDevice:
    """A :class:`Hand` on a :class:`VirtualDevice` (an :class:`~twinscope.app.devices.interface.OperatorDevice`)."""

    def __init__(self, backend: Backend, hand: Hand, virtual: VirtualDevice, *, synthetic: bool) -> None:
        self.backend: Backend = backend
        self.synthetic = synthetic
        self.haptic = False  # the virtual handle: the force is seen on the screen, not felt
        self.hand = hand
        self.virtual = virtual
        self._wrench = np.zeros(6)  # the rendered wrench the next tick applies [N, N m], device axes
        self._grip_force = 0.0  # [N]
        self._state = virtual.state
        self.action = OperatorAction(np.zeros(6), 0.0, False)  # what the hand does on the next tick

    def start(self, observation: Observation) -> DeviceInput:
        self._state = self.virtual.reset()
        self._wrench[:] = 0.0
        self._grip_force = 0.0
        self.action = self.hand.reset(observation, self._state)
        return DeviceInput(self._state, False, False, 0.0, self.action.hand_wrench)

    def read(self) -> DeviceInput:
        action = self.action
        self._state = self.virtual.step(action.hand_wrench, action.hand_grip_force, self._wrench, self._grip_force)
        return DeviceInput(self._state, action.clutch_pressed, False, 0.0, action.hand_wrench)

    def render(self, wrench_device: np.ndarray, grip_force: float, state: StationState) -> None:
        self._wrench[:] = wrench_device
        self._grip_force = grip_force

    def observe(self, observation: Observation) -> None:
        self.action = self.hand.step(observation, self._state)

    def idle(self) -> None:
        self.render(self._wrench * 0.0, 0.0, "idle")

    def counters(self) -> dict[str, Any]:
        return {}

    def close(self) -> None:
        self._wrench[:] = 0.0
        self._grip_force = 0.0
