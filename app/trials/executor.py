"""The one executor of studies and sweeps: trials on a Dask cluster, stored by the driver alone.

Use: ``with Executor(scheduler=None, workers=None) as executor: executor.run(jobs, store, session_id)``.
Without a scheduler address it starts an embedded ``distributed.LocalCluster`` of worker processes
(one thread each: a trial is single-threaded Python with PyBullet inside); with one
(``tcp://HOST:PORT``) it runs on that cluster, which may span machines (README: cluster set-up).

What it guarantees:

- Workers return each trial whole (summary, metrics, events and the encoded series:
  :class:`~twinscope.app.trials.store.FinishedTrial`); only this process writes the store, so no
  shared filesystem is needed.
- Each :class:`TrialJob` has a key derived from the run and the trial's spec and seed
  (:func:`job_key`); a job whose key already has a final trial in the session is skipped (resume
  after a crash or a stop), and the store refuses a second final trial of one key.
- A worker lost mid-trial: Dask runs the trial again on another worker; its one result is stored once.
  A trial that raises (or whose workers die :data:`ALLOWED_FAILURES` times) is stored as failed
  with its reason.
- On SIGINT / SIGTERM (:func:`stops.install` in this process) the running trials are told to stop
  through a Dask event, end ``aborted`` and are stored so; trials not yet started are left for the
  resume. Worker processes of the embedded cluster ignore the terminal's Ctrl-C (:mod:`.dask_setup`).
- Results do not depend on the number of workers or on the cluster: a trial is a function of its spec.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import threading
import time
from collections.abc import Mapping, Sequence
from contextlib import suppress
from dataclasses import asdict, dataclass, field
from typing import Any, TextIO

from twinscope.app import stops
from twinscope.app.trials.store import FinishedTrial, TrialRecording, TrialRow, TrialStore
from twinscope.app.trials.trial import SERIES_COLUMNS, TrialLoop, TrialSpec, skill_metrics, trial_row
from twinscope.twin.errors import TwinscopeError

__all__ = [
    "ALLOWED_FAILURES",
    "Executor",
    "ExecutorError",
    "JobResult",
    "ProgressBar",
    "RunResult",
    "TrialJob",
    "job_key",
    "overhead_fraction",
    "run_job",
]

ALLOWED_FAILURES = 3  # a trial whose worker dies this many times more is stored as failed (Dask's allowed-failures)
CONNECT_TIMEOUT_S = 10.0  # [s] to reach a scheduler given by address
POLL_S = 0.2  # [s] the driver's wait for results between checks of the stop flag and the progress line
STOP_GRACE_S = 30.0  # [s] after a stop, the running trials' time to end aborted and come back; then they are left
STOP_CHECK_S = 0.1  # [s] how often a running trial's worker looks at the run's stop event


class ExecutorError(TwinscopeError):
    """The cluster cannot be reached or started, or a run's jobs cannot be run."""


@dataclass(frozen=True, kw_only=True)
class TrialJob:
    """One trial to run: its spec, where it belongs in the session, and what its stored summary adds."""

    key: str
    spec: TrialSpec
    subject: str | None = None  # the name of a subject of the session
    trial_index: int | None = None  # 1-based position in a protocol
    extra: Mapping[str, Any] = field(default_factory=dict)  # fields added to the stored summary

    @property
    def row(self) -> TrialRow:
        return trial_row(self.spec, trial_index=self.trial_index, synthetic=True)


def job_key(run_key: str, spec: TrialSpec, **labels: object) -> str:
    """A trial's key: a hash of its run's key, its whole spec (seed included) and its labels in the run."""
    payload = json.dumps({"run": run_key, "spec": asdict(spec), "labels": labels}, sort_keys=True, default=str)
    return "trial-" + hashlib.sha256(payload.encode()).hexdigest()[:40]


@dataclass(frozen=True, kw_only=True)
class JobResult:
    """What a worker sends back for one job; `finished` is None when the run was stopped before the trial began."""

    key: str
    finished: FinishedTrial | None
    worker: str  # the worker's address
    started_unix_s: float  # the worker's clock
    compute_s: float  # the trial's time on the worker, set-up included [s]


def _stop_event_name(run_id: str) -> str:
    """The name of a run's stop event; a Dask variable of the same name holds the stop's reason (``stopped by SIGINT``)."""
    return f"twinscope-stop-{run_id}"


class _StopWatch:
    """In a worker: watches the run's stop event from a thread, so the trial's loop reads only a local value."""

    def __init__(self, event_name: str) -> None:
        from distributed import Event, Variable, get_client

        client = get_client()  # the worker's client: usable from the watching thread
        self._event = Event(event_name, client=client)
        self._reason_variable = Variable(event_name, client=client)
        self._reason: str | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="twinscope-stop-watch", daemon=True)

    def _watch(self) -> None:
        while not self._done.is_set():
            try:
                if self._event.wait(timeout=STOP_CHECK_S):
                    self._reason = str(self._reason_variable.get(timeout=STOP_CHECK_S))
                    return
            except (OSError, TimeoutError):  # the scheduler briefly unreachable: look again
                self._done.wait(STOP_CHECK_S)

    def stopped_now(self) -> bool:
        """Whether the run is stopped, asked of the scheduler now."""
        return bool(self._event.is_set())

    def reason(self) -> str | None:
        return self._reason

    def __enter__(self) -> _StopWatch:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._done.set()
        self._thread.join(timeout=1.0)


def run_job(job: TrialJob, stop_event: str | None = None) -> JobResult:
    """Worker: run one job's trial, recorded in memory, and return it whole."""
    from distributed import get_worker

    try:
        worker = get_worker().address
    except ValueError:  # not in a worker (a direct call)
        worker = f"local-{os.getpid()}"
    started = time.time()
    clock = time.perf_counter()
    finished: FinishedTrial | None
    if stop_event is None:
        finished = _run_trial(job, None)
    else:
        with _StopWatch(stop_event) as watch:
            finished = None if watch.stopped_now() else _run_trial(job, watch.reason)
    return JobResult(key=job.key, finished=finished, worker=worker, started_unix_s=started, compute_s=time.perf_counter() - clock)


def _run_trial(job: TrialJob, stop: Any) -> FinishedTrial:
    loop = TrialLoop(job.spec)
    recording = TrialRecording(SERIES_COLUMNS)
    summary = {**loop.run(recording, stop=stop), **job.extra}
    return recording.seal(summary["outcome"], summary, skill_metrics(summary))


class ProgressBar:
    """Plain-text progress on a terminal stream: trials done / total, running, failed, elapsed time, ETA."""

    def __init__(self, total: int, stream: TextIO, *, skipped: int = 0, width: int = 30) -> None:
        self.total = total
        self.skipped = skipped
        self.stream = stream
        self.width = width
        self.start = time.monotonic()
        self._redraw = stream.isatty()
        self._last_line = ""
        self.update(0)

    @staticmethod
    def _clock(seconds: float) -> str:
        minutes, secs = divmod(round(seconds), 60)
        return f"{minutes}m{secs:02d}s"

    def update(self, done: int, *, running: int = 0, failed: int = 0) -> None:
        """Draw the line (on a terminal in place; elsewhere a new line, only when it changed)."""
        elapsed = time.monotonic() - self.start
        filled = self.width * (self.skipped + done) // max(self.total, 1)
        remaining = self.total - self.skipped - done
        eta = self._clock(elapsed / done * remaining) if done else "?"
        stored = f" ({self.skipped} stored before)" if self.skipped else ""
        line = (
            f"[{'#' * filled}{'.' * (self.width - filled)}] {self.skipped + done}/{self.total} trials{stored}, "
            f"{running} running, {failed} failed, {self._clock(elapsed)} elapsed, ETA {eta}"
        )
        if self._redraw:
            self.stream.write("\r" + line)
        elif line.split(", ")[:3] != self._last_line.split(", ")[:3]:
            self.stream.write(line + "\n")
        self._last_line = line
        self.stream.flush()

    def close(self) -> None:
        if self._redraw:
            self.stream.write("\n")
            self.stream.flush()


@dataclass(frozen=True, kw_only=True)
class RunResult:
    session_id: int
    trials: int  # jobs in the run
    skipped: int  # already stored (final) before this run
    outcomes: dict[str, int]  # outcome -> trials stored by this run
    failed: tuple[str, ...]  # trials stored as failed, in words
    duplicates: int  # results the store refused because their key was already final (0 unless something reran)
    wall_time_s: float
    stopped: stops.Stop | None = None  # the stop that ended the run early (None: it ran to its end)
    aborted_by_stop: int = 0  # trials running at the stop, stored as aborted
    not_started: int = 0  # trials the stop left for the resume
    results: tuple[JobResult, ...] = ()  # each stored trial's worker-side figures (the benches read them)

    @property
    def stored(self) -> int:
        return sum(self.outcomes.values()) + len(self.failed)


def _start_quiet_resource_tracker() -> None:
    """multiprocessing's resource tracker started with its stderr on /dev/null. A stopped command ends at once
    (os._exit, the workers end with it), and the tracker then unlinks the embedded cluster's queues, which is right,
    and warns of each on the user's terminal, which is noise after a Ctrl-C."""
    from multiprocessing import resource_tracker

    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        resource_tracker.ensure_running()  # a no-op when it runs already
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


class Executor:
    """A Dask client on an embedded LocalCluster (``scheduler=None``) or on the cluster at `scheduler`."""

    def __init__(self, *, scheduler: str | None = None, workers: int | None = None, dashboard: str = "127.0.0.1:0") -> None:
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ExecutorError(f"--workers must be a positive integer, got {workers!r}")
        if scheduler is not None and workers is not None:
            raise ExecutorError("--workers sizes the embedded cluster; with --scheduler the cluster's own workers run the trials")
        self.scheduler = scheduler
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self.dashboard = dashboard
        self._cluster: Any = None
        self._client: Any = None

    def __enter__(self) -> Executor:
        import dask
        from distributed import Client, LocalCluster

        dask.config.set(
            {
                "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
                "distributed.worker.profile.enabled": False,  # its sampling of the trial thread every 10 ms costs the trial
                "distributed.admin.system-monitor.gil.enabled": False,
            }
        )
        quiet = logging.ERROR
        if self.scheduler is None:
            _start_quiet_resource_tracker()
            self._cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=self.dashboard,
                silence_logs=quiet,
                preload=["twinscope.app.trials.dask_setup"],
            )
            self._client = Client(self._cluster)
        else:
            for name in ("distributed", "distributed.client", "distributed.comm"):
                logging.getLogger(name).setLevel(quiet)
            try:
                self._client = Client(self.scheduler, timeout=CONNECT_TIMEOUT_S)
            except (OSError, TimeoutError, ValueError) as exc:
                raise ExecutorError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}") from None
        return self

    def __exit__(self, *_: object) -> None:
        if stops.received() is not None:
            return  # the stopped command ends its process now; the kernel ends the embedded cluster's workers with it (dask_setup)
        with suppress(Exception):
            if self._client is not None:
                self._client.close(timeout=10)
        with suppress(Exception):
            if self._cluster is not None:
                self._cluster.close(timeout=10)

    @property
    def client(self) -> Any:
        if self._client is None:
            raise ExecutorError("the executor is not started: use it as a context manager")
        return self._client

    @property
    def dashboard_link(self) -> str | None:
        with suppress(Exception):
            return str(self.client.dashboard_link)
        return None

    @property
    def threads(self) -> int:
        """Worker threads of the cluster now (a trial per thread at a time)."""
        return max(1, sum(self.client.nthreads().values()))

    def describe(self) -> str:
        where = "an embedded local cluster" if self.scheduler is None else f"the Dask cluster at {self.scheduler}"
        dashboard = self.dashboard_link
        return f"{where}, {self.threads} worker threads" + (f"; dashboard {dashboard}" if dashboard else "")

    def run(
        self,
        jobs: Sequence[TrialJob],
        store: TrialStore,
        session_id: int,
        *,
        subject_ids: Mapping[str, int] | None = None,
        progress: TextIO | None = None,
    ) -> RunResult:
        """Run the jobs not yet final in `session_id` and store each as it comes back (see the module's guarantees)."""
        from distributed import Event, Variable

        start = time.monotonic()
        keys = [job.key for job in jobs]
        if len(set(keys)) != len(keys):
            raise ExecutorError("two jobs of one run have the same key; each trial needs its own")
        final = {key for key, state in store.keyed(session_id).items() if state == "final"}
        queue = [job for job in jobs if job.key not in final]
        queue.reverse()  # pop() from the end takes them in the given order
        skipped = len(jobs) - len(queue)
        by_key = {job.key: job for job in queue}
        subject_ids = subject_ids or {}
        client = self.client
        run_id = hashlib.sha256(f"{session_id}-{os.getpid()}-{time.time_ns()}".encode()).hexdigest()[:16]
        stop_event = Event(_stop_event_name(run_id), client=client)
        stop_reason = Variable(_stop_event_name(run_id), client=client)
        outcomes: dict[str, int] = {}
        failed: list[str] = []
        results: list[JobResult] = []
        duplicates = aborted_by_stop = 0
        in_flight: dict[Any, str] = {}  # future -> key
        window = 2 * self.threads + 2  # futures in flight: enough to keep every worker fed, few enough to bound memory
        bar = ProgressBar(len(jobs), progress, skipped=skipped) if progress is not None else None
        stop: stops.Stop | None = None

        def store_one(future: Any) -> None:
            nonlocal duplicates, aborted_by_stop
            key = in_flight.pop(future)
            job = by_key[key]
            subject_id = subject_ids.get(job.subject) if job.subject is not None else None
            if future.status == "finished":
                result: JobResult = future.result()
                if result.finished is None:  # stopped before it began: left for the resume
                    return
                trial_id = store.add_finished(session_id, subject_id, job.row, result.finished, key=key)
                if trial_id is None:
                    duplicates += 1
                    return
                outcomes[result.finished.outcome] = outcomes.get(result.finished.outcome, 0) + 1
                if stop is not None and result.finished.outcome == "aborted":
                    aborted_by_stop += 1
                results.append(result)
            elif future.status == "error":  # it raised, or its workers died ALLOWED_FAILURES + 1 times
                error = future.exception()
                reason = f"{type(error).__name__}: {error}"
                store.add_failed(session_id, subject_id, job.row, key=key, reason=reason)
                failed.append(f"{_job_name(job)}: {reason}")
            future.release()

        def running() -> int:
            with suppress(Exception):  # the scheduler's count of trials on workers, at most one per thread
                return min(sum(len(keys) for keys in client.processing().values()), self.threads)
            return 0

        try:
            with stops.polled():
                while (queue or in_flight) and stop is None:
                    while queue and len(in_flight) < window:
                        job = queue.pop()
                        future = client.submit(run_job, job, _stop_event_name(run_id), key=job.key, pure=False)
                        in_flight[future] = job.key
                    for future in _finished(in_flight):
                        store_one(future)
                    if bar is not None:
                        bar.update(len(results) + len(failed) + duplicates, running=running(), failed=len(failed))
                    stop = stops.received()
                if stop is not None:
                    stop_reason.set(stops.reason())
                    stop_event.set()
                    deadline = time.monotonic() + STOP_GRACE_S
                    while in_flight and time.monotonic() < deadline:
                        for future in _finished(in_flight):
                            store_one(future)
        finally:
            if bar is not None:
                bar.close()
            if in_flight:
                with suppress(Exception):
                    client.cancel(list(in_flight))
            with suppress(Exception):
                stop_event.clear()
                stop_reason.delete()
        stored = sum(outcomes.values()) + len(failed) + duplicates
        return RunResult(
            session_id=session_id,
            trials=len(jobs),
            skipped=skipped,
            outcomes=outcomes,
            failed=tuple(failed),
            duplicates=duplicates,
            wall_time_s=time.monotonic() - start,
            stopped=stop,
            aborted_by_stop=aborted_by_stop,
            not_started=len(jobs) - skipped - stored,
            results=tuple(results),
        )


def _finished(futures: Mapping[Any, str]) -> list[Any]:
    """The futures done within POLL_S (none: an empty list)."""
    from distributed import wait

    try:
        done, _ = wait(list(futures), timeout=POLL_S, return_when="FIRST_COMPLETED")
    except TimeoutError:
        return []
    return list(done)


def _job_name(job: TrialJob) -> str:
    who = job.subject or job.spec.trainee
    index = f" trial {job.trial_index}" if job.trial_index is not None else ""
    return f"{who} benchmark {job.spec.benchmark}{index} seed {job.spec.seed}"


def overhead_fraction(results: Sequence[JobResult], start_unix_s: float) -> float:
    """Scheduling and transfer time over trial time: per worker, its span from the run's start to its last
    trial's end less its trials' time, summed, over the trials' time (the tail, when no trial is left, is not counted)."""
    spans: dict[str, tuple[float, float]] = {}
    for result in results:
        end = result.started_unix_s + result.compute_s
        last, busy = spans.get(result.worker, (start_unix_s, 0.0))
        spans[result.worker] = (max(last, end), busy + result.compute_s)
    busy_total = sum(busy for _, busy in spans.values())
    idle = sum(max(0.0, last - start_unix_s - busy) for last, busy in spans.values())
    return idle / busy_total if busy_total > 0 else math.nan
