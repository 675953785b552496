"""The arm must reach a scene's task through the trocar: a scene whose start pose or objects it cannot reach is refused at load."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from twinscope.twin import assets
from twinscope.twin.errors import AssetError
from twinscope.twin.scene import load_scene
from twinscope.twin.workspace import check_task_reach


def _edited(tmp_path: Path, *edits: tuple[str, str]) -> Path:
    text = assets.locate("scene", "dlr").read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "far.toml"
    path.write_text(text)
    return path


def test_the_shipped_scenes_tasks_are_within_reach() -> None:
    for name in assets.names("scene"):
        check_task_reach(load_scene(name))


# A pad 1 m square (the table grown to carry it) with the ring 0.45 m beyond the pad's centre in x:
# 0.52 m from the trocar (0.45 m across, 0.26 m down), past the 0.4 m shaft.
FAR_RING = (
    ("size = [0.16, 0.12, 0.02]", "size = [1.0, 1.0, 0.02]"),
    ("size = [1.2, 0.8, 0.04]", "size = [1.2, 1.2, 0.04]"),
    ("center = [0.3339, -0.3808, 0.1798]", "center = [0.815, -0.3808, 0.1798]"),
)


def test_a_ring_out_of_reach_is_refused_naming_the_file_and_the_ring(tmp_path: Path) -> None:
    scene = load_scene(_edited(tmp_path, *FAR_RING))  # the layout itself is sound
    with pytest.raises(AssetError, match=r"^far\.toml: \[rings\[0\]\.center\] the arm cannot reach the TCP at ring 'ring' \(step 1\)"):
        check_task_reach(scene)


def test_the_command_line_refuses_an_unreachable_task_before_anything_runs(tmp_path: Path) -> None:
    path = _edited(tmp_path, *FAR_RING)
    out = subprocess.run(
        [*_twinscope(), "trial", "--benchmark", "1", "--assist", "on", "--trainee", "expert", "--seed", "0",
         "--scene", str(path), "--store", str(tmp_path / "store")],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twinscope: error: far.toml: [rings[0].center] the arm cannot reach"), out.stderr
    assert not (tmp_path / "store").exists()
