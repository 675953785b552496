"""Which real or remote device a live trial or the station opens (``--device network|sigma7``), and opening it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

from twinscope.app.devices.interface import OperatorDevice
from twinscope.app.devices.network import DEFAULT_PORT, NetworkDevice
from twinscope.twin.device import DeviceParameters

LiveBackend = Literal["network", "sigma7"]


@dataclass(frozen=True)
class DeviceChoice:
    """A device a hand holds: the network device (where to listen, the token) or a Force Dimension device (which one)."""

    backend: LiveBackend = "network"
    host: str = "127.0.0.1"  # network: the address to listen on
    port: int = DEFAULT_PORT
    token: str | None = None  # network: required in every datagram (None: none)
    serial: int | None = None  # sigma7: the device with this serial number (None: the first)

    def open(
        self, params: DeviceParameters, *, connect_timeout_s: float = 30.0, stop: Callable[[], bool] = lambda: False
    ) -> OperatorDevice:
        """Open it: bind the network device's socket, or open the Force Dimension device (a DeviceError line if it cannot)."""
        if self.backend == "network":
            return NetworkDevice(self.host, self.port, token=self.token, connect_timeout_s=connect_timeout_s, stop=stop)
        from twinscope.app.devices.sigma7 import Sigma7Device

        return Sigma7Device(params, serial=self.serial)

    def describe(self, device: OperatorDevice) -> str:
        """Where the opened device is, for the command's first line."""
        if isinstance(device, NetworkDevice):
            host, port = device.address
            return f"the network device on UDP {host}:{port}"
        from twinscope.app.devices.sigma7 import Sigma7Device

        assert isinstance(device, Sigma7Device)
        return f"the Force Dimension {device.name} (device {device.device_id})"
