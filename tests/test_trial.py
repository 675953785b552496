"""The trial loop and `twinscope trial`: one loop, the JSON contract, the store, bad input."""

from __future__ import annotations

import json
import multiprocessing
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from tests.test_project import _twinscope
from twinscope.app.trials.store import FinishedTrial, TrialRecording, TrialStore
from twinscope.app.trials.trial import SERIES_COLUMNS, TrialLoop, TrialSpec, run_and_store, skill_metrics, trial_row
from twinscope.twin.errors import UnknownNameError
from twinscope.twin.spatial import rotation_from_quat_wxyz

CONTRACT = [
    "trial_id",
    "benchmark",
    "assist",
    "trainee",
    "seed",
    "scene",
    "outcome",
    "success",
    "duration_s",
    "states",
    "skills",
    "failures",
    "clutch_count",
    "rcm_error_max_mm",
    "tcp_error_max_mm",
    "max_rendered_force_N",
    "tcp_path_length_m",
    "workload",
    "sim_time_s",
    "wall_time_s",
    "ticks",
    "tick_us_p50",
    "tick_us_p99",
]


def test_a_short_trial_runs_the_whole_loop_and_records_it(tmp_path: Path) -> None:
    spec = TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=3, time_limit_s=4.0)
    loop = TrialLoop(spec)
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("test", "simulated")
        with store.begin_trial(
            session,
            None,
            benchmark=2,
            assist=True,
            trainee="intermediate",
            seed=3,
            scene="dlr",
            trial_index=None,
            synthetic=True,
            columns=SERIES_COLUMNS,
        ) as handle:
            summary = loop.run(handle)
            handle.finish(summary["outcome"], summary, {"rcm_error_max_mm": summary["rcm_error_max_mm"]})
        series = store.series(handle.trial_id)
    assert summary["outcome"] == "timeout" and summary["ticks"] == 4000
    assert summary["states"][0][0] == "init_state"
    assert summary["rcm_error_max_mm"] < 0.05
    assert summary["max_rendered_force_N"] <= 12.0 + 1e-9
    assert set(summary["skills"]) == {"pick", "follow_path", "place"}
    assert summary["workload_synthetic"] and summary["synthetic"]
    assert len(series["t"]) == 1000  # every 4th tick
    assert series["tcp_pose"].shape == (1000, 7)
    assert set(series["sct_state"]) <= {"init_state", "start_state", "close_to_ring", "x_y_perfectly_over_ring", "valid_grasp_position"}


def test_the_same_spec_gives_the_same_trial() -> None:
    spec = TrialSpec(benchmark=1, assist=False, trainee="novice", seed=5, time_limit_s=2.0)
    first, second = TrialLoop(spec).run(), TrialLoop(spec).run()
    for volatile in ("wall_time_s", "tick_us_p50", "tick_us_p99"):
        first.pop(volatile), second.pop(volatile)
    assert first == second


def _run_in_memory(spec: TrialSpec) -> FinishedTrial:
    """A trial as a worker runs it: recorded away from any store, sealed, returned (pickled to the caller)."""
    recording = TrialRecording(SERIES_COLUMNS)
    summary = TrialLoop(spec).run(recording)
    return recording.seal(summary["outcome"], summary, skill_metrics(summary))


def test_a_trial_run_in_another_process_and_added_equals_one_run_and_stored_here(tmp_path: Path) -> None:
    spec = TrialSpec(benchmark=1, assist=True, trainee="novice", seed=2, time_limit_s=2.0)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        finished = pool.apply(_run_in_memory, (spec,))
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("test", "simulated")
        here = run_and_store(store, session, None, spec)["trial_id"]
        row = trial_row(spec, trial_index=None, synthetic=True)
        there = store.add_finished(session, None, row, finished, key="novice/2")
        assert there is not None
        local, remote = store.trial(here), store.trial(there)
        assert remote.outcome == local.outcome and remote.n_rows == local.n_rows == 500
        assert local.summary is not None and remote.summary is not None
        for volatile in ("wall_time_s", "tick_us_p50", "tick_us_p99"):
            local.summary.pop(volatile), remote.summary.pop(volatile)
        assert remote.summary == local.summary
        local_series, remote_series = store.series(here), store.series(there)
        assert list(remote_series) == [column.name for column in SERIES_COLUMNS]
        for name, values in local_series.items():
            assert remote_series[name].tobytes() == values.tobytes(), name
        assert store.events(there) == store.events(here) and store.metrics(there) == store.metrics(here)


def test_unknown_names_list_the_valid_choices() -> None:
    with pytest.raises(UnknownNameError, match=r"unknown trainee 'surgeon'; valid trainees are: .*novice"):
        TrialSpec(benchmark=1, assist=True, trainee="surgeon", seed=0)
    with pytest.raises(UnknownNameError, match="unknown scene 'or'; valid scenes are: dlr, peg_transfer"):
        TrialSpec(benchmark=1, assist=True, trainee="novice", seed=0, scene="or")
    with pytest.raises(UnknownNameError, match=r"unknown benchmark '3'; valid benchmarks are: 1, 2 \(of SCT set dlr\)"):
        TrialSpec(benchmark=3, assist=True, trainee="novice", seed=0)
    with pytest.raises(UnknownNameError, match=r"unknown benchmark '2'; valid benchmarks are: 1 \(of SCT set peg_transfer\)"):
        TrialSpec(benchmark=2, assist=True, trainee="novice", seed=0, scene="peg_transfer")


def test_trial_command_prints_the_contract_fields(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            *_twinscope(),
            "trial",
            "--benchmark",
            "1",
            "--assist",
            "off",
            "--trainee",
            "expert",
            "--seed",
            "1",
            "--store",
            str(tmp_path / "store"),
            "--time-limit",
            "2",
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    summary = json.loads(out.stdout)
    for key in CONTRACT:
        assert key in summary, key
    assert summary["outcome"] == "timeout"


def test_trial_command_rejects_an_unknown_trainee_in_one_line(tmp_path: Path) -> None:
    out = subprocess.run(
        [
            *_twinscope(),
            "trial",
            "--benchmark",
            "1",
            "--assist",
            "on",
            "--trainee",
            "surgeon",
            "--seed",
            "0",
            "--store",
            str(tmp_path / "store"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1].startswith("twinscope: error: unknown trainee 'surgeon'")


def _trial_command(store: Path, seed: int, time_limit: float) -> list[str]:
    return [*_twinscope(), "trial", "--benchmark", "2", "--assist", "on", "--trainee", "intermediate", "--seed", str(seed),
            "--store", str(store), "--time-limit", str(time_limit), "--json"]  # fmt: skip


def test_the_same_command_prints_the_same_trial(tmp_path: Path) -> None:
    runs = [
        json.loads(
            subprocess.run(_trial_command(tmp_path / "store", 7, 3.0), capture_output=True, text=True, timeout=300, check=True).stdout
        )
        for _ in range(2)
    ]
    for run in runs:
        for volatile in ("trial_id", "wall_time_s", "tick_us_p50", "tick_us_p99"):
            run.pop(volatile)
    assert runs[0] == runs[1]


def test_a_killed_trial_command_leaves_earlier_trials_whole(tmp_path: Path) -> None:
    store_dir = tmp_path / "store"
    done = json.loads(subprocess.run(_trial_command(store_dir, 1, 1.0), capture_output=True, text=True, timeout=300, check=True).stdout)
    doomed = subprocess.Popen(_trial_command(store_dir, 2, 120.0), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:  # until the doomed trial is being recorded
            with TrialStore.open(store_dir) as store:
                if len(store.trials(status=None)) == 2:
                    break
            time.sleep(0.2)
        time.sleep(1.0)
    finally:
        doomed.send_signal(signal.SIGKILL)
        doomed.wait(timeout=60)
    with TrialStore.open(store_dir) as store:
        assert store.integrity_check()
        whole, killed = store.trials(status=None)
        assert killed.status == "incomplete" and killed.seed == 2 and killed.outcome is None
        assert whole.trial_id == done["trial_id"] and whole.status == "complete"
        assert whole.summary is not None and whole.summary["ticks"] == done["ticks"] == 1000
        assert len(store.series(whole.trial_id)["t"]) == 250


class _RecordedTcp:
    """Replays a recorded trial's TCP poses and gripper angles (the 250 Hz series), held between rows."""

    def __init__(self, series: dict[str, np.ndarray]) -> None:
        self.t, self.pose, self.gripper = series["t"], series["tcp_pose"], series["gripper_angle"]

    def command(self, t: float) -> tuple[np.ndarray, float]:
        row = min(int(np.searchsorted(self.t, t - 1e-9)), len(self.t) - 1)
        T = np.eye(4)
        T[:3, :3] = rotation_from_quat_wxyz(self.pose[row, 3:])
        T[:3, 3] = self.pose[row, :3]
        return T, float(self.gripper[row])


def test_a_tcp_source_drives_the_twin_without_device_or_operator(tmp_path: Path) -> None:
    spec = TrialSpec(benchmark=2, assist=False, trainee="expert", seed=4, time_limit_s=6.0)
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("test", "simulated")
        with store.begin_trial(
            session,
            None,
            benchmark=2,
            assist=False,
            trainee="expert",
            seed=4,
            scene="dlr",
            trial_index=None,
            synthetic=True,
            columns=SERIES_COLUMNS,
        ) as handle:
            scripted = TrialLoop(spec).run(handle)
            handle.finish(scripted["outcome"], scripted, {})
        series = store.series(handle.trial_id)
    replay_spec = TrialSpec(benchmark=2, assist=False, trainee="log", seed=4, time_limit_s=6.0, operator="replay")
    replay = TrialLoop(replay_spec, tcp_source=_RecordedTcp(series))
    replayed = replay.run()
    assert replay.device is None and replay.device_state.T_device_handle[:3, 3] == pytest.approx(np.zeros(3))  # nobody touched the handle
    assert replayed["device_backend"] == "replay"
    assert not replayed["synthetic"] and replayed["clutch_count"] == 0
    assert [state for state, _ in replayed["states"]] == [state for state, _ in scripted["states"]]
    assert replayed["tcp_path_length_m"] == pytest.approx(scripted["tcp_path_length_m"], rel=0.05)


def test_the_path_deviation_is_the_tcp_from_the_fixture_curve_while_a_path_fixture_acts(tmp_path: Path) -> None:
    """Recomputed from the stored series (TCP in transition_with_spline, every log-rate sample's nearest point on a
    densely sampled fixture curve), and smaller when the fixture is rendered; none on benchmark one."""
    from scipy.spatial import cKDTree

    from twinscope.scope.parametrize import fixture_curve
    from twinscope.twin.scene import load_scene

    curve = fixture_curve(load_scene("dlr")).points(np.linspace(0.0, 1.0, 40001))
    deviations = {}
    with TrialStore.open(tmp_path / "store") as store:
        session = store.create_session("pair", "simulated")
        for assist in (False, True):
            summary = run_and_store(store, session, None, TrialSpec(benchmark=2, assist=assist, trainee="novice", seed=0))
            series = store.series(summary["trial_id"])
            inside = np.array([state == "transition_with_spline" for state in series["sct_state"]])
            distance = cKDTree(curve).query(np.asarray(series["tcp_pose"])[inside, :3])[0]
            recomputed = float(np.sqrt(np.mean(distance**2)) * 1e3)  # the series' 250 Hz rows, not the log rate: close, not equal
            assert summary["path_deviation_rms_mm"] == pytest.approx(recomputed, rel=0.05)
            deviations[assist] = summary["path_deviation_rms_mm"]
    assert deviations[True] < 0.7 * deviations[False]
    assert TrialLoop(TrialSpec(benchmark=1, assist=True, trainee="novice", seed=0, time_limit_s=5.0)).run()["path_deviation_rms_mm"] is None
