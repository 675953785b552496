"""RDT benchmark: a 10 s Lissajous TCP trajectory around the ring start pose tracked at 1 kHz.

Amplitudes 30 x 25 x 15 mm, orientation varying by up to 20 degrees; reports the worst RCM, TCP
position and orientation errors after the first 50 ms, and the wall time of one IK tick.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import Scene, homogeneous, load_scene
from twinscope.twin.spatial import rotation_from_vector


@dataclass(frozen=True, kw_only=True)
class Lissajous:
    """A TCP trajectory: sines in position [m] and in the rotation vector [rad] about a centre pose."""

    amplitude: tuple[float, float, float] = (0.030, 0.025, 0.015)  # [m]
    frequency: tuple[float, float, float] = (0.3, 0.4, 0.5)  # [Hz]
    rotation_amplitude: float = math.radians(20.0)  # largest angle from the centre orientation [rad]
    rotation_frequency: tuple[float, float, float] = (0.2, 0.35, 0.25)  # [Hz]

    def poses(self, T_world_center: np.ndarray, times: np.ndarray) -> np.ndarray:
        """(N, 4, 4) TCP poses at the given times [s]."""
        phase = 2.0 * math.pi * times[:, None]
        offset = np.array(self.amplitude) * np.sin(phase * np.array(self.frequency))
        # Each rotation-vector component is bounded by amplitude / sqrt(3): the angle stays <= amplitude.
        rotvec = (self.rotation_amplitude / math.sqrt(3.0)) * np.sin(phase * np.array(self.rotation_frequency))
        R0 = T_world_center[:3, :3]
        out = np.empty((times.size, 4, 4))
        for k in range(times.size):
            out[k] = homogeneous(rotation_from_vector(rotvec[k]) @ R0, T_world_center[:3, 3] + offset[k])
        return out


def track(scene: Scene, trajectory: Lissajous, duration: float, settle: float = 0.05) -> dict[str, float]:
    """Track the trajectory centred on the ring (TCP at the scene's start height); errors after `settle` s."""
    robot = RobotTwin(scene)
    dt = robot.settings.dt
    T_center = scene.start.T_world_tcp.copy()
    T_center[2, 3] = scene.rings[0].center[2] + 0.02  # 20 mm above the ring: room for the -15 mm swing
    times = np.arange(1, round(duration / dt) + 1) * dt
    targets = trajectory.poses(T_center, np.concatenate([[0.0], times]))
    robot.reset(targets[0], scene.start.gripper_angle)
    gripper = scene.start.gripper_angle
    tick_ns = np.empty(times.size)
    rcm = np.empty(times.size)
    position = np.empty(times.size)
    orientation = np.empty(times.size)
    limited = 0
    clock = time.perf_counter_ns
    for k in range(times.size):
        target = targets[k + 1]
        start = clock()
        state = robot.step(target, gripper)
        tick_ns[k] = clock() - start
        rcm[k] = state.rcm_error
        position[k] = state.tcp_position_error
        orientation[k] = state.tcp_orientation_error
        limited += state.limited
    after = times > settle
    return {
        "rcm_error_max_mm": float(rcm[after].max() * 1e3),
        "tcp_error_max_mm": float(position[after].max() * 1e3),
        "orientation_error_max_deg": float(math.degrees(orientation[after].max())),
        "ik_tick_us_p50": float(np.percentile(tick_ns, 50) / 1e3),
        "ik_tick_us_p99": float(np.percentile(tick_ns, 99) / 1e3),
        "limited_ticks": int(limited),
        "ticks": int(times.size),
    }


def run(scene: str = "dlr") -> dict[str, float]:
    return track(load_scene(scene), Lissajous(), duration=10.0)
