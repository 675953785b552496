"""The one table reader (twin/config.py) on a small made-up file kind: every field type, every message.

The expected messages are written out by hand; the same declaration is checked for an object built
in code and for one read from a file.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from twinscope.twin.config import Bound, check_ranges, parameter, read_file
from twinscope.twin.errors import AssetError, ParameterError

LIMIT = Bound(2.0, "the limit of the made-up device")


@dataclass(frozen=True, kw_only=True)
class Spring:
    kind: Literal["spring"]
    stiffness: float = parameter("N/m", 0.0, low_open=True)


@dataclass(frozen=True, kw_only=True)
class Damper:
    kind: Literal["damper"]
    damping: float = parameter("N s/m", 0.0, LIMIT, default=1.0)


@dataclass(frozen=True, kw_only=True)
class Pin:
    name: str
    base: tuple[float, float, float] = parameter("m")

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, kw_only=True)
class Layout:
    title: str
    source: Path  # given by the loader
    mode: Literal["fast", "slow"] = "slow"
    enabled: bool = True
    count: int = parameter("-", 1, 10)
    gain: float = parameter("1/s", 0.0, 5.0)
    optional_gain: float | None = parameter("1/s", 0.0, 5.0, default=None)
    maybe: float = parameter("-", 0.0, 1.0, nan_ok=True, default=0.5)
    sizes: tuple[float, ...] = parameter("m", 0.0, low_open=True, min_items=1)
    mesh: Path  # beside the file
    robot: Path | None = parameter(asset="robot", default=None)
    start: str = parameter(key="from", default="here")
    pins: tuple[Pin, ...] = parameter(min_items=1)
    parts: dict[str, Spring | Damper] = parameter(default_factory=dict)
    offsets: dict[str, float] = parameter("m", -1.0, 1.0, default_factory=dict)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.mode == "fast" and self.count < 2:
            raise ParameterError("must be at least 2 when mode is 'fast'", owner="Layout", field="count")


GOOD = """
title = "a layout"
mode = "fast"
count = 3
gain = 2
maybe = nan
sizes = [0.1, 0.2]
mesh = "parts/mesh.stl"
robot = "mirosurge"
from = "there"
offsets = { a = 0.5, b = -0.25 }

[[pins]]
name = "goal"
base = [0.1, 0.2, 0.3]

[parts.k]
kind = "spring"
stiffness = 100.0

[parts.d]
kind = "damper"
"""


def _write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "parts").mkdir(exist_ok=True)
    (tmp_path / "parts" / "mesh.stl").write_text("solid")
    path = tmp_path / "layout.toml"
    path.write_text(text)
    return path


def _read(path: Path) -> Layout:
    return read_file(Layout, path, kind="layout", given={"source": path})


def test_a_good_file_gives_every_field_its_type(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD)
    layout = _read(path)
    assert layout.source == path and layout.title == "a layout" and layout.mode == "fast" and layout.enabled is True
    assert layout.count == 3 and isinstance(layout.gain, float) and layout.gain == 2.0 and layout.optional_gain is None
    assert math.isnan(layout.maybe) and layout.sizes == (0.1, 0.2) and layout.start == "there"
    assert layout.mesh == (tmp_path / "parts" / "mesh.stl").resolve()
    assert layout.robot is not None and layout.robot.name == "mirosurge.urdf" and layout.robot.is_file()
    assert layout.pins == (Pin(name="goal", base=(0.1, 0.2, 0.3)),)
    assert layout.parts == {"k": Spring(kind="spring", stiffness=100.0), "d": Damper(kind="damper", damping=1.0)}
    assert layout.offsets == {"a": 0.5, "b": -0.25}


BAD = [
    ("gain = 2\n", "gain = 7\n", "layout.toml: [gain] must be a finite number in [0.0, 5.0] 1/s, got 7"),
    ("gain = 2\n", 'gain = "2"\n', "layout.toml: [gain] must be a finite number in [0.0, 5.0] 1/s, got '2'"),
    ("gain = 2\n", "gain = true\n", "layout.toml: [gain] must be a finite number in [0.0, 5.0] 1/s, got True"),
    ("gain = 2\n", "", "layout.toml: [gain] is missing; it must be a finite number in [0.0, 5.0] 1/s"),
    ("count = 3", "count = 2.5", "layout.toml: [count] must be an integer in [1, 10], got 2.5"),
    ("count = 3", "count = 1", "layout.toml: [count] must be at least 2 when mode is 'fast'"),
    ('mode = "fast"', 'mode = "quick"', "layout.toml: [mode] is 'quick'; valid choices are: fast, slow"),
    ('title = "a layout"', 'title = ""', "layout.toml: [title] must be a non-empty string, got ''"),
    ("sizes = [0.1, 0.2]", "sizes = []", "layout.toml: [sizes] must be a non-empty list of finite numbers > 0.0 m, got []"),
    ("sizes = [0.1, 0.2]", "sizes = [0.1, -0.2]", "layout.toml: [sizes] must be a non-empty list of finite numbers > 0.0 m, got [0.1, -0.2]"),
    ("base = [0.1, 0.2, 0.3]", "base = [0.1, 0.2]", "layout.toml: [pins[0].base] must be a list of 3 finite numbers in m, got [0.1, 0.2]"),
    ('name = "goal"', 'nam = "goal"', "layout.toml: [pins[0].nam] is not a known key; valid keys are: name, base"),
    ("[[pins]]", "[[pin]]", "layout.toml: [pin] is not a known key; valid keys are: title, mode, enabled, count, gain, optional_gain, maybe"),
    ('kind = "spring"', 'kind = "magnet"', "layout.toml: [parts.k.kind] is 'magnet'; valid choices are: spring, damper"),
    ("stiffness = 100.0", "damping = 100.0", "layout.toml: [parts.k.damping] is not a known key; valid keys are: kind, stiffness"),
    ('kind = "damper"', 'kind = "damper"\ndamping = 3.0', "layout.toml: [parts.d.damping] must be a finite number in [0.0, 2.0] N s/m, got 3.0 "
     "(2.0 N s/m is the limit of the made-up device)"),
    ("b = -0.25", "b = -2.5", "layout.toml: [offsets.b] must be a finite number in [-1.0, 1.0] m, got -2.5"),
    ('mesh = "parts/mesh.stl"', 'mesh = "parts/none.stl"', "layout.toml: [mesh] names 'parts/none.stl', but "),
    ('robot = "mirosurge"', 'robot = "miro"', "layout.toml: [robot] is 'miro', which is no shipped robot (mirosurge); a path relative to layout.toml works too"),
    ('from = "there"', 'start = "there"', "layout.toml: [start] is not a known key; valid keys are: "),
    ('title = "a layout"', 'title = "a layout"\nsource = "x"', "layout.toml: [source] is not a known key"),
    ("[[pins]]", "[pins]", "layout.toml: [pins] must be an array of tables, got"),
    ('title = "a layout"', "title = [", "layout.toml is not valid TOML"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_a_bad_file_is_one_asset_error_naming_the_key_and_what_is_valid(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(AssetError, match=f"^{re.escape(message)}"):
        _read(path)


def test_an_object_built_in_code_is_checked_against_the_same_declaration(tmp_path: Path) -> None:
    layout = _read(_write(tmp_path, GOOD))
    with pytest.raises(ParameterError, match=re.escape("Layout.gain must be a finite number in [0.0, 5.0] 1/s, got 7.0")):
        Layout(**{**layout.__dict__, "gain": 7.0})
    with pytest.raises(ParameterError, match=re.escape("Pin.base must be 3 finite numbers in m, got (0.0, nan, 0.0)")):
        Pin(name="p", base=(0.0, math.nan, 0.0))
    with pytest.raises(ParameterError, match=re.escape("Layout.offsets must be finite numbers in [-1.0, 1.0] m, got {'a': 3.0}")):
        Layout(**{**layout.__dict__, "offsets": {"a": 3.0}})


def test_a_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=re.escape(f"layout file {tmp_path / 'nope.toml'} does not exist")):
        _read(tmp_path / "nope.toml")


ALL_KEYS = "title, mode, enabled, count, gain, optional_gain, maybe, sizes, mesh, robot, from, pins, parts, offsets"
MISSPELT = [
    ("gain = 2\n", "gian = 2\n", f"layout.toml: [gian] is not a known key; valid keys are: {ALL_KEYS}; did you mean 'gain'?"),
    ("[[pins]]", "[[pin]]", f"layout.toml: [pin] is not a known key; valid keys are: {ALL_KEYS}; did you mean 'pins'?"),
    ('name = "goal"', 'nmae = "goal"', "layout.toml: [pins[0].nmae] is not a known key; valid keys are: name, base; did you mean 'name'?"),
    ("gain = 2\n", "gain = 2\nzzz = 1\n", f"layout.toml: [zzz] is not a known key; valid keys are: {ALL_KEYS}"),
    ('mode = "fast"', 'mode = "fsat"', "layout.toml: [mode] is 'fsat'; valid choices are: fast, slow; did you mean 'fast'?"),
    ('kind = "spring"', 'kind = "sprung"', "layout.toml: [parts.k.kind] is 'sprung'; valid choices are: spring, damper; did you mean 'spring'?"),
]  # fmt: skip


@pytest.mark.parametrize(("old", "new", "message"), MISSPELT)
def test_a_misspelt_key_or_choice_names_the_closest_valid_one_after_the_valid_ones(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(AssetError) as caught:
        _read(path)
    assert str(caught.value) == message


def test_a_folder_named_where_an_asset_file_belongs_is_named_as_such(tmp_path: Path) -> None:
    path = _write(tmp_path, GOOD.replace('robot = "mirosurge"', 'robot = "parts/"', 1))
    message = f"layout.toml: [robot] names 'parts/', but {tmp_path / 'parts'} is a folder, not a .urdf file"
    with pytest.raises(AssetError, match=f"^{re.escape(message)}$"):
        _read(path)
