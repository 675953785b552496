"""Where to put the arm: the base pose, trocar and rest posture that reach the whole task volume with margin.

Searches the robot's base (`[robot] base_position`, `base_rpy`: upright on the rail beside the
table, yaw free), the trocar (`[trocar] position`; its axis points at the task volume's centre) and
the rest posture (`[robot.seed_joint_positions]`: the posture the start pose's inverse kinematics
finds, which the IK's null space pulls toward in a trial) for the largest smallest joint-limit
margin, then manipulability, over the task volume of `twinscope bench workspace`
(app/bench/workspace.toml). Each candidate is scored on a coarse grid of that volume (the box's 8
corners; straight down and 40 degrees in 8 directions; 4 rolls over a half turn) tracked with the IK at a 10 ms tick
(the same law as the 1 kHz twin with ten times fewer ticks); random candidates first, then a
shrinking local search around the best. Prints the scene keys to copy into assets/scenes/dlr.toml;
check the result with `twinscope bench workspace` and `twinscope bench rdt`. The search and its
result are described in docs/calibration.md#arm-reach.

Run: python examples/02_arm_placement.py [--samples 0] [--refine 120] [--seed 0] [--fixed-trocar]
(the shipped scene: --samples 30 --refine 150 --seed 1, from the scene before it)
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from twinscope.app.bench.workspace import task_volume
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.rdt import IkSettings, RobotTwin
from twinscope.twin.scene import Scene, load_scene
from twinscope.twin.workspace import ReachSettings, TaskVolume, reach, task_poses

# Where candidates are drawn: the base upright beside the table's -y edge (the left rail), the
# trocar above the task volume's centre, high enough for the wrist (see docs/calibration.md#arm-reach).
BASE_LOW = np.array([0.0, -1.0, -0.10, 0.3])  # x, y, z [m], yaw [rad]
BASE_HIGH = np.array([0.7, -0.75, 0.50, 2.8])
TROCAR_OFFSET = 0.03  # [m] largest horizontal offset of the trocar from the volume's centre
TROCAR_Z = (0.36, 0.44)  # [m] world
SEARCH_TICK = 0.01  # [s] the IK's tick while searching


@dataclass(frozen=True)
class Candidate:
    base: np.ndarray  # x, y, z [m], yaw [rad]
    trocar: np.ndarray  # position [m], world
    seed: np.ndarray  # motion joints [rad], RobotTwin.motion_joint_names order


def scene_of(template: Scene, candidate: Candidate, centre: np.ndarray, fixed_trocar: bool) -> Scene:
    axis = np.array(template.trocar.axis) if fixed_trocar else centre - candidate.trocar
    robot = replace(
        template.robot,
        base_position=tuple(candidate.base[:3].tolist()),
        base_rpy=(0.0, 0.0, float(candidate.base[3])),
        seed_joint_positions=dict(zip(_JOINTS, candidate.seed.tolist(), strict=True)),
    )
    trocar = replace(template.trocar, position=tuple(candidate.trocar.tolist()), axis=tuple((axis / np.linalg.norm(axis)).tolist()))
    return replace(template, robot=robot, trocar=trocar)


def score(scene: Scene, poses: np.ndarray, settings: ReachSettings) -> tuple[float, float, float, Scene]:
    """(score, smallest margin [rad], smallest manipulability, the scene with its rest posture as the seed); -inf where the start fails."""
    try:
        robot = RobotTwin(scene, IkSettings(dt=SEARCH_TICK))
    except TwinscopeError:
        return -math.inf, 0.0, 0.0, scene
    rest = robot.q[[robot.joint_names.index(n) for n in robot.motion_joint_names]]
    scene = replace(scene, robot=replace(scene.robot, seed_joint_positions=dict(zip(_JOINTS, rest.tolist(), strict=True))))
    results = reach(scene, poses, replace(settings, min_joint_margin=0.0), IkSettings(dt=SEARCH_TICK))
    # Per pose its margin, less 0.5 where the IK did not follow; the smallest counts, and the mean of
    # those below 0.2 rad ranks candidates that still miss poses.
    margins = np.array([r.min_joint_margin - (0.0 if r.reachable else 0.5) for r in results])
    manipulability = min(r.manipulability for r in results)
    value = (
        margins.min()
        + np.minimum(margins, 0.2).mean()
        + 0.02 * math.log10(max(manipulability, 1e-12) / IkSettings().manipulability_threshold)
    )
    return float(value), float(margins.min()), manipulability, scene


def search(
    template: Scene, volume: TaskVolume, samples: int, refine: int, rng: np.random.Generator, fixed_trocar: bool
) -> tuple[float, Candidate, Scene]:
    coarse = replace(volume, position_steps=2, tilt_steps=1, tilt_directions=8, rolls=4)
    from twinscope.app.bench.workspace import _heading

    poses = task_poses(coarse, _heading(template))
    settings = ReachSettings()
    centre = 0.5 * (np.array(volume.low) + np.array(volume.high))
    lower, upper = RobotTwin(template).motion_joint_limits

    # The trocar stays in its box while refining too: higher, it would sit near the drive unit, the
    # shaft almost all in, and the arm would hardly move.
    trocar_low = np.array([centre[0] - TROCAR_OFFSET, centre[1] - TROCAR_OFFSET, TROCAR_Z[0]])
    trocar_high = np.array([centre[0] + TROCAR_OFFSET, centre[1] + TROCAR_OFFSET, TROCAR_Z[1]])

    def draw() -> Candidate:
        base = rng.uniform(BASE_LOW, BASE_HIGH)
        offset = rng.uniform(-TROCAR_OFFSET, TROCAR_OFFSET, 2)
        trocar = np.array([centre[0] + offset[0], centre[1] + offset[1], rng.uniform(*TROCAR_Z)])
        if fixed_trocar:
            trocar = np.array(template.trocar.position)
        seed = rng.uniform(0.8 * lower, 0.8 * upper)
        return Candidate(base, trocar, seed)

    # The first candidate: the template's base and rest posture, the trocar over the volume's centre
    # (or the template's, with fixed_trocar).
    first = Candidate(
        np.array([*template.robot.base_position, template.robot.base_rpy[2]]),
        np.array(template.trocar.position) if fixed_trocar else np.array([centre[0], centre[1], 0.5 * sum(TROCAR_Z)]),
        np.array([template.robot.seed_joint_positions.get(n, 0.0) for n in _JOINTS]),
    )
    value, margin, manipulability, scene = score(scene_of(template, first, centre, fixed_trocar), poses, settings)
    print(f"template: score {value:.3f} margin {margin:.3f} rad manipulability {manipulability:.2e}", flush=True)
    best = (value, replace(first, seed=np.array([scene.robot.seed_joint_positions[n] for n in _JOINTS])), scene)
    for k in range(samples):
        candidate = draw()
        value, margin, manipulability, scene = score(scene_of(template, candidate, centre, fixed_trocar), poses, settings)
        print(f"sample {k}: score {value:.3f} margin {margin:.3f} rad manipulability {manipulability:.2e}", flush=True)
        if value > best[0]:
            best = (value, replace(candidate, seed=np.array([scene.robot.seed_joint_positions[n] for n in _JOINTS])), scene)
    step = np.array([0.05, 0.05, 0.04, 0.2]), 0.01, 0.3
    for k in range(refine):
        _, parent, _ = best
        candidate = Candidate(
            np.clip(parent.base + rng.normal(0.0, 1.0, 4) * step[0], BASE_LOW, BASE_HIGH),
            parent.trocar
            if fixed_trocar
            else np.clip(parent.trocar + rng.normal(0.0, step[1], 3) * np.array([1.0, 1.0, 2.0]), trocar_low, trocar_high),
            np.clip(parent.seed + rng.normal(0.0, step[2], parent.seed.size), 0.8 * lower, 0.8 * upper),
        )
        value, margin, manipulability, scene = score(scene_of(template, candidate, centre, fixed_trocar), poses, settings)
        accepted = value > best[0]
        if accepted:
            rest = np.array([scene.robot.seed_joint_positions[n] for n in _JOINTS])
            best = (value, replace(candidate, seed=rest), scene)
        else:
            step = step[0] * 0.98, step[1] * 0.98, step[2] * 0.98
        print(
            f"refine {k}: score {value:.3f} margin {margin:.3f} manipulability {manipulability:.2e}{' *' if accepted else ''}", flush=True
        )
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=0, help="random candidates")
    parser.add_argument("--refine", type=int, default=120, help="local-search steps around the best")
    parser.add_argument("--seed", type=int, default=0, help="of the random generator")
    parser.add_argument("--fixed-trocar", action="store_true", help="keep the scene's trocar; search the base and rest posture only")
    args = parser.parse_args()
    template = load_scene("dlr")
    value, candidate, scene = search(
        template, task_volume(), args.samples, args.refine, np.random.default_rng(args.seed), args.fixed_trocar
    )
    print(f"\nbest score {value:.4f}\n\n[robot]")
    print(f"base_position = {np.round(candidate.base[:3], 4).tolist()}")
    print(f"base_rpy = [0.0, 0.0, {candidate.base[3]:.4f}]")
    print("[robot.seed_joint_positions]")
    for name, value in scene.robot.seed_joint_positions.items():
        print(f"{name} = {value:.4f}")
    print("[trocar]")
    print(f"position = {np.round(scene.trocar.position, 4).tolist()}")
    print(f"axis = {np.round(scene.trocar.axis, 4).tolist()}")


_JOINTS = ("a1", "a2", "a3", "a4", "a5", "a6", "a7", "wrist_pitch", "wrist_yaw")

if __name__ == "__main__":
    main()
