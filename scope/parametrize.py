"""parametrizeVF: turn an SCT state's fixture specs into the fixture library's parameter objects.

The SCT files name each fixture's kind, anchor and Table-1 parameters; the poses come from the
scene and from the context C at the moment the state is entered:

- ``attractive`` at ``target``: a cylinder on the target's vertical axis (the ring's centre), its
  orientation the jaws pointing down with the TCP's current heading (the user keeps the yaw);
- ``attractive`` at ``target_via_reference`` (place): the same, moved by the reference-to-TCP
  offset, so that the TCP inside it puts the reference (the ring) on the target (the pin);
- ``attractive`` at ``target_tube`` (pick): the same on the vertical axis through the grasp point
  on the ring's tube (:func:`tube_point`), where the jaws will close, instead of the ring's centre;
- ``repulsive`` at ``pad``: the pad's box, grown by ``margin``;
- ``path`` at ``scene_path``: the scene's ``[path_fixture]`` curve (without one, its drawn ``[path]``);
- ``path`` at ``reference_to_target`` (a transport): the straight line ``height`` above the target,
  from over where the TCP is at the state's entry to over the target (the goal pin);
- ``path`` at ``learned_path``: a :class:`~twinscope.fixtures.SplineCurve` through the learned path
  file's waypoints (:mod:`twinscope.fixtures.learned`), its stiffness profile the file's stiffness
  over its largest at each waypoint's s, its ``stiffness`` the peak (the file's largest unless the
  SCT gives one); the file must have been learned in the trial's scene;
- ``gripper_wall``: a detent on the gripper angle.

An attractive or path fixture takes the SCT's s_f table when it gives one, else the fixture
library's default scale; ``height`` raises an attractive pose or a transport line above its anchor [m].

The objects are the scene's roles (``[roles]``): the attractive fixtures act on the role ``tcp``'s
frame and ``target_tube`` grasps the tube of the role ``ring``'s ring. Fixtures whose pose does not
depend on the context are built once per distinct spec and reused, so one that stays active across a
state (or SCT) change keeps its state in the pipeline; given a benchmark, the factory builds them
all up front, so a parameter the scene makes invalid (a penetration depth deeper than half the pad)
fails when the trial is set up, not when the state is entered.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any, assert_never

import numpy as np

from twinscope.fixtures import (
    AttractiveParams,
    FixtureCapacityError,
    FixtureParameterError,
    FixtureParams,
    GripperWallParams,
    PathParams,
    RepulsiveParams,
    SineCurve,
    SplineCurve,
    WorkspaceLimitParams,
)
from twinscope.fixtures.learned import LearnedPath
from twinscope.fixtures.paths import Curve
from twinscope.scope.engine import ContextView
from twinscope.scope.sct import Benchmark, FixtureSpec, Sct, SctError
from twinscope.twin import assets
from twinscope.twin.config import where
from twinscope.twin.errors import AssetError, ParameterError
from twinscope.twin.scene import Scene, SinePath, SplinePath


def workspace_limit(scene: Scene) -> WorkspaceLimitParams:
    """The always-on system fixture: neither the TCP nor the wrist below the pad's bottom face."""
    bottom = scene.pad.center[2] - 0.5 * scene.pad.size[2]
    return WorkspaceLimitParams(normal=(0.0, 0.0, 1.0), offset=bottom, pois=(scene.roles.tcp, "wrist"))


def fixture_curve(scene: Scene, offset_xy: tuple[float, float] = (0.0, 0.0)) -> Curve:
    """The curve the scene's path fixture pulls toward: its ``[path_fixture]``, else the drawn ``[path]``;
    moved by offset_xy in world x, y [m] (where a session's pad stood)."""
    path: SinePath | SplinePath = scene.path_fixture or scene.drawn_path("a path fixture")
    dx, dy = offset_xy
    if isinstance(path, SinePath):
        path = replace(path, x_start=path.x_start + dx, x_end=path.x_end + dx, y_center=path.y_center + dy)
    else:
        path = replace(path, points=tuple((x + dx, y + dy, z) for x, y, z in path.points))
    if isinstance(path, SinePath):
        return SineCurve.from_scene(path)
    try:
        return SplineCurve(waypoints=path.points)
    except (FixtureCapacityError, FixtureParameterError) as exc:  # e.g. more waypoints than the kernel holds
        raise AssetError(f"{where(scene.source, ('path_fixture', 'points'))} {exc}") from None


def learned_curve(learned: LearnedPath, scene: Scene) -> tuple[SplineCurve, tuple[tuple[float, float], ...]]:
    """A learned path's curve (a spline through its waypoints) and stiffness profile (its stiffness over the largest, at each
    waypoint's s); an :class:`AssetError` naming both scenes when it was learned in another scene than `scene`."""
    file, folder = (learned.source.name, learned.source.parent) if learned.source is not None else ("the learned path", Path.cwd())
    learned_in, trial_in = _scene_shown(learned.scene, folder), assets.shown("scene", scene.source)
    if learned_in != trial_in:
        raise AssetError(
            f"{file} is a path learned in scene {learned_in!r}, but the trial's scene is {trial_in!r}: "
            "its waypoints are in that scene's world; learn the path in this scene (twinscope learn-path) or run that scene"
        )
    curve = SplineCurve(waypoints=learned.points)
    peak = max(learned.stiffness)
    return curve, tuple(
        (min(s, 1.0), k / peak) for s, k in zip(curve.breaks, learned.stiffness, strict=True)
    )  # the last break may be 1 + 1 ulp


def _scene_shown(name_or_path: str, folder: Path) -> str:
    """How messages name a scene a file names: a shipped one by name, a path (relative to the file's folder) absolute."""
    return name_or_path if assets.is_name(name_or_path) else assets.shown("scene", (folder / name_or_path).resolve())


def tube_point(T_world_ring: np.ndarray, major_radius: float, T_world_tcp: np.ndarray) -> np.ndarray:
    """Grasp point [m, world] on the tube's centre circle, where the jaws will close: one major radius
    [m] from the ring's centre along minus the TCP's x axis (the jaws' closing axis) projected onto the
    ring's plane, so that the ring's centre lies on the jaws' +x side as at the grasps of the human
    logs (the scene's ``[logs] tcp_yaw``).
    """
    n = T_world_ring[:3, 2]
    x = T_world_tcp[:3, 0] - np.dot(T_world_tcp[:3, 0], n) * n
    if np.linalg.norm(x) < 1e-6:  # the jaws close along the ring's axis: take the ring's own x
        x = T_world_ring[:3, 0]
    return T_world_ring[:3, 3] - major_radius * x / np.linalg.norm(x)


def _jaws_down(T_world_tcp: np.ndarray) -> np.ndarray:
    """Rotation with z pointing down and x along the TCP's current x, levelled."""
    x = T_world_tcp[:3, 0].copy()
    x[2] = 0.0
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, -1.0])
    return np.column_stack([x, np.cross(z, x), z])


def _given(spec: FixtureSpec, *names: str) -> dict[str, Any]:
    """The spec's values of those parameters it sets (s_f: its scale table); the others keep the fixture library's defaults."""
    values: dict[str, Any] = {name: spec.parameters[name] for name in names if name in spec.parameters}
    if "s_f" in names and spec.s_f is not None:
        values["s_f"] = spec.s_f
    return values


def _built_at_entry(spec: FixtureSpec) -> bool:
    """A fixture whose pose depends on the context at its state's entry (the others are built once)."""
    return spec.kind == "attractive" or (spec.kind == "path" and spec.anchor == "reference_to_target")


class FixtureFactory:
    """Builds the fixtures of a state from its specs, the scene and the context at entry."""

    def __init__(self, scene: Scene, benchmark: Benchmark | None = None) -> None:
        """With a benchmark, every fixture whose pose does not depend on the context is built now (and checked against the scene)."""
        self.scene = scene
        self._tcp = scene.roles.tcp
        self.ring = scene.roles.steps[0].ring  # the ring playing the SCTs' `ring` role (the task's step sets it)
        self._static: dict[tuple[object, ...], FixtureParams] = {}
        self._built: dict[str, FixtureParams] = {}  # the last state's fixtures by name
        self._curve = fixture_curve(scene) if scene.path is not None else None  # now: a curve the kernel cannot hold fails at set-up
        for sct in benchmark.sequence if benchmark is not None else ():
            for spec in sct.fixtures.values():
                if not _built_at_entry(spec):
                    try:
                        self._build_static(spec)
                    except ParameterError as exc:
                        keys = ("fixtures", spec.name, *((exc.field,) if exc.field in spec.parameters else ()))
                        raise SctError(f"{where(sct.source, keys)} {exc.detail} (in scene {scene.name!r})") from None
                    except AssetError as exc:
                        if spec.learned is None:
                            raise
                        raise SctError(f"{where(sct.source, ('fixtures', spec.name, 'learned_path'))}: {exc}") from None

    def build(
        self, sct: Sct, specs: tuple[FixtureSpec, ...], context: ContextView, T_world_tcp: np.ndarray, kept: tuple[str, ...] = ()
    ) -> list[FixtureParams]:
        """The state's fixtures; those named in kept are the ones the last call built, as they were."""
        built = [self._built[spec.name] if spec.name in kept else self._build(sct, spec, context, T_world_tcp) for spec in specs]
        self._built = {spec.name: params for spec, params in zip(specs, built, strict=True)}
        return built

    def _build(self, sct: Sct, spec: FixtureSpec, context: ContextView, T_world_tcp: np.ndarray) -> FixtureParams:
        p = spec.parameters
        if spec.kind == "path" and spec.anchor == "reference_to_target":
            target = np.asarray(context.T_world_tar)[:3, 3]
            z = float(target[2]) + p.get("height", 0.0)
            start = (float(T_world_tcp[0, 3]), float(T_world_tcp[1, 3]), z)
            end = (float(target[0]), float(target[1]), z)
            return self.path(spec, SplineCurve(waypoints=(start, end)))
        if spec.kind == "attractive":
            T_world_af = np.eye(4)
            T_world_af[:3, :3] = _jaws_down(T_world_tcp)
            T_world_tar = np.asarray(context.T_world_tar)
            target = T_world_tar[:3, 3]
            if spec.anchor == "target_tube":
                target = tube_point(T_world_tar, self.scene.ring(self.ring).major_radius, T_world_tcp)
            elif spec.anchor == "target_via_reference":
                reference = np.asarray(context.T_world_ref)[:3, 3]
                target = target + (T_world_tcp[:3, 3] - reference)
            T_world_af[:3, 3] = target
            T_world_af[2, 3] += p.get("height", 0.0)
            return AttractiveParams(
                T_world_af=T_world_af,
                td_af=p["td_af"],
                rd_af=p["rd_af"],
                poi=self._tcp,
                **_given(spec, "stiffness", "damping", "rotational_stiffness", "s_f"),
            )
        return self._build_static(spec)

    def path(self, spec: FixtureSpec, curve: Curve | None = None) -> PathParams:
        """A path fixture's parameters, on the scene's fixture curve, on `curve`, or on the spec's learned path."""
        profile: tuple[tuple[float, float], ...] = ()
        if spec.learned is not None:
            curve, profile = learned_curve(spec.learned, self.scene)
        return PathParams(
            curve=curve or self._curve or fixture_curve(self.scene),
            td_af=spec.parameters["td_af"],
            poi=self._tcp,
            stiffness_profile=profile,
            **_given(spec, "stiffness", "damping", "axial_scale", "s_f"),
        )

    def _build_static(self, spec: FixtureSpec) -> FixtureParams:
        p = spec.parameters
        key = (spec.kind, spec.anchor, spec.pois, tuple(sorted(p.items())), spec.s_f, spec.learned)
        if key in self._static:
            return self._static[key]
        built: FixtureParams
        if spec.kind == "repulsive":
            pad = self.scene.pad
            margin = p.get("margin", 0.0)
            T_world_rf = np.eye(4)
            T_world_rf[:3, 3] = pad.center
            built = RepulsiveParams(
                T_world_rf=T_world_rf,
                dim_rf=tuple(s + 2.0 * margin for s in pad.size),  # type: ignore[arg-type]
                pd_rf=p["pd_rf"],
                pois=spec.pois,
                **_given(spec, "stiffness", "damping"),
            )
        elif spec.kind == "path":
            built = self.path(spec)
        elif spec.kind == "gripper_wall":
            built = GripperWallParams(angle=p["angle"], force=p["force"], width=p["width"])
        elif spec.kind == "attractive":
            raise ValueError(f"fixture {spec.name!r}: an attractive fixture's pose depends on the context")
        else:
            assert_never(spec.kind)
        self._static[key] = built
        return built
