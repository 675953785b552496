"""Clean stops (issue 21): SIGINT and SIGTERM to `trial` (scripted and live), `study`, `serve`, `replay` and `device-sim`, each a real
process, sent while it really works (a trial running in its store, the station's address printed).
It ends within 2 s with one line and exit code 130 / 143, no traceback, no process of it left; the
store opens and holds the running trial stored as aborted, with its series; the next run works.
And every numeric option out of its range is one line and exit code 2 before anything runs.
"""

from __future__ import annotations

import re
import signal
import sqlite3
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.trials.store import DATABASE_NAME, TrialStore

STOP_WITHIN_S = 2.0  # the bound, from the signal to the process's end
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}  # 128 + the signal's number, as a shell reports it


class _Command:
    """A twinscope command as a process; its output lines (stdout and stderr) with the time each was read."""

    def __init__(self, *args: str) -> None:
        self.process = subprocess.Popen([*_twinscope(), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def output(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def wait_for(self, ready: Callable[[], bool], what: str, timeout_s: float = 180.0) -> None:
        """Until ready() is true; fails naming `what` if the process ends or the time runs out."""
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert self.process.poll() is None, f"ended (exit code {self.process.returncode}) before {what}:\n{self.output()}"
            assert time.monotonic() < deadline, f"no {what} within {timeout_s} s:\n{self.output()}"
            time.sleep(0.05)

    def stop(self, signum: signal.Signals) -> tuple[float, list[str], set[int]]:
        """Send `signum`; (seconds until the process ended, the lines after the signal, its descendants at the signal)."""
        time.sleep(0.3)  # what it printed before is read before the signal
        family = _descendants(self.process.pid)
        sent = time.monotonic()
        self.process.send_signal(signum)
        try:
            self.process.wait(timeout=60.0)  # generous, to report the figure rather than hang
        finally:
            if self.process.poll() is None:
                self.process.kill()
        took = time.monotonic() - sent
        self._reader.join(timeout=10.0)
        return took, [line for t, line in self.lines if t >= sent], family


def _descendants(pid: int) -> set[int]:
    """Every process below `pid` (children, their children, ...), from /proc."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(stat.parent.name)] = int(fields[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an ended process its new parent has not reaped yet)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _running_trials(store: Path) -> int:
    """Trials with status running in the store, read without writing (the command holds it)."""
    database = store / DATABASE_NAME
    if not database.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{database}?mode=ro", uri=True, timeout=1.0) as db:
            return int(db.execute("SELECT count(*) FROM trials WHERE status = 'running'").fetchone()[0])
    except sqlite3.Error:
        return 0


def _stopped_cleanly(command: _Command, signum: signal.Signals, line: str) -> str:
    """Stop the command: within 2 s, its exit code, one line matching `line`, no traceback, nothing of it left; the line."""
    took, after, family = command.stop(signum)
    assert command.process.returncode == EXIT_CODES[signum], command.output()
    assert took < STOP_WITHIN_S, f"{signum.name}: ended {took:.2f} s after the signal"
    assert "Traceback" not in command.output(), command.output()
    assert len(after) == 1 and re.fullmatch(line, after[0]), after
    settle = time.monotonic() + 1.0  # a child may need a moment to be seen gone once its parent has ended
    while any(_alive(pid) for pid in family) and time.monotonic() < settle:
        time.sleep(0.02)
    assert not [pid for pid in family if _alive(pid)], f"left running: {[pid for pid in family if _alive(pid)]}"
    return after[0]


def _stored_aborted(store: Path, signum: signal.Signals, count: int) -> list[int]:
    """The store opens; its last `count` aborted trials are complete, aborted by the signal, with their series; their ids.

    (Only the aborted: a study's trial that ends as the stop comes is stored with its own outcome, perhaps after them.)
    """
    with TrialStore.open(store) as opened:
        records = [record for record in opened.trials(status=None) if record.outcome == "aborted"][-count:]
        assert len(records) == count, records
        for record in records:
            assert record.status == "complete", record
            assert record.summary is not None and record.summary["abort_reason"] == f"stopped by {signum.name}"
            t = opened.series(record.trial_id)["t"]
            # a trial the stop reached in its first ticks (its set-up ran as the signal came) may hold no series row yet
            assert (len(t) > 0 or record.summary["duration_s"] < 0.02) and (len(t) == 0 or t[-1] <= record.summary["duration_s"] + 1e-9)
    return [record.trial_id for record in records]


def _trial_args(store: Path, time_limit: str) -> list[str]:
    return ["trial", "--benchmark", "2", "--assist", "on", "--trainee", "novice", "--seed", "3", "--store", str(store),
            "--time-limit", time_limit]  # fmt: skip


def test_trial_stops_on_sigint_and_sigterm_stored_as_aborted_and_runs_again(tmp_path: Path) -> None:
    store = tmp_path / "store"
    for signum in (signal.SIGINT, signal.SIGTERM):
        command = _Command(*_trial_args(store, "60"))
        command.wait_for(lambda: _running_trials(store) == 1, "a running trial")
        time.sleep(1.0)  # into the trial's ticks
        line = _stopped_cleanly(command, signum, rf"twinscope trial: stopped \({signum.name}\); trial \d+ stored as aborted at [\d.]+ s")
        (trial_id,) = _stored_aborted(store, signum, 1)
        assert f"trial {trial_id} stored as aborted" in line
    done = subprocess.run([*_twinscope(), *_trial_args(store, "0.3")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("trial 3: timeout after 0.3 s")


def _running_on_workers(command: _Command, count: int) -> Callable[[], bool]:
    """The study's or sweep's progress line says `count` trials run on the workers."""
    return lambda: f", {count} running, " in command.output()


def _progress(command: _Command) -> tuple[int, int]:
    """(trials done, trials running) of the study's or sweep's last progress line."""
    lines = [line for _, line in command.lines if " running, " in line]
    found = re.search(r"\] (\d+)/\d+ trials.*?, (\d+) running, ", lines[-1]) if lines else None
    return (int(found.group(1)), int(found.group(2))) if found else (0, 0)


def stopped_on_workers(command: _Command, signum: signal.Signals, name: str, jobs: int, store: Path) -> tuple[int, int]:
    """Stop a study or sweep of `jobs` jobs while trials run: those stored aborted with their series, the rest counted.

    Returns (aborted, finished before the stop). A fast machine may finish a trial before the stop, and
    the stop may fall between a worker's two trials: both are counted, neither is lost.
    """
    command.wait_for(_running_on_workers(command, 2), "two running trials")
    started, done = time.monotonic(), _progress(command)[0]
    while time.monotonic() - started < 5.0:  # past the workers' start and the trials' set-up (seconds under load)
        if _progress(command)[0] != done:  # a fast machine finished one: the next trials start on warm workers
            command.wait_for(lambda: _progress(command)[1] == 2, "two running trials again")
            time.sleep(2.0)  # into their ticks
            break
        time.sleep(0.05)
    line = _stopped_cleanly(
        command,
        signum,
        rf"twinscope {name}: stopped \({signum.name}\); session \d+ in .*: [12] running trials stored as aborted, "
        r"\d+ stored before the stop, \d+ left: the same command resumes",
    )
    aborted, finished, left = (int(n) for n in re.findall(r"(\d+) (?:running trials|stored before the stop|left)", line))
    assert aborted + finished + left == jobs, line
    _stored_aborted(store, signum, aborted)
    return aborted, finished


def test_study_stops_on_sigint_and_sigterm_running_trials_aborted_queued_ones_left_for_the_resume(tmp_path: Path) -> None:
    store = tmp_path / "store"
    study = ["study", "--protocol", "paper", "--subjects", "2", "--workers", "2", "--store", str(store)]
    aborted = finished = 0
    for signum in (signal.SIGINT, signal.SIGTERM):
        counts = stopped_on_workers(_Command(*study, "--time-limit", "60"), signum, "study", 20 - finished, store)
        aborted, finished = aborted + counts[0], finished + counts[1]
    with TrialStore.open(store) as opened:
        (session,) = opened.sessions()  # the second run resumed the first's session
        assert len(opened.trials(session_id=session.session_id, status=None)) == aborted + finished  # the queued trials were not begun
    done = subprocess.run([*_twinscope(), *study, "--time-limit", "0.1"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "20 trials of 2 subjects (20 timeout)" in done.stdout  # another time limit: a session of its own


def test_serve_stops_on_sigint_with_a_running_trial_stored_as_aborted_and_on_sigterm(tmp_path: Path) -> None:
    store = tmp_path / "store"
    for signum in (signal.SIGINT, signal.SIGTERM):
        command = _Command("serve", "--port", "0", "--store", str(store))
        command.wait_for(lambda: "twinscope serve: open http" in command.output(), "the station's address")  # noqa: B023
        url = re.search(r"open (http://\S+)", command.output())
        assert url is not None
        with_trial = signum == signal.SIGINT and CHROMIUM.is_file()
        if with_trial:
            pytest.importorskip("playwright.sync_api")
            from twinscope.app.station.headless import chromium_page, wait_for_station

            with chromium_page(url.group(1), viewport={"width": 800, "height": 600}, timeout_s=120.0) as page:
                wait_for_station(page)
                page.get_by_role("button", name="Start").click()
                command.wait_for(lambda: _running_trials(store) == 1, "a running station trial")
                time.sleep(1.0)
                stored = r"trial \d+ stored as aborted"
                line = _stopped_cleanly(command, signum, rf"twinscope serve: stopped \({signum.name}\); {stored}")
            with TrialStore.open(store) as opened:
                (record,) = opened.trials(status=None)
                assert (record.status, record.outcome) == ("complete", "aborted") and f"trial {record.trial_id} " in line
                assert record.summary is not None and record.summary["abort_reason"] == "the station was shut down"
                assert len(opened.series(record.trial_id)["t"]) > 0
        else:
            _stopped_cleanly(command, signum, rf"twinscope serve: stopped \({signum.name}\); no trial was running")
    with TrialStore.open(store) as opened:
        assert len(opened.sessions()) == 2  # the second run opened the store the first left


def test_replay_and_replay_all_stop_on_sigint_and_sigterm_stored_as_aborted(tmp_path: Path, dlr_dataset: Path) -> None:
    store = tmp_path / "store"
    cases = (
        (signal.SIGINT, [str(dlr_dataset / "VP9" / "VP9_with_1")]),
        (signal.SIGTERM, [str(dlr_dataset / "VP9"), "--all"]),
    )
    for signum, what in cases:
        command = _Command("replay", *what, "--store", str(store))
        command.wait_for(lambda: _running_trials(store) == 1, "a replay running")
        time.sleep(1.0)
        line = _stopped_cleanly(
            command,
            signum,
            rf"twinscope replay: stopped \({signum.name}\); VP9\S+ \(trial \d+\) stored as aborted at [\d.]+ s; 0 replays before it",
        )
        (trial_id,) = _stored_aborted(store, signum, 1)
        assert f"(trial {trial_id})" in line
    with TrialStore.open(store) as opened:
        assert len(opened.trials(status=None)) == 2  # --all began no replay after the stopped one


def test_a_study_killed_outright_takes_its_workers_with_it_and_the_same_command_resumes_it(tmp_path: Path) -> None:
    """SIGKILL to the study: the kernel sends its workers SIGTERM (PR_SET_PDEATHSIG); the running trials are lost, nothing
    stored is damaged, and the same command runs what is missing, each trial once."""
    store = tmp_path / "store"
    study = ["study", "--protocol", "paper", "--subjects", "2", "--workers", "2", "--store", str(store), "--time-limit", "2"]
    command = _Command(*study)
    command.wait_for(lambda: re.search(r"\] ([2-9]|1\d)/20 trials", command.output()) is not None, "two stored trials")
    workers = _descendants(command.process.pid)
    killed = time.monotonic()
    command.process.kill()
    command.process.wait(timeout=60.0)
    while any(_alive(pid) for pid in workers) and time.monotonic() < killed + 30.0:
        time.sleep(0.02)
    assert not [pid for pid in workers if _alive(pid)]
    assert time.monotonic() - killed < STOP_WITHIN_S
    with TrialStore.open(store) as opened:
        assert opened.integrity_check()
        before = len(opened.trials(status=None))
    assert 0 < before < 20
    done = subprocess.run([*_twinscope(), *study], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert f"{20 - before} timeout, {before} stored before" in done.stdout
    with TrialStore.open(store) as opened:
        records = opened.trials(status=None)
        assert len(records) == 20 and len({record.trial_key for record in records}) == 20


# --- range checks ------------------------------------------------------------------------------

_SCRIPTED = ["--benchmark", "1", "--assist", "on", "--trainee", "novice"]
BAD_OPTIONS = {
    "demo --seconds 0": (["demo", "--seconds", "0"], "--seconds must be a number in (0, 3600] s, got '0'"),
    "demo --seconds nan": (["demo", "--seconds", "nan"], "--seconds must be a number in (0, 3600] s, got 'nan'"),
    "trial --seed -1": (["trial", *_SCRIPTED, "--seed", "-1"], "--seed must be an integer in [0, 4294967295], got '-1'"),
    "trial --seed 1.5": (["trial", *_SCRIPTED, "--seed", "1.5"], "--seed must be an integer in [0, 4294967295], got '1.5'"),
    "trial --time-limit 0": (
        ["trial", *_SCRIPTED, "--seed", "0", "--time-limit", "0"],
        "--time-limit must be a number in (0, 3600] s, got '0'",
    ),
    "trial --time-limit inf": (
        ["trial", *_SCRIPTED, "--seed", "0", "--time-limit", "inf"],
        "--time-limit must be a number in (0, 3600] s, got 'inf'",
    ),
    "study --workers 0": (["study", "--protocol", "paper", "--workers", "0"], "--workers must be an integer in [1, 256], got '0'"),
    "study --subjects 0": (["study", "--protocol", "paper", "--subjects", "0"], "--subjects must be an integer in [2, 1000], got '0'"),
    "study --seed -3": (["study", "--protocol", "paper", "--seed", "-3"], "--seed must be an integer in [0, 4294967295], got '-3'"),
    "study --time-limit 4000": (
        ["study", "--protocol", "paper", "--time-limit", "4000"],
        "--time-limit must be a number in (0, 3600] s, got '4000'",
    ),
    "report --session 0": (
        ["report", "store", "--out", "out", "--session", "0"],
        "--session must be an integer in [1, 9223372036854775807], got '0'",
    ),
    "bench --workers -1": (["bench", "trials", "--workers", "-1"], "--workers must be an integer in [1, 256], got '-1'"),
    "bench --seeds 5-2": (
        ["bench", "trials", "--seeds", "5-2"],
        "--seeds must be FIRST-LAST with 0 <= FIRST <= LAST <= 4294967295, e.g. 0-19, got '5-2'",
    ),
}  # serve --port: tests/test_station.py


@pytest.mark.parametrize("case", BAD_OPTIONS)
def test_a_numeric_option_out_of_its_range_is_one_line_and_exit_code_2(tmp_path: Path, case: str) -> None:
    args, message = BAD_OPTIONS[case]
    done = subprocess.run([*_twinscope(), *args], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stdout == "" and done.stderr.splitlines() == [f"twinscope: error: {message}"], done.stderr
    assert list(tmp_path.iterdir()) == []  # refused before anything runs: no store, no report


def test_a_live_trial_and_device_sim_stop_on_sigint_and_sigterm(tmp_path: Path) -> None:
    """`trial --device network` with a running trial, and `device-sim` sending to it: each stops cleanly on either signal."""
    store = tmp_path / "store"
    for station_signal, device_signal in ((signal.SIGINT, signal.SIGTERM), (signal.SIGTERM, signal.SIGINT)):
        for _ in range(3):  # again when the machine paused the station and its stall guard ended the trial first
            station = _Command(*_trial_args(store, "120"), "--device", "network", "--device-listen", "127.0.0.1:0", "--trainee", "Dev")
            station.wait_for(lambda: "the network device on UDP 127.0.0.1:" in station.output(), "the station's address")  # noqa: B023
            port = re.search(r"UDP 127\.0\.0\.1:(\d+)", station.output())
            assert port is not None
            device = _Command("device-sim", "--station", f"127.0.0.1:{port.group(1)}")
            station.wait_for(lambda: _running_trials(store) == 1 or station.process.poll() is not None, "a running trial")  # noqa: B023
            time.sleep(1.0)
            if station.process.poll() is None:
                break
            with TrialStore.open(store) as opened:
                last = opened.trials(status=None)[-1].summary or {}
            assert str(last.get("abort_reason", "")).startswith("loop stall"), f"the trial ended before the signal:\n{station.output()}"
            device.process.kill()
            device.process.wait()
        else:
            pytest.fail("three trials in a row ended in a loop stall before the signal")
        line = _stopped_cleanly(
            station, station_signal, rf"twinscope trial: stopped \({station_signal.name}\); trial \d+ stored as aborted at [\d.]+ s"
        )
        (trial_id,) = _stored_aborted(store, station_signal, 1)
        assert f"trial {trial_id} stored as aborted" in line
        _stopped_cleanly(
            device,
            device_signal,
            rf"twinscope device-sim: stopped \({device_signal.name}\): \d+ datagrams sent, \d+ replies, .*",
        )
