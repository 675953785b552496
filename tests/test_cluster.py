"""A sweep on a real multi-process Dask cluster started through Dask's own command line (issue 22): a scheduler and two
worker processes on localhost; one worker killed mid-trial; every trial stored exactly once, equal to a local run's."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from tests.test_project import _twinscope
from tests.test_stops import _Command, _running_on_workers
from twinscope.app.trials.store import TrialStore

DASK = Path(sys.executable).parent / "dask"
VOLATILE = ("wall_time_s", "tick_us_p50", "tick_us_p99")
SPEC = """
name = "cluster"
benchmark = 2
trainees = ["intermediate"]
seeds = 3
time_limit_s = 8.0

[grid."follow_path.path_guide.stiffness"]
values = [1000.0, 3000.0]
"""


def _start(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([str(DASK), *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_for(ready: Any, what: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not ready():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.1)


def _final(store: Path) -> dict[str, dict[str, Any]]:
    """Each key's trial summary, the timing fields aside; fails if a key has more than one trial or a trial is not final."""
    with TrialStore.open(store) as opened:
        records = opened.trials(status=None)
    keys = [record.trial_key for record in records]
    assert len(keys) == len(set(keys)), "a trial stored twice"
    assert all(record.status == "complete" and record.outcome != "aborted" for record in records)
    return {str(r.trial_key): {k: v for k, v in (r.summary or {}).items() if k not in VOLATILE} for r in records}


@pytest.fixture
def cluster(tmp_path: Path) -> Any:
    """A scheduler and two single-threaded workers without nannies (a killed worker stays dead), through `dask`'s command line."""
    scheduler_file = tmp_path / "scheduler.json"
    processes = [
        _start(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)
        )
    ]
    try:
        _wait_for(scheduler_file.exists, "scheduler file")
        address = json.loads(scheduler_file.read_text())["address"]
        for name in ("w1", "w2"):
            processes.append(
                _start("worker", address, "--name", name, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1", "--no-dashboard")
            )
        yield address, processes[1:]
    finally:
        for process in processes:
            if process.poll() is None:
                process.terminate()
        for process in processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


def test_a_sweep_on_a_cluster_survives_a_killed_worker_and_equals_a_local_run(tmp_path: Path, cluster: Any) -> None:
    address, workers = cluster
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC)
    on_cluster = tmp_path / "cluster-store"
    command = _Command("sweep", str(spec), "--store", str(on_cluster), "--scheduler", address)
    command.wait_for(_running_on_workers(command, 2), "two trials running on the cluster")
    time.sleep(5.0)  # past the workers' start and the trials' set-up (seconds under load), into their ticks
    workers[0].send_signal(signal.SIGKILL)
    assert command.process.wait(timeout=600) == 0, command.output()
    assert f"the Dask cluster at {address}, 2 worker threads" in command.output()
    assert "6 trials of 2 cells (6 timeout)" in command.output()
    assert (
        workers[0].wait(timeout=30) is not None and workers[1].poll() is None
    )  # killed (on a fast machine, perhaps after the sweep's end)
    local = tmp_path / "local-store"
    done = subprocess.run(
        [*_twinscope(), "sweep", str(spec), "--store", str(local), "--workers", "1"], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    remote, here = _final(on_cluster), _final(local)
    assert len(remote) == 6 and remote == here
