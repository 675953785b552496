"""Bad input on the command line: a scene path that does not exist, a folder given as a scene, a scene whose roles
name objects it lacks. Each is one line on stderr and exit code 2, before anything runs (no store is created).

Run through the real command (a subprocess of this interpreter), for every command that takes a scene.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import pytest

SHIPPED = Path(str(resources.files("twinscope.assets"))) / "scenes" / "dlr.toml"


def _trial(scene: Path, store: Path) -> list[str]:
    return [
        "trial",
        "--benchmark",
        "1",
        "--assist",
        "on",
        "--trainee",
        "novice",
        "--seed",
        "0",
        "--scene",
        str(scene),
        "--store",
        str(store),
    ]


def _replay(scene: Path, store: Path) -> list[str]:
    return ["replay", str(store.parent / "VP9" / "VP9_with_1"), "--scene", str(scene), "--store", str(store)]


def _estimate(scene: Path, store: Path) -> list[str]:
    return ["estimate-scene", str(store.parent), "--template", str(scene), "--out", str(store.parent / "estimated.toml")]


COMMANDS: dict[str, Callable[[Path, Path], list[str]]] = {"trial": _trial, "replay": _replay, "estimate-scene": _estimate}


def _missing(tmp_path: Path) -> tuple[Path, str]:
    path = tmp_path / "absent.toml"
    return path, f"twinscope: error: scene file {path} does not exist"


def _folder(tmp_path: Path) -> tuple[Path, str]:
    path = tmp_path / "scenes"
    path.mkdir()
    shutil.copy(SHIPPED, path / "dlr.toml")
    return path, f"twinscope: error: scene file {path} is a folder, not a .toml file"


def _lacking_role(tmp_path: Path) -> tuple[Path, str]:
    path = tmp_path / "my.toml"
    text = SHIPPED.read_text()
    assert 'goal_pin = "goal"' in text
    path.write_text(text.replace('goal_pin = "goal"', 'goal_pin = "nowhere"'))
    return path, "twinscope: error: my.toml: [roles"  # [roles.steps[0].goal_pin]


CASES = {"missing": _missing, "folder": _folder, "role naming an object the scene lacks": _lacking_role}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("command", COMMANDS)
def test_a_bad_scene_is_one_line_on_stderr_and_exit_code_2_before_anything_runs(tmp_path: Path, command: str, case: str) -> None:
    scene, line = CASES[case](tmp_path)
    store = tmp_path / "store"
    done = subprocess.run(
        [sys.executable, "-m", "twinscope.app.cli", *COMMANDS[command](scene, store)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2, done.stderr
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(line), done.stderr
    if case == "role naming an object the scene lacks":
        assert lines[0].endswith("goal_pin] is 'nowhere'; valid choices are: goal, left, right"), lines[0]
    assert not store.exists() and not (tmp_path / "estimated.toml").exists()


def test_a_copy_of_the_shipped_scene_in_any_folder_runs_a_trial(tmp_path: Path) -> None:
    """Issue 20: `trial --scene PATH` takes a path (this fails while TrialSpec takes only shipped names)."""
    scene = tmp_path / "elsewhere" / "copy.toml"
    scene.parent.mkdir()
    shutil.copy(SHIPPED, scene)
    done = subprocess.run(
        [sys.executable, "-m", "twinscope.app.cli", *_trial(scene, tmp_path / "store"), "--time-limit", "0.5", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
