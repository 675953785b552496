"""Sweeps (issue 22): the spec's checks, the command's bad input, a stop and the resume, each a real process on a real embedded
Dask cluster; the cluster tests (a scheduler and workers through Dask's command line) are in tests/test_cluster.py."""

from __future__ import annotations

import json
import re
import signal
import subprocess
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from tests.test_stops import EXIT_CODES, _Command, stopped_on_workers
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.sweep import ASSIST, SweepError, load_sweep
from twinscope.twin.errors import TwinscopeError

SPEC = """
name = "test"
benchmark = 2
trainees = ["novice", "intermediate"]
assist = ["on", "off"]
seeds = 3
time_limit_s = 2.0

[grid."follow_path.path_guide.stiffness"]
values = [0.0, 2000.0]
"""


def _spec(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_grid_is_every_combination_and_every_trial_has_its_own_key(tmp_path: Path) -> None:
    plan = load_sweep(_spec(tmp_path, SPEC))
    assert plan.swept == ("follow_path.path_guide.stiffness", ASSIST)
    assert len(plan.cells) == 2 * 2 and len(plan.jobs) == 4 * 2 * 3
    assert len({job.key for job in plan.jobs}) == len(plan.jobs)
    stiff = [job for job in plan.jobs if job.spec.fixture_overrides == {"follow_path.path_guide.stiffness": 2000.0}]
    assert len(stiff) == 12 and {job.spec.assist for job in stiff} == {True, False}
    # the seeds are shared by every cell and preset (common random numbers)
    assert sorted({job.spec.seed for job in plan.jobs}) == [0, 1, 2]
    assert load_sweep(_spec(tmp_path, SPEC, "again.toml")).run_key == plan.run_key  # the key is the spec's content
    changed = load_sweep(_spec(tmp_path, SPEC.replace("seeds = 3", "seeds = 4"), "more.toml"))
    assert changed.run_key != plan.run_key and {job.key for job in plan.jobs} & {job.key for job in changed.jobs} == set()


def test_a_range_gives_its_points_and_a_cohort_its_subjects(tmp_path: Path) -> None:
    text = SPEC.replace('trainees = ["novice", "intermediate"]', 'cohort = "dlr"\nsubjects = 3').replace(
        "values = [0.0, 2000.0]", "from = 0.0\nto = 4000.0\nsteps = 5"
    )
    plan = load_sweep(_spec(tmp_path, text))
    assert [cell["follow_path.path_guide.stiffness"] for cell in plan.cells[::2]] == [0.0, 1000.0, 2000.0, 3000.0, 4000.0]
    assert [s.name for s in plan.subjects] == ["S01", "S02", "S03"]
    assert {job.subject for job in plan.jobs} == {"S01", "S02", "S03"}
    assert all(job.spec.trainee_overrides for job in plan.jobs)


BAD_SPECS = {
    "an unknown key": (SPEC.replace("seeds = 3", "seeds = 3\nseed_count = 3"), r"seed_count"),
    "an empty axis": (SPEC.replace("values = [0.0, 2000.0]", "values = []"), r"values is empty"),
    "a parameter of no fixture": (
        SPEC.replace("follow_path.path_guide.stiffness", "follow_path.path_guide.stiffnes"),
        r"'follow_path.path_guide.stiffnes' is not a fixture parameter of benchmark 2; valid ones are: .*follow_path.path_guide.stiffness",
    ),
    "a value out of range": (
        SPEC.replace("2000.0]", "9000.0]"),
        r"follow_path.path_guide.stiffness = 9000.0 is outside its range \[0.0, 4000.0\] N/m",
    ),
    "an unknown preset": (SPEC.replace('"novice"', '"beginner"'), r"has 'beginner'; valid choices are: .*novice"),
    "no trainees": (SPEC.replace('trainees = ["novice", "intermediate"]', ""), r"give the trainee presets .* or a cohort"),
    "an unknown assistance": (SPEC.replace('"off"]', '"half"]'), r"assist"),
    "a range without steps": (SPEC.replace("values = [0.0, 2000.0]", "from = 0.0\nto = 10.0"), r"all of from, to and steps"),
    "an unknown benchmark": (SPEC.replace("benchmark = 2", "benchmark = 7"), r"benchmark '7'.*valid.*1, 2"),
}


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_a_bad_spec_is_one_message_naming_the_key_and_the_valid_choices(tmp_path: Path, case: str) -> None:
    text, message = BAD_SPECS[case]
    with pytest.raises(TwinscopeError, match=message):
        load_sweep(_spec(tmp_path, text))


def test_the_command_refuses_a_bad_spec_and_an_unreachable_scheduler_with_one_line_before_any_trial(tmp_path: Path) -> None:
    store = tmp_path / "store"
    bad = _spec(tmp_path, SPEC.replace('"novice"', '"beginner"'), "bad.toml")
    out = subprocess.run([*_twinscope(), "sweep", str(bad), "--store", str(store)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    assert (
        out.stderr.strip().splitlines()[-1]
        == "twinscope: error: bad.toml: [trainees] has 'beginner'; valid choices are: expert, intermediate, novice"
    )
    good = _spec(tmp_path, SPEC)
    out = subprocess.run(
        [*_twinscope(), "sweep", str(good), "--store", str(store), "--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    line = out.stderr.strip().splitlines()[-1]
    assert line.startswith("twinscope: error: cannot reach the Dask scheduler at tcp://127.0.0.1:9"), line
    assert not store.exists()  # nothing was begun
    with pytest.raises(SweepError, match="does not exist"):
        load_sweep(tmp_path / "missing.toml")


def test_a_stopped_sweep_stores_its_running_trials_as_aborted_and_the_same_command_resumes_it(tmp_path: Path) -> None:
    store = tmp_path / "store"
    spec = _spec(
        tmp_path,
        SPEC.replace("seeds = 3", "seeds = 1")
        .replace("time_limit_s = 2.0", "time_limit_s = 30.0")
        .replace('assist = ["on", "off"]', 'assist = ["on"]'),
    )
    command = _Command("sweep", str(spec), "--store", str(store), "--workers", "2")
    aborted, finished = stopped_on_workers(command, signal.SIGINT, "sweep", 4, store)
    assert command.process.returncode == EXIT_CODES[signal.SIGINT]
    done = subprocess.run([*_twinscope(), "sweep", str(spec), "--store", str(store)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    before = f", {finished} stored before" if finished else ""
    assert re.search(rf"sweep session \d+ in .*: 4 trials of 2 cells \({4 - finished} timeout{before}\)", done.stdout), done.stdout
    assert "dashboard http://" in done.stderr
    again = subprocess.run([*_twinscope(), "sweep", str(spec), "--store", str(store)], capture_output=True, text=True, timeout=600)
    assert "(none run, 4 stored before)" in again.stdout, again.stdout
    with TrialStore.open(store) as opened:
        (session,) = opened.sessions()
        records = opened.trials(session_id=session.session_id, status=None)
        final = [r for r in records if r.outcome == "timeout"]
        assert len(records) == 4 + aborted and len(final) == 4 and len({r.trial_key for r in final}) == 4
        for record in final:
            assert record.summary is not None and record.summary["sweep"]["name"] == "test"
            assert json.dumps(record.summary["fixture_overrides"]) in (
                '{"follow_path.path_guide.stiffness": 0.0}',
                '{"follow_path.path_guide.stiffness": 2000.0}',
            )
