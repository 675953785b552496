"""`twinscope learn-path`: demonstrations from a trial store or the DLR logs, the learned file, bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.trials.store import SeriesColumn, TrialStore
from twinscope.fixtures.learned import load_learned_path
from twinscope.scope.parametrize import fixture_curve
from twinscope.twin.scene import load_scene

COLUMNS = (SeriesColumn(name="t", kind="float64"), SeriesColumn(name="tcp_pose", width=7), SeriesColumn(name="sct_state", kind="label"))


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "twinscope.app.cli", *args], capture_output=True, text=True, timeout=600)


def _store_trial(store: TrialStore, session: int, positions: np.ndarray, *, benchmark: int = 2, synthetic: bool = True) -> None:
    """A complete trial whose TCP runs `positions` in follow_path's states, after a pick and before a place sample."""
    handle = store.begin_trial(
        session,
        None,
        benchmark=benchmark,
        assist=True,
        trainee="expert",
        seed=0,
        scene="dlr",
        trial_index=None,
        synthetic=synthetic,
        columns=COLUMNS,
    )
    states = ["close_to_ring"] * 5 + ["ring_grasped"] * 20 + ["transition_with_spline"] * (len(positions) - 25) + ["goal_state"] * 5
    rows = [positions[0]] * 5 + list(positions) + [positions[-1]] * 3
    states += ["start_place"] * 3
    for i, (p, state) in enumerate(zip(rows, states, strict=True)):
        handle.series.record(t=0.004 * i, tcp_pose=[*p, 1.0, 0.0, 0.0, 0.0], sct_state=state)
    handle.finish("placed", {"sct": "dlr"}, {})


def _scene_demos(count: int, noise: float, seed: int) -> list[np.ndarray]:
    """Demonstrations along the dlr scene's path-fixture curve, each with its own offset across it [m]."""
    rng = np.random.default_rng(seed)
    curve = fixture_curve(load_scene("dlr"))
    out = []
    for _ in range(count):
        u = np.linspace(0.0, 1.0, 300) ** rng.uniform(0.8, 1.2)
        p = curve.points(u)
        p[:, 1] += rng.normal(scale=noise) * np.sin(np.pi * u)
        out.append(p)
    return out


@pytest.fixture(scope="module")
def synthetic_store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("store")
    with TrialStore.open(folder) as store:
        session = store.create_session("demonstrations", "simulated")
        for p in _scene_demos(4, 0.0005, seed=1):
            _store_trial(store, session, p)
        _store_trial(store, session, _scene_demos(1, 0.0, seed=2)[0], benchmark=1)
    return folder


def test_learn_path_from_a_store(synthetic_store: Path, tmp_path: Path) -> None:
    out = tmp_path / "learned.toml"
    done = run("learn-path", str(synthetic_store), "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["demonstrations"] == 4 and result["synthetic"] is True
    assert [s["reason"] for s in result["skipped"]] == ["benchmark 1 has no follow_path segment (no SCT with a path fixture)"]
    assert result["rms_to_fixture_path_mm"] < 0.5  # the demonstrations lie on the fixture's curve, 0.5 mm (1 sd) across it at most
    assert result["stiffness_N_per_m"]["max"] == pytest.approx(3000.0)  # the shipped path fixture's
    learned = load_learned_path(out)
    assert learned.demonstrations == 4 and len(learned.points) <= 64
    assert "# Made by: twinscope learn-path" in out.read_text()


def test_a_persons_trials_are_not_synthetic(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path / "store") as store:
        session = store.create_session("station", "browser")
        for p in _scene_demos(2, 0.001, seed=3):
            _store_trial(store, session, p, synthetic=False)
    done = run("learn-path", str(tmp_path / "store"), "--out", str(tmp_path / "a.toml"), "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["synthetic"] is False


def _one_line_error(done: subprocess.CompletedProcess[str], *fragments: str) -> None:
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("twinscope: error:")]
    assert len(lines) == 1, done.stderr
    for fragment in fragments:
        assert fragment in lines[0]


def test_bad_sources_give_one_line(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    _one_line_error(run("learn-path", str(tmp_path / "empty"), "--out", str(tmp_path / "x.toml")), "neither a trial store", "DLR logs")
    with TrialStore.open(tmp_path / "few") as store:
        _store_trial(store, store.create_session("s", "simulated"), _scene_demos(1, 0.0, seed=0)[0])
    _one_line_error(
        run("learn-path", str(tmp_path / "few"), "--out", str(tmp_path / "x.toml")), "1 follow_path demonstration", "at least 2"
    )
    with TrialStore.open(tmp_path / "b1") as store:
        session = store.create_session("s", "simulated")
        for p in _scene_demos(3, 0.0, seed=0):
            _store_trial(store, session, p, benchmark=1)
    _one_line_error(run("learn-path", str(tmp_path / "b1"), "--out", str(tmp_path / "x.toml")), "a different task", "benchmark 2")
    with TrialStore.open(tmp_path / "nan") as store:
        session = store.create_session("s", "simulated")
        demos = _scene_demos(3, 0.0, seed=0)
        demos[2][40, 0] = np.nan
        for p in demos:
            _store_trial(store, session, p)
    _one_line_error(run("learn-path", str(tmp_path / "nan"), "--out", str(tmp_path / "x.toml")), "non-finite", "index 40")
    assert not (tmp_path / "x.toml").exists()
    _one_line_error(run("learn-path", str(tmp_path / "few"), "--out", str(tmp_path / "x.toml"), "--waypoints", "65"), "--waypoints", "64")


def test_learn_path_from_the_logs(dlr_dataset: Path, tmp_path: Path) -> None:
    """Both participants (VP3, VP9): every benchmark-two trial with a whole follow_path segment, moved by its session's path offset."""
    done = run("learn-path", str(dlr_dataset), "--out", str(tmp_path / "dlr.toml"), "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    used = {d["source"] for d in result["per_demonstration"]}
    assert {"logs:VP3_spline_without_2", "logs:VP9_spline_with_1", "logs:VP9_spline_without_2"} <= used
    assert result["synthetic"] is False
    reasons = {s["source"]: s["reason"] for s in result["skipped"]}
    assert reasons["logs:VP3_spline_with_1"] == "missing gripper_pos.p"
    assert "before the end of the scene's path" in reasons["logs:VP3_spline_with_2"]  # the truncated log ends half-way
    assert "no follow_path segment" in reasons["logs:VP9_with_1"]
    # The people's mean path (docs/calibration.md#learned-path): 4-5 mm from the drawn line, further from the fixture's curve.
    assert result["rms_to_scene_path_mm"] < result["rms_to_fixture_path_mm"] < 8.0
    assert result["spread_mm"]["max"] > 3.0 * result["spread_mm"]["min"]


def test_a_benchmark_one_log_folder_is_a_different_task(dlr_dataset: Path, tmp_path: Path) -> None:
    done = run("learn-path", str(dlr_dataset / "VP9" / "VP9_with_1"), "--out", str(tmp_path / "x.toml"))
    _one_line_error(done, "a different task")


def test_the_shipped_learned_path_loads() -> None:
    learned = load_learned_path("dlr_benchmark_2")
    assert learned.task == "follow_path" and learned.synthetic is False and learned.demonstrations >= 2


def test_ten_scripted_expert_demonstrations_learn_the_scene_path_within_1_mm(tmp_path: Path) -> None:
    """Ten real unassisted expert trials of benchmark two (seeds 0-9): their mean path within 1 mm rms of the drawn path."""
    from twinscope.app.trials.trial import TrialSpec, run_and_store

    store_folder = tmp_path / "experts"
    with TrialStore.open(store_folder) as store:
        session = store.create_session("expert demonstrations", "simulated")
        for seed in range(10):
            summary = run_and_store(store, session, None, TrialSpec(benchmark=2, assist=False, trainee="expert", seed=seed))
            assert summary["outcome"] == "placed", summary["outcome"]
    out = tmp_path / "expert.toml"
    done = run("learn-path", str(store_folder), "--out", str(out), "--json")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert result["demonstrations"] == 10 and result["skipped"] == [] and result["synthetic"] is True
    assert result["rms_to_scene_path_mm"] < 1.0
    assert load_learned_path(out).synthetic is True


def test_a_demonstration_keeps_its_transport_not_the_lift_or_the_descent() -> None:
    from twinscope.app.analysis.demonstrations import Demonstration, transport

    lift = np.column_stack([np.full(20, 0.33), np.full(20, -0.38), np.linspace(0.187, 0.205, 20)])
    carry = np.column_stack([np.linspace(0.33, 0.39, 60), np.full(60, -0.38), np.full(60, 0.206)])
    descent = np.column_stack([np.full(20, 0.39), np.full(20, -0.38), np.linspace(0.205, 0.186, 20)])
    positions = np.concatenate([lift, carry, descent])
    kept = transport(Demonstration(source="test", t=np.arange(len(positions)) * 0.01, positions=positions, synthetic=True))
    assert not isinstance(kept, str)
    assert kept.positions[:, 2].min() >= 0.206 - 0.005 and len(kept.positions) >= 60
    assert kept.positions[0, 0] == pytest.approx(0.33) and kept.positions[-1, 0] == pytest.approx(0.39)
