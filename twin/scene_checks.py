"""Physical checks of a scene's layout, run when a scene is built (:class:`twinscope.twin.scene.Scene`).

Every object must stand or lie on the pad, inside its footprint, without touching another: pins
stand on the pad top, rings lie flat on it (a ring resting on a pin's top or on another ring is not
supported; a pin through a ring's hole is), the start TCP and the trocar are above the pad top and
outside every object, and the benchmark path (and the path fixture's waypoints; the spline between
them is not checked) stays over the footprint, above the top. The pad is an axis-aligned box.

Two surfaces count as one contact when they are at most :data:`CONTACT_TOLERANCE` apart or into
each other: the object twin's tolerance for objects at the start (its ``spawn_tolerance``, which it
takes from here), so a scene that passes here is not refused when its twin is built. A ring's
centre must therefore be the pad top + the tube radius, a pin's base the pad top, within it.

Each failure is a :class:`ParameterError` whose field is the key path (``rings[1].center``) and
whose detail names the object, so the reader's message names the file, the key and the problem.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from twinscope.twin.errors import ParameterError

if TYPE_CHECKING:
    from twinscope.twin.scene import Pad, Pin, Ring, Scene, SinePath, Vector3

CONTACT_TOLERANCE = 1e-5  # [m] gap or penetration between two surfaces still counted as resting contact
_SAMPLES_PER_PERIOD = 256  # of the sine path: its sampled extremes are within 8e-5 amplitudes of the true ones


def check_layout(scene: Scene) -> None:
    """Raise ParameterError (owner Scene, field the key path) at the first object out of place."""
    pad = scene.pad
    for i, pin in enumerate(scene.pins):
        _check_pin(pad, pin, f"pins[{i}].base")
        for j, earlier in enumerate(scene.pins[:i]):
            depth = pin.radius + earlier.radius - math.dist(pin.base[:2], earlier.base[:2])
            if depth > CONTACT_TOLERANCE:
                _fail(f"pins[{i}].base", f"pin {pin.name!r} intersects pin {earlier.name!r} (pins[{j}]) by {_mm(depth)}; {_APART}")
    for k, ring in enumerate(scene.rings):
        key = f"rings[{k}].center"
        _check_ring(pad, ring, key)
        for j, pin in enumerate(scene.pins):
            depth = ring.tube_radius - _circle_to_cylinder(ring, pin)
            if depth > CONTACT_TOLERANCE:
                _fail(key, f"ring {ring.name!r} intersects pin {pin.name!r} (pins[{j}]) by {_mm(depth)}; {_APART}")
        for j, other in enumerate(scene.rings[:k]):
            depth = ring.tube_radius + other.tube_radius - _circle_to_circle(ring, other)
            if depth > CONTACT_TOLERANCE:
                _fail(key, f"ring {ring.name!r} intersects ring {other.name!r} (rings[{j}]) by {_mm(depth)}; {_APART}")
    _check_start(scene)
    trocar_z = scene.trocar.position[2]
    if trocar_z <= pad.top_z:
        _fail("trocar.position", f"z {trocar_z!r} m is not above the pad top {pad.top_z:.4f} m; the incision point must be above the pad")
    if scene.path is not None:
        _check_sine(pad, "path", scene.path)
    fixture = scene.path_fixture
    if fixture is not None and fixture.kind == "spline":
        _check_waypoints(pad, "path_fixture", fixture.points)
    elif fixture is not None:
        _check_sine(pad, "path_fixture", fixture)


_APART = "objects must not overlap"


def _fail(key: str, detail: str) -> NoReturn:
    raise ParameterError(detail, owner="Scene", field=key)


def _mm(length: float) -> str:
    return f"{length * 1e3:.2f} mm"


def _past_edges(pad: Pad, x: float, y: float, reach: float) -> Iterator[str]:
    """How far a disc of radius `reach` [m] at (x, y) sticks out past each pad edge it crosses, in words."""
    for index, (axis, value) in enumerate((("x", x), ("y", y))):
        low = pad.center[index] - 0.5 * pad.size[index]
        high = pad.center[index] + 0.5 * pad.size[index]
        if value - reach < low - CONTACT_TOLERANCE:
            yield f"{_mm(low - (value - reach))} past the pad's edge {axis} = {low:.4f} m"
        if value + reach > high + CONTACT_TOLERANCE:
            yield f"{_mm(value + reach - high)} past the pad's edge {axis} = {high:.4f} m"


def _footprint(pad: Pad) -> str:
    x0, x1 = pad.center[0] - 0.5 * pad.size[0], pad.center[0] + 0.5 * pad.size[0]
    y0, y1 = pad.center[1] - 0.5 * pad.size[1], pad.center[1] + 0.5 * pad.size[1]
    return f"x in [{x0:.4f}, {x1:.4f}] m, y in [{y0:.4f}, {y1:.4f}] m"


def _check_pin(pad: Pad, pin: Pin, key: str) -> None:
    x, y, z = pin.base
    out = list(_past_edges(pad, x, y, pin.radius))
    if out:
        _fail(key, f"pin {pin.name!r} (radius {_mm(pin.radius)}) reaches {'; '.join(out)}; a pin stands on the pad ({_footprint(pad)})")
    if abs(z - pad.top_z) > CONTACT_TOLERANCE:
        side = "above" if z > pad.top_z else "below"
        _fail(
            key,
            f"pin {pin.name!r}: base z {z!r} m is {_mm(abs(z - pad.top_z))} {side} the pad top {pad.top_z:.4f} m; "
            f"a pin's base is on the pad top (within {_mm(CONTACT_TOLERANCE)})",
        )


def _check_ring(pad: Pad, ring: Ring, key: str) -> None:
    x, y, z = ring.center
    out = list(_past_edges(pad, x, y, ring.major_radius + ring.tube_radius))
    if out:
        _fail(key, f"ring {ring.name!r} (outer radius {_mm(ring.major_radius + ring.tube_radius)}) reaches {'; '.join(out)}; "
                   f"a ring lies on the pad ({_footprint(pad)})")  # fmt: skip
    resting = pad.top_z + ring.tube_radius
    if abs(z - resting) > CONTACT_TOLERANCE:
        how = f"floats {_mm(z - resting)} above" if z > resting else f"sinks {_mm(resting - z)} into"
        _fail(
            key,
            f"ring {ring.name!r} {how} the pad: its centre z is {z!r} m; lying flat on the pad it is the pad top {pad.top_z:.4f} m "
            f"+ the tube radius {ring.tube_radius!r} m = {resting:.4f} m (within {_mm(CONTACT_TOLERANCE)}; "
            "a ring resting on a pin or on another ring is not supported)",
        )


def _circle_to_cylinder(ring: Ring, pin: Pin) -> float:
    """Distance [m] from the ring's tube centre circle (horizontal) to the pin's solid upright cylinder."""
    d = math.dist(ring.center[:2], pin.base[:2])
    across = max(0.0, abs(ring.major_radius - d) - pin.radius)  # the circle's points lie d - R .. d + R from the axis
    z, bottom, top = ring.center[2], pin.base[2], pin.base[2] + pin.height
    return math.hypot(across, max(0.0, bottom - z, z - top))


def _circle_to_circle(a: Ring, b: Ring) -> float:
    """Distance [m] between two rings' tube centre circles (both horizontal)."""
    d = math.dist(a.center[:2], b.center[:2])
    ra, rb = a.major_radius, b.major_radius
    across = d - ra - rb if d >= ra + rb else max(0.0, abs(ra - rb) - d)
    return math.hypot(across, a.center[2] - b.center[2])


def _check_start(scene: Scene) -> None:
    key, pad = "start.tcp_position", scene.pad
    x, y, z = scene.start.tcp_position
    if z < pad.top_z - CONTACT_TOLERANCE:
        _fail(key, f"z {z!r} m is {_mm(pad.top_z - z)} below the pad top {pad.top_z:.4f} m; the TCP must start above the pad")
    for j, pin in enumerate(scene.pins):
        if math.dist((x, y), pin.base[:2]) < pin.radius and pin.base[2] <= z <= pin.base[2] + pin.height:
            _fail(key, f"{[x, y, z]} is inside pin {pin.name!r} (pins[{j}]); the TCP must start outside every object")
    for j, ring in enumerate(scene.rings):
        across = math.dist((x, y), ring.center[:2]) - ring.major_radius
        if math.hypot(across, z - ring.center[2]) < ring.tube_radius:
            _fail(key, f"{[x, y, z]} is inside ring {ring.name!r} (rings[{j}]); the TCP must start outside every object")


def _check_sine(pad: Pad, table: str, path: SinePath) -> None:
    """A sine path's ends, its swing in y and its height against the pad's footprint and top."""
    for name in ("x_start", "x_end"):
        value = getattr(path, name)
        out = list(_past_edges(pad, value, pad.center[1], 0.0))
        if out:
            _fail(f"{table}.{name}", f"{value!r} m is {'; '.join(out)}; the path stays over the pad ({_footprint(pad)})")
    y = path.point(np.linspace(0.0, 1.0, int(_SAMPLES_PER_PERIOD * max(1.0, path.periods)) + 1))[:, 1]
    for extreme in (float(y.min()), float(y.max())):
        out = list(_past_edges(pad, pad.center[0], extreme, 0.0))
        if out:
            _fail(
                f"{table}.y_center",
                f"{path.y_center!r} m with amplitude {path.amplitude!r} m swings to y = {extreme:.4f} m, {'; '.join(out)}; "
                f"the path stays over the pad ({_footprint(pad)})",
            )
    if path.z <= pad.top_z:
        _fail(f"{table}.z", f"{path.z!r} m is not above the pad top {pad.top_z:.4f} m; the path stays above the pad")


def _check_waypoints(pad: Pad, table: str, points: tuple[Vector3, ...]) -> None:
    """A spline's waypoints over the pad's footprint and above its top."""
    for i, (x, y, z) in enumerate(points):
        out = list(_past_edges(pad, x, y, 0.0))
        if out:
            _fail(f"{table}.points", f"waypoint {i} {[x, y, z]} is {'; '.join(out)}; the path stays over the pad ({_footprint(pad)})")
        if z <= pad.top_z:
            _fail(f"{table}.points", f"waypoint {i} {[x, y, z]} is not above the pad top {pad.top_z:.4f} m; the path stays above the pad")


__all__ = ["CONTACT_TOLERANCE", "check_layout"]
