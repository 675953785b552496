"""Users' own scenes and tasks: a copied scene and SCT set used from anywhere, and the peg-transfer task."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from twinscope.app.analysis.report import build_report
from twinscope.app.trials.study import plan_study
from twinscope.app.trials.trial import TrialLoop, TrialSpec
from twinscope.twin import assets
from twinscope.twin.scene import load_scene


def _own_copy(folder: Path) -> Path:
    """The shipped dlr scene, its robot and its SCT set copied into `folder`; the scene names both by relative path,
    and the copied pick SCT calls its start_state `begin_state`."""
    scene = folder / "scenes" / "mine.toml"
    scene.parent.mkdir(parents=True)
    text = assets.locate("scene", "dlr").read_text()
    text = text.replace('urdf = "mirosurge"', 'urdf = "../robots/arm.urdf"').replace('sct = "dlr"', 'sct = "../my_scts"')
    assert "../robots/arm.urdf" in text and "../my_scts" in text
    scene.write_text(text)
    (folder / "robots").mkdir()
    shutil.copy(assets.locate("robot", "mirosurge"), folder / "robots" / "arm.urdf")
    shutil.copytree(assets.locate("sct_set", "dlr"), folder / "my_scts")
    pick = folder / "my_scts" / "pick.toml"
    pick.write_text(pick.read_text().replace("start_state", "begin_state"))
    return scene


def test_a_copied_and_edited_scene_and_sct_set_run_from_any_folder(tmp_path: Path) -> None:
    scene = _own_copy(tmp_path / "mine")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    relative = Path("..") / "mine" / "scenes" / "mine.toml"
    out = subprocess.run(
        [*_twinscope(), "trial", "--benchmark", "1", "--assist", "on", "--trainee", "expert", "--seed", "0",
         "--scene", str(relative), "--store", "store", "--time-limit", "3", "--json"],
        cwd=elsewhere, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["scene"] == str(scene.resolve()) and summary["sct"] == str((tmp_path / "mine" / "my_scts").resolve())
    visited = [state for state, _ in summary["states"]]
    assert "begin_state" in visited and "start_state" not in visited  # the edited SCT, not the shipped one


def test_a_study_runs_on_a_copied_scene_and_an_sct_set_given_by_path(tmp_path: Path) -> None:
    scene = _own_copy(tmp_path / "mine")
    plan = plan_study("paper", subjects=2, seed=0, time_limit_s=1.0, scene=str(scene), sct=str(tmp_path / "mine" / "my_scts"))
    assert {trial.spec.scene for trial in plan.trials} == {str(scene.resolve())}
    assert {trial.spec.benchmark for trial in plan.trials} == {1, 2}
    loop = TrialLoop(plan.trials[0].spec)
    assert "begin_state" in loop.benchmark.sct("pick").states


def test_the_peg_transfer_task_moves_each_ring_onto_its_own_pin_in_turn() -> None:
    scene = load_scene("peg_transfer")
    steps = [(step.ring, step.goal_pin) for step in scene.roles.steps]
    assert len(steps) == 3 and len({ring for ring, _ in steps}) == 3 and len({pin for _, pin in steps}) == 3
    loop = TrialLoop(TrialSpec(benchmark=1, assist=True, trainee="intermediate", seed=0, scene="peg_transfer"))
    assert loop.spec.limit_s == 3 * 180.0
    summary = loop.run()
    assert summary["outcome"] == "placed" and summary["steps_placed"] == summary["steps_total"] == 3
    assert [(s["ring"], s["goal_pin"]) for s in summary["steps"]] == steps
    placed = [s["placed_s"] for s in summary["steps"]]
    starts = [s["start_s"] for s in summary["steps"]]
    assert starts[0] == 0.0 and all(p > s for s, p in zip(starts, placed, strict=True)) and placed == sorted(placed)
    assert starts[1:] == pytest.approx(placed[:-1], abs=0.011)  # the next step begins when the last ring is placed
    for ring, pin in steps:  # every ring still on its own pin at the end
        assert loop.twin.semantic("ring_on_pin", ring) == pin
    for kind, total in summary["failures"].items():  # the trial's failures are its steps' failures
        assert total == sum(s["failures"][kind] for s in summary["steps"])
    for skill, figures in summary["skills"].items():
        assert figures["duration_s"] == pytest.approx(sum(s["skills"][skill]["duration_s"] for s in summary["steps"]))
    for step in summary["steps"]:  # each ring went through pick, carry and place
        assert all(step["skills"][skill]["duration_s"] > 0.0 for skill in ("pick", "follow_path", "place"))
    entries = [t for state, t in summary["states"] if state == "init_state"]
    assert len(entries) == 3 and entries[1:] == pytest.approx(placed[:-1], abs=0.011)  # SCOPE starts over for each ring


def test_a_peg_transfer_study_is_reported_per_ring(tmp_path: Path) -> None:
    store, out = tmp_path / "store", tmp_path / "report"
    run = subprocess.run(
        [*_twinscope(), "study", "--protocol", "paper", "--subjects", "2", "--seed", "1", "--workers", "2",
         "--time-limit", "2", "--scene", "peg_transfer", "--store", str(store)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "10 trials of 2 subjects" in run.stdout  # five of the set's one benchmark per subject
    written = build_report(store, out)
    assert not any("benchmark 2" in problem for problem in written.problems)
    with written.steps_csv.open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 10 * 2  # one step begun per trial (2 s), its pick and place rows
    assert {row["ring"] for row in rows} == {"ring_1"} and {row["skill"] for row in rows} == {"pick", "place"}
    assert all(row["placed"] == "False" for row in rows)
    assert all(math.isfinite(float(row["duration_s"])) for row in rows if row["skill"] == "pick")
    assert "<h2>Per ring moved</h2>" in written.html.read_text()
