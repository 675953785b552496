"""`twinscope learn-path`: a path fixture learned from demonstrations, written as a learned path file.

Reads the demonstrations of every SOURCE (:func:`~twinscope.app.analysis.demonstrations.read_demonstrations`),
learns the path (:func:`~twinscope.fixtures.learning.learn_path`) with the stiffness rule's k_max
defaulting to the stiffness of the scene's shipped path fixture, writes the file and says how far
the learned mean path lies from the scene's (:func:`distance_to_scene_path`).

The scene's path the learned one is measured against is its drawn ``[path]``: the curve the scene
fitted to a person's TCP (dlr: a sine fitted to one logged trial) and the one scripted trainees follow.
The comparison window, for any scene: along the world axis on which that curve extends furthest (x for
``dlr``), its span less :data:`WINDOW_END_MARGIN` at each end (``dlr``: x 0.3278-0.3888 m). Over it, the
curve is sampled densely and each sample's distance to the learned path (a natural cubic spline
through its waypoints) taken in x, y (``rms_to_scene_path_mm``; ``rms_to_scene_path_3d_mm`` in 3-D).
The same against the path fixture's curve (``[path_fixture]``, where the fixture pulls the TCP) is
``rms_to_fixture_path_mm``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from twinscope.app.analysis.demonstrations import DemonstrationSet, path_states, read_demonstrations
from twinscope.fixtures.learned import LearnedPath, StiffnessRule
from twinscope.fixtures.learning import MIN_DEMONSTRATIONS, LearningError, LearningSettings, learn_path
from twinscope.fixtures.paths import Curve, SplineCurve
from twinscope.scope.parametrize import fixture_curve
from twinscope.scope.sct import load_benchmarks
from twinscope.twin.errors import TwinscopeError
from twinscope.twin.scene import Scene, load_scene

__all__ = ["WINDOW_END_MARGIN", "distance_to_scene_path", "run_command", "shipped_stiffness"]

WINDOW_END_MARGIN = 0.001  # [m] left out at each end of the scene curve's span (the ends of the demonstrations turn)


def shipped_stiffness(scene: Scene) -> float:
    """The stiffness [N/m] of the path fixture in the scene's SCT set (the first benchmark with one)."""
    for benchmark in load_benchmarks(scene.info.sct).values():
        if path_states(benchmark):
            for sct in benchmark.sequence:
                for spec in sct.fixtures.values():
                    if spec.kind == "path" and "stiffness" in spec.parameters:
                        return float(spec.parameters["stiffness"])
    raise TwinscopeError(f"scene {scene.info.name}: its SCT set has no path fixture with a stiffness; give --k-max")


def _dense(curve: Curve, samples: int = 20001) -> np.ndarray:
    return curve.points(np.linspace(0.0, 1.0, samples))


def distance_to_scene_path(learned: LearnedPath, scene: Scene) -> dict[str, Any]:
    """rms distances [mm] between the learned mean path and the scene's drawn path (and its path fixture's curve) over the window.

    ``rms_to_scene_path_mm``: each point of the scene's drawn path in the window to the closest point of
    the learned path, in x, y (the lift at the start and the approach to the pin at the end, which the
    demonstrations hold and the scene's path does not, do not count); ``rms_learned_to_scene_path_mm``:
    the other way, each point of the learned path in the window to the scene's path (they do).
    """
    drawn = scene.drawn_path("comparing a learned path with the scene's")
    target = drawn.point(np.linspace(0.0, 1.0, 20001))
    axis = int(np.argmax(np.ptp(target, axis=0)))
    low, high = float(target[:, axis].min()) + WINDOW_END_MARGIN, float(target[:, axis].max()) - WINDOW_END_MARGIN
    ours = _dense(SplineCurve(waypoints=learned.points), 20001)

    def within(points: np.ndarray) -> np.ndarray:
        return points[(points[:, axis] >= low) & (points[:, axis] <= high)]

    def rms(a: np.ndarray, b: np.ndarray, dims: slice) -> float:
        """Each point of a (in the window) to the closest of b."""
        inside = within(a)
        if len(inside) < 2:
            raise LearningError(f"the learned path does not reach the comparison window ({'xyz'[axis]} {low:.4f}-{high:.4f} m)")
        return float(np.sqrt(np.mean(cKDTree(b[:, dims]).query(inside[:, dims])[0] ** 2)) * 1e3)

    xy, xyz = slice(0, 2), slice(0, 3)
    return {
        "rms_to_scene_path_mm": rms(target, ours, xy),
        "rms_to_scene_path_3d_mm": rms(target, ours, xyz),
        "rms_learned_to_scene_path_mm": rms(ours, target, xy),
        "rms_to_fixture_path_mm": rms(_dense(fixture_curve(scene)), ours, xy),
        "window": {"axis": "xyz"[axis], "from_m": low, "to_m": high},
    }


def _too_few(found: DemonstrationSet) -> LearningError:
    different = [s for s in found.skipped if "no follow_path segment" in s.reason]
    shown = ", ".join(found.sources)
    if not found.demonstrations and found.skipped and len(different) == len(found.skipped):
        return LearningError(
            f"{shown}: none of its {len(different)} trial(s) has a follow_path segment (a different task, e.g. benchmark one); "
            "learn-path needs demonstrations of a benchmark whose follow_path SCT has a path fixture (dlr: benchmark 2)"
        )
    reasons = sorted({s.reason for s in found.skipped})
    why = f"; skipped {len(found.skipped)}: " + "; ".join(reasons[:4]) if found.skipped else ""
    return LearningError(
        f"{shown}: {len(found.demonstrations)} follow_path demonstration(s), learning a path needs at least {MIN_DEMONSTRATIONS}{why}"
    )


def run_command(args: argparse.Namespace) -> int:
    """`twinscope learn-path SOURCE... --out FILE [--json]`."""
    scene = load_scene(args.scene)
    found = read_demonstrations([Path(s) for s in args.sources], args.scene, session=args.session, trainee=args.trainee)
    if len(found.demonstrations) < MIN_DEMONSTRATIONS:
        raise _too_few(found)
    rule = StiffnessRule(
        k_max=shipped_stiffness(scene) if args.k_max is None else args.k_max,
        k_min=args.k_min,
        spread_floor=args.spread_floor,
    )
    demos = found.demonstrations
    learned, model = learn_path(
        [d.positions for d in demos],
        scene=args.scene,
        sources=[d.source for d in demos],
        synthetic=any(d.synthetic for d in demos),
        rule=rule,
        settings=LearningSettings(waypoints=args.waypoints, seed=args.seed),
    )
    out = Path(args.out)
    distances = distance_to_scene_path(learned, scene)
    command = " ".join(
        ["twinscope learn-path", *args.sources, f"--scene {args.scene}", f"--out {out.name}", f"--k-max {rule.k_max:g}",
         f"--k-min {rule.k_min:g}", f"--spread-floor {rule.spread_floor:g}", f"--waypoints {args.waypoints}", f"--seed {args.seed}"]
    )  # fmt: skip
    learned.write(
        out,
        note=f"Made by: {command}\n{len(demos)} demonstrations, {len(found.skipped)} trials skipped; the mean path lies "
        f"{distances['rms_to_scene_path_mm']:.2f} mm rms (x, y) from the scene's drawn path over "
        f"{distances['window']['axis']} {distances['window']['from_m']:.4f}-{distances['window']['to_m']:.4f} m.",
    )
    result = {
        "demonstrations": len(demos),
        "sources": list(found.sources),
        "skipped": [{"source": s.source, "reason": s.reason} for s in found.skipped],
        "synthetic": learned.synthetic,
        "method": learned.method,
        "components": model.components,
        **distances,
        "spread_mm": {"min": min(learned.spread) * 1e3, "max": max(learned.spread) * 1e3},
        "stiffness_N_per_m": {"min": min(learned.stiffness), "max": max(learned.stiffness)},
        "rule": {"k_max": rule.k_max, "k_min": rule.k_min, "spread_floor_m": rule.spread_floor},
        "waypoints": len(learned.points),
        "per_demonstration": [
            {"source": d.source, "samples": len(d.t), "synthetic": d.synthetic, "offset_mm": [v * 1e3 for v in d.offset_xy]} for d in demos
        ],
        "out": str(out),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"learned from {len(demos)} demonstration(s) ({len(found.skipped)} skipped): {len(learned.points)} waypoints, "
            f"{result['rms_to_scene_path_mm']:.2f} mm rms from the scene's path, spread {result['spread_mm']['min']:.2f}-"
            f"{result['spread_mm']['max']:.2f} mm, stiffness {min(learned.stiffness):.0f}-{max(learned.stiffness):.0f} N/m; wrote {out}",
            file=sys.stdout,
        )
        for s in found.skipped:
            print(f"  skipped {s.source}: {s.reason}", file=sys.stderr)
    return 0
