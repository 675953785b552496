"""The sweep executor on an embedded Dask cluster: throughput on 1 and 2 workers, driver memory, overhead, exactly once.

Three runs of short scripted trials (benchmark two, intermediate, assistance on, ``TRIAL_S`` of
simulated time each, seeds 0, 1, ...) into throwaway stores, each after a warm-up trial per worker
(a whole trial: every numba kernel compiled or loaded; not counted):

1. one worker, ``TRIALS_1`` trials: ``trials_per_s_1_worker``;
2. two workers, ``TRIALS_2`` trials: ``trials_per_s_2_workers``, ``scaling_efficiency`` (the rate on
   two over twice the rate on one), ``driver_rss_growth_mib`` (this process, which also hosts the
   scheduler: the largest resident set during the run less the one at its start) and
   ``overhead_fraction`` (:func:`~twinscope.app.trials.executor.overhead_fraction`: the workers' time
   not spent in a trial, up to their last trial, over the trials' time);
3. two workers, ``TRIALS_KILL`` trials, one worker process killed (SIGKILL) mid-trial once
   ``KILL_AFTER`` trials are stored: ``exactly_once`` is true when every trial is stored once, final,
   and each summary equals the one run 2 stored for the same seed (the timing fields aside).
"""

from __future__ import annotations

import json
import os
import signal
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from twinscope.app.bench.soak import rss_mib
from twinscope.app.trials.executor import Executor, RunResult, TrialJob, job_key, overhead_fraction
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import WARM_UP, TrialSpec

TRIAL_S = 4.0  # simulated time per trial [s]
TRIALS_1 = 60
TRIALS_2 = 500
TRIALS_KILL = 24
KILL_AFTER = 6
VOLATILE = ("wall_time_s", "tick_us_p50", "tick_us_p99")  # a summary's timing fields: they differ run to run


def _jobs(count: int, first_seed: int = 0) -> list[TrialJob]:
    specs = [
        TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=seed, time_limit_s=TRIAL_S)
        for seed in range(first_seed, first_seed + count)
    ]
    return [TrialJob(key=job_key("bench-sweep", spec), spec=spec) for spec in specs]


def _warm(executor: Executor, store: TrialStore, session_id: int) -> None:
    """A whole trial per worker before the clock starts: every kernel compiled or loaded from numba's cache in each."""
    specs = [replace(WARM_UP, seed=10**6 + n) for n in range(executor.threads)]
    executor.run([TrialJob(key=job_key("bench-sweep-warm-up", spec), spec=spec) for spec in specs], store, session_id)


def _timed(
    workers: int, jobs: list[TrialJob], *, watch_memory: bool = False, kill_after: int | None = None
) -> tuple[RunResult, float, float, dict[int, Any], bool]:
    """Run `jobs` on a fresh embedded cluster: the result, the run's start (unix), the driver's RSS growth,
    the stored trials by seed, whether a worker was killed."""
    with (
        tempfile.TemporaryDirectory(prefix="twinscope-bench-sweep-") as folder,
        Executor(workers=workers) as executor,
        TrialStore.open(Path(folder)) as store,
    ):
        session_id = store.create_session("bench sweep", "simulated")
        _warm(executor, store, session_id)
        warm_ids = {record.trial_id for record in store.trials(session_id=session_id)}
        done = threading.Event()
        killed = threading.Event()
        peak = [rss_mib(os.getpid())]

        def sample() -> None:
            while not done.wait(0.5):
                peak[0] = max(peak[0], rss_mib(os.getpid()))

        def kill_one() -> None:
            pid = next(iter(executor.client.run(os.getpid).values()))
            with TrialStore.open(Path(folder)) as reader:
                while not done.wait(0.05):
                    if len(reader.trials(session_id=session_id)) - len(warm_ids) >= (kill_after or 0):
                        os.kill(pid, signal.SIGKILL)
                        killed.set()
                        return

        rss_start = peak[0]
        threads = [threading.Thread(target=sample, daemon=True)] if watch_memory else []
        threads += [threading.Thread(target=kill_one, daemon=True)] if kill_after is not None else []
        for thread in threads:
            thread.start()
        start = time.time()
        try:
            result = executor.run(jobs, store, session_id)
        finally:
            done.set()
            for thread in threads:
                thread.join()
        records = [r for r in store.trials(session_id=session_id, status=None) if r.trial_id not in warm_ids]
        summaries: dict[int, Any] = {}
        for record in records:
            assert record.summary is not None
            summaries.setdefault(int(record.summary["seed"]), []).append(record)
    return result, start, peak[0] - rss_start, summaries, killed.is_set()


def _plain(summary: dict[str, Any]) -> str:
    return json.dumps({k: v for k, v in summary.items() if k not in VOLATILE}, sort_keys=True)


def run() -> dict[str, Any]:
    one, _, _, _, _ = _timed(1, _jobs(TRIALS_1))
    two, start, growth, stored, _ = _timed(2, _jobs(TRIALS_2), watch_memory=True)
    killed, _, _, again, was_killed = _timed(2, _jobs(TRIALS_KILL), kill_after=KILL_AFTER)
    first = {job.key for job in _jobs(TRIALS_1)}  # the seeds both runs ran: their trials' time on a worker, alone and side by side
    compute_1, compute_2 = ([r.compute_s for r in run.results if r.key in first] for run in (one, two))
    rate_1 = TRIALS_1 / one.wall_time_s
    rate_2 = TRIALS_2 / two.wall_time_s
    once = (
        was_killed
        and killed.stored == TRIALS_KILL
        and killed.duplicates == 0
        and not killed.failed
        and sorted(again) == list(range(TRIALS_KILL))
        and all(len(records) == 1 and records[0].status == "complete" for records in again.values())
        and all(_plain(again[seed][0].summary) == _plain(stored[seed][0].summary) for seed in again)
    )
    return {
        "trial_sim_s": TRIAL_S,
        "trials_1_worker": TRIALS_1,
        "trials_2_workers": TRIALS_2,
        "trials_per_s_1_worker": rate_1,
        "trials_per_s_2_workers": rate_2,
        "scaling_efficiency": rate_2 / (2.0 * rate_1),
        "trial_s_1_worker": sum(compute_1) / len(compute_1),  # the same seeds' mean time on a worker
        "trial_s_2_workers": sum(compute_2) / len(compute_2),
        "driver_rss_growth_mib": growth,
        "overhead_fraction": overhead_fraction(two.results, start),
        "exactly_once": once,
        "kill_run_stored": killed.stored,
        "kill_run_trials": TRIALS_KILL,
        "kill_run_workers_seen": len({result.worker for result in killed.results}),  # 3: the killed one's replacement ran trials too
        "load_1min": os.getloadavg()[0],
    }
