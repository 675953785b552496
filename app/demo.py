"""Headless demo: the robot twin traces benchmark two's path above the pad through the trocar."""

from __future__ import annotations

import math

import numpy as np

from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import homogeneous, load_scene


def run_demo(seconds: float = 5.0, scene_name: str = "dlr") -> int:
    """Drive the TCP along the scene's path and back at 1 kHz, printing what the twin reports."""
    scene = load_scene(scene_name)
    robot = RobotTwin(scene)
    dt = robot.settings.dt
    R_start = scene.start.T_world_tcp[:3, :3]
    ticks = max(1, round(seconds / dt))
    print(f"twinscope demo: scene {scene.name!r}, {ticks} ticks of {dt * 1e3:.0f} ms")
    print(f"{'t [s]':>6} {'tcp x [m]':>10} {'tcp y [m]':>10} {'tcp z [m]':>10} {'rcm [um]':>9} {'track [um]':>10}")
    worst_rcm = worst_track = 0.0
    path = scene.drawn_path("the demo (there and back along it)")
    start = path.point(0.0)
    for k in range(1, ticks + 1):
        # There and back along the path, starting from the start pose with a smooth blend onto it.
        s = 0.5 - 0.5 * math.cos(2.0 * math.pi * k * dt / seconds)
        blend = min(1.0, k * dt / 0.5)
        target = (1.0 - blend) * scene.start.T_world_tcp[:3, 3] + blend * path.point(s)
        state = robot.step(homogeneous(R_start, np.asarray(target)), scene.start.gripper_angle)
        worst_rcm = max(worst_rcm, state.rcm_error)
        worst_track = max(worst_track, state.tcp_position_error)
        if k % max(1, ticks // 10) == 0 or k == ticks:
            p = state.T_world_tcp[:3, 3]
            print(
                f"{k * dt:6.2f} {p[0]:10.4f} {p[1]:10.4f} {p[2]:10.4f} {state.rcm_error * 1e6:9.3f} {state.tcp_position_error * 1e6:10.3f}"
            )
    print(f"path start {np.round(start, 4).tolist()}; worst RCM error {worst_rcm * 1e3:.4f} mm, worst TCP error {worst_track * 1e3:.4f} mm")
    return 0
