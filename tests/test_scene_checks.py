"""A scene is checked whole when it loads: a copy of the shipped scene with one edit gives one error naming the file and the key.

The expected figures are worked out by hand from the shipped layout (assets/scenes/dlr.toml): the
pad's footprint is x in [0.285, 0.445] m, y in [-0.445, -0.325] m, its top z = 0.1683 + 0.02 / 2 =
0.1783 m; pins of radius 3 mm at goal (0.4009, -0.3857), left (0.345, -0.345), right (0.375, -0.42);
the ring (8 mm major, 1.5 mm tube radius) at (0.3339, -0.3808, 0.1798).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from twinscope.twin.errors import AssetError
from twinscope.twin.scene import Scene, load_scene

SHIPPED = Path(str(resources.files("twinscope.assets"))) / "scenes" / "dlr.toml"
RING = "center = [0.3339, -0.3808, 0.1798]"
SECOND_RING = """
[[rings]]
name = "ring_b"
center = {center}
major_radius = 0.008
tube_radius = 0.0015
density = 1150.0
friction = 0.4
"""


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = SHIPPED.read_text()
    assert old in text, f"test table out of date: {old!r} not in dlr.toml"
    path = tmp_path / "my.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _second_ring(center: str) -> tuple[str, str]:
    """An edit that adds ring_b at `center` after the shipped ring's table."""
    return "friction = 0.4\n", "friction = 0.4\n" + SECOND_RING.format(center=center)


# (what is wrong, old text, new text, the key (or the keys it may be named by), what the message says)
BROKEN = [
    ("misspelt key", "jaw_friction = 1.0", "jaw_frictoin = 1.0", "instrument.jaw_frictoin",
     "is not a known key; valid keys are: jaw_friction; did you mean 'jaw_friction'?"),
    ("unknown table", "[table]", "[tabel]", "tabel", "is not a known key; valid keys are: scene, robot, "),
    ("misspelt table", "[[pins]]", "[[pin]]", "pin", "; did you mean 'pins'?"),
    ("wrong type", "radius = 0.003", 'radius = "3 mm"', "pins[0].radius", "must be a finite number > 0.0 m, got '3 mm'"),
    ("role naming an object the scene lacks", 'goal_pin = "goal"', 'goal_pin = "nowhere"', ("roles.steps[0].goal_pin",),
     "is 'nowhere'; valid choices are: goal, left, right"),
    # left onto goal: axes 2 mm apart, radii 3 + 3 mm
    ("overlapping pins", "base = [0.345, -0.345, 0.1783]", "base = [0.4029, -0.3857, 0.1783]", "pins[1].base",
     "pin 'left' intersects pin 'goal' (pins[0]) by 4.00 mm"),
    # the tube's centre circle (8 mm) through the goal pin's axis: the whole tube radius deep
    ("ring through a pin", RING, "center = [0.3929, -0.3857, 0.1798]", "rings[0].center", "ring 'ring' intersects pin 'goal' (pins[0]) by 1.50 mm"),
    # centre 11.5 mm from the left pin's axis: the circle 3.5 mm from the axis, 0.5 mm from the pin, 1.5 - 0.5 mm deep
    ("ring grazing a pin", RING, "center = [0.3565, -0.345, 0.1798]", "rings[0].center", "ring 'ring' intersects pin 'left' (pins[1]) by 1.00 mm"),
    # ring_b 15 mm from the ring: the two 8 mm circles cross, both tubes whole: 1.5 + 1.5 mm
    ("ring into another ring", *_second_ring("[0.3489, -0.3808, 0.1798]"), "rings[1].center",
     "ring 'ring_b' intersects ring 'ring' (rings[0]) by 3.00 mm"),
    ("ring floating above the pad", RING, "center = [0.3339, -0.3808, 0.1848]", "rings[0].center",
     "ring 'ring' floats 5.00 mm above the pad: its centre z is 0.1848 m; lying flat on the pad it is the pad top 0.1783 m "
     "+ the tube radius 0.0015 m = 0.1798 m"),
    ("ring sunk into the pad", RING, "center = [0.3339, -0.3808, 0.1788]", "rings[0].center", "ring 'ring' sinks 1.00 mm into the pad"),
    # outer radius 9.5 mm from x 0.29: 0.2805, 4.5 mm past 0.285
    ("ring off the pad", RING, "center = [0.2900, -0.3808, 0.1798]", "rings[0].center",
     "ring 'ring' (outer radius 9.50 mm) reaches 4.50 mm past the pad's edge x = 0.2850 m"),
    # y - radius = -0.446, 1 mm past -0.445
    ("pin off the pad", "base = [0.375, -0.42, 0.1783]", "base = [0.375, -0.443, 0.1783]", "pins[2].base",
     "pin 'right' (radius 3.00 mm) reaches 1.00 mm past the pad's edge y = -0.4450 m"),
    ("pin base not on the pad top", "base = [0.4009, -0.3857, 0.1783]", "base = [0.4009, -0.3857, 0.1803]", "pins[0].base",
     "pin 'goal': base z 0.1803 m is 2.00 mm above the pad top 0.1783 m"),
    ("start pose below the pad", "tcp_position = [0.3866, -0.3431, 0.2098]", "tcp_position = [0.3866, -0.3431, 0.1700]",
     "start.tcp_position", "z 0.17 m is 8.30 mm below the pad top 0.1783 m"),
    ("start pose inside a pin", "tcp_position = [0.3866, -0.3431, 0.2098]", "tcp_position = [0.4009, -0.3857, 0.1850]",
     "start.tcp_position", "[0.4009, -0.3857, 0.185] is inside pin 'goal' (pins[0])"),
    # on the tube's centre circle: 8 mm along x from the ring's centre
    ("start pose inside a ring", "tcp_position = [0.3866, -0.3431, 0.2098]", "tcp_position = [0.3419, -0.3808, 0.1798]",
     "start.tcp_position", "is inside ring 'ring' (rings[0])"),
    ("trocar below the pad", "position = [0.3661, -0.3566, 0.44]", "position = [0.3661, -0.3566, 0.15]", "trocar.position",
     "z 0.15 m is not above the pad top 0.1783 m"),
    ("path leaving the pad in x", "x_end = 0.3898", "x_end = 0.4500", "path.x_end", "0.45 m is 5.00 mm past the pad's edge x = 0.4450 m"),
    # y_center - |amplitude| = -0.3885 - 0.06 = -0.4485, 3.5 mm past -0.445
    ("path leaving the pad in y", "amplitude = -0.0134", "amplitude = -0.0600", "path.y_center",
     "-0.3885 m with amplitude -0.06 m swings to y = -0.4485 m, 3.50 mm past the pad's edge y = -0.4450 m"),
    ("path below the pad top", "z = 0.2076", "z = 0.1700", "path.z", "0.17 m is not above the pad top 0.1783 m"),
    ("path fixture leaving the pad", "[0.333900, -0.391420, 0.2050]", "[0.280000, -0.391420, 0.2050]", "path_fixture.points",
     "waypoint 0 [0.28, -0.39142, 0.205] is 5.00 mm past the pad's edge x = 0.2850 m"),
    ("path fixture below the pad top", "[0.338261, -0.394462, 0.2050]", "[0.338261, -0.394462, 0.1750]", "path_fixture.points",
     "waypoint 1 [0.338261, -0.394462, 0.175] is not above the pad top 0.1783 m"),
    ("table smaller than the pad", "size = [1.2, 0.8, 0.04]", "size = [0.1, 0.8, 0.04]", "table.size", "is smaller than the pad [0.16, 0.12, 0.02]"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "old", "new", "key", "problem"), BROKEN, ids=[case[0] for case in BROKEN])
def test_a_broken_scene_is_one_error_naming_the_file_the_key_and_the_problem(
    tmp_path: Path, what: str, old: str, new: str, key: str | tuple[str, ...], problem: str
) -> None:
    with pytest.raises(AssetError) as caught:
        load_scene(_variant(tmp_path, old, new))
    message = str(caught.value)
    assert any(message.startswith(f"my.toml: [{k}] ") for k in ((key,) if isinstance(key, str) else key)), message
    assert problem in message, message
    assert "\n" not in message


def test_the_shipped_scene_passes_every_check() -> None:
    assert isinstance(load_scene("dlr"), Scene)


@pytest.mark.parametrize(
    ("what", "old", "new"),
    [
        # the left pin through the hole: its side 8 - 3 = 5 mm from the circle, more than the 1.5 mm tube
        ("a ring around a pin", RING, "center = [0.345, -0.345, 0.1798]"),
        # 1 um of penetration, within the 10 um contact tolerance
        ("a ring pressed 1 um into the pad", RING, "center = [0.3339, -0.3808, 0.179799]"),
        # ring_b 31.7 mm from the ring, 38 mm from the left pin, 9.5 mm inside the pad's edges
        ("a second ring apart from the rest", *_second_ring("[0.31, -0.36, 0.1798]")),
        # pins side by side: axes exactly 6 mm apart
        ("two pins touching", "base = [0.345, -0.345, 0.1783]", "base = [0.4069, -0.3857, 0.1783]"),
    ],
)
def test_a_layout_that_is_physically_fine_loads(tmp_path: Path, what: str, old: str, new: str) -> None:
    assert isinstance(load_scene(_variant(tmp_path, old, new)), Scene)
