"""The operator-device interface: one protocol for every backend that holds the handle.

A trial (:class:`~twinscope.app.trials.trial.TrialLoop`) talks to its device the same way whatever
holds the handle. Each tick it :meth:`OperatorDevice.read` s the handle (pose, grip, buttons, how old
the input is), runs teleoperation, the twins, SCOPE and the fixtures, then :meth:`OperatorDevice.render` s
the wrench the safety guard (:mod:`twinscope.app.devices.guard`) lets through and
:meth:`OperatorDevice.observe` s the scene (a scripted trainee looks at it; a real device does not).

Backends (:data:`BACKENDS`): ``scripted`` (the scripted trainee's hand on the virtual device),
``browser`` (the browser's gizmo as the hand on the virtual device), ``network`` (a device process
speaking the UDP protocol of :mod:`twinscope.app.devices.network`), ``sigma7`` (a Force Dimension device
through its SDK, :mod:`twinscope.app.devices.sigma7`).

Frames: ``device`` is the device's base frame (x toward the operator, y to the right, z up);
``handle`` its handle. Wrenches ``[f; m]`` in device axes [N, N m]; grip force at the finger pads [N].
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple, Protocol

import numpy as np

from twinscope.app.operator.device import DeviceState
from twinscope.app.operator.trainee import Observation

Backend = Literal["scripted", "browser", "network", "sigma7"]
BACKENDS: tuple[Backend, ...] = ("scripted", "browser", "network", "sigma7")
StationState = Literal["idle", "running", "faded", "estop", "aborted"]  # what a reply tells the device


class DeviceInput(NamedTuple):
    """The handle as read at the start of a tick (device frame)."""

    state: DeviceState  # pose, velocities, grip; rendered_* as the device last applied them
    clutch: bool  # the clutch (a button or pedal) is pressed
    estop: bool  # the device's e-stop button is pressed
    input_age_s: float  # how old the newest input from the device is [s] (0: a simulated device, always fresh)
    hand_wrench: np.ndarray  # (6,) the hand's wrench on the handle when the backend knows it (simulated), else zeros


class OperatorDevice(Protocol):
    """Who holds the handle, and the device it is held on."""

    backend: Backend
    synthetic: bool  # the motion comes from a model of a person (the scripted trainee), not from a person
    haptic: bool  # the rendered force reaches a hand on a device (network, sigma7): a loop stall aborts the trial

    def start(self, observation: Observation) -> DeviceInput:
        """The handle at the trial's start (the teleoperation anchors to it)."""
        ...

    def read(self) -> DeviceInput:
        """The handle now (at the start of a tick)."""
        ...

    def render(self, wrench_device: np.ndarray, grip_force: float, state: StationState) -> None:
        """Apply this wrench and grip force (already through the safety guard) until the next render."""
        ...

    def observe(self, observation: Observation) -> None:
        """The scene after the tick (what a person would see on the screen)."""
        ...

    def idle(self) -> None:
        """Between trials: read, and render no force with the station ``idle`` (a device kept waiting)."""
        ...

    def counters(self) -> dict[str, Any]:
        """What the backend counted since it opened (the network link's datagrams, failed reads; simulated: nothing)."""
        ...

    def close(self) -> None:
        """Release the device: force off."""
        ...
