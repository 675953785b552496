"""`twinscope report` on the human logs: the published method's numbers, damaged folders, bad sources."""

from __future__ import annotations

import csv
import dataclasses
import importlib
import io
import math
import pickle
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from tests.test_project import _twinscope
from twinscope.app.analysis.report import build_report
from twinscope.app.analysis.report_data import SkillRow, ttests

# The README's state names per skill, as logged (aliases included).
PICK = {
    "init_state",
    "init_state_here",
    "start_state",
    "start_state_here",
    "close_to_ring",
    "close_to_ring_pick",
    "x_y_perfectly over ring",
    "x_y_perfectly_over_ring",
    "valid_grasp_position",
}
FOLLOW_PATH = {"ring_grasped", "transition_with_spline", "goal_state"}
PLACE = {"enter_place", "start_place", "close_to_pin_place", "over_pin", "valid_release_position", "placed"}
SKILLS = {"pick": PICK, "follow_path": FOLLOW_PATH, "place": PLACE}
MAXIMA = {"pick": (19295.0, 1609.0), "place": (19295.0, 1609.0), "follow_path": (73759.0, 0.0)}


class _NumpyOnly(pickle.Unpickler):
    """The README's safe reading: NumPy's reconstruction classes and nothing else."""

    def find_class(self, module: str, name: str) -> object:
        if (module, name) == ("numpy.core.multiarray", "_reconstruct"):
            return importlib.import_module("numpy._core.multiarray")._reconstruct
        if (module, name) in {("numpy", "ndarray"), ("numpy", "dtype")}:
            return getattr(np, name)
        raise pickle.UnpicklingError(f"{module}.{name} refused")


def _records(path: Path) -> list[tuple[float, object]]:
    stream = io.BytesIO(path.read_bytes())
    reader = _NumpyOnly(stream, encoding="latin1")
    out = []
    while stream.tell() < len(stream.getbuffer()):
        time_s, payload = reader.load()
        out.append((float(time_s), payload))
    return out


def _readme_method(folder: Path, path_file: str | None) -> dict[str, tuple[float, float, float]]:
    """(force_sum, torque_sum, duration_s) per skill, straight from the README, sample by sample."""
    states = [(t, str(p).strip()) for t, p in _records(folder / "sct_data.p")]
    info1 = [p for _, p in _records(folder / "fixture_forces_info1.p")]
    path = [p for _, p in _records(folder / f"{path_file}.p")] if path_file else None
    out = {}
    for skill, names in SKILLS.items():
        force = torque = duration = 0.0
        entered = math.nan
        for i, (t, name) in enumerate(states):
            if name not in names:
                continue
            uses_path = path is not None and ("transition" in name or "grasped" in name)
            values = np.asarray(path[i] if uses_path else info1[i], dtype=float).ravel()  # type: ignore[index]
            force += math.sqrt(sum(v * v for v in values[0:3]))
            torque += math.sqrt(sum(v * v for v in values[3:6]))
            if i == 0 or states[i - 1][1] != name:
                entered = t
            if i == len(states) - 1 or states[i + 1][1] != name:
                duration += t - entered
        out[skill] = (force, torque, duration)
    return out


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


@pytest.fixture(scope="module")
def logs_report(dlr_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("logs_report")
    build_report(dlr_dataset, out)
    return out


@pytest.mark.parametrize(
    ("folder", "benchmark", "trial_index", "path_file"),
    [
        ("VP9/VP9_with_1", 1, 2, None),
        ("VP3/VP3_with_2", 1, 3, None),
        ("VP9/VP9_spline_with_2", 2, 3, "fixture_forces_info2"),
        ("VP3/VP3_spline_without_2", 2, 5, "calculated_spline_forces_for_gripper_pos"),
    ],
)
def test_the_report_of_the_human_logs_has_the_published_methods_numbers(
    logs_report: Path, dlr_dataset: Path, folder: str, benchmark: int, trial_index: int, path_file: str | None
) -> None:
    rows = {r["skill"]: r for r in _read_csv(logs_report / "trials.csv") if r["log_folder"] == folder}
    expected = _readme_method(dlr_dataset / folder, path_file)
    assert set(rows) == ({"pick", "place"} if benchmark == 1 else {"pick", "follow_path", "place"})
    workload = {
        (r["participant"], r["benchmark"], r["trial_index"]): r["overall_workload_0_20"] for r in _read_csv(dlr_dataset / "workload.csv")
    }
    for skill, row in rows.items():
        force, torque, duration = expected[skill]
        assert (row["subject"], row["benchmark"], row["trial_index"]) == (folder.split("/")[0], str(benchmark), str(trial_index))
        assert float(row["force_sum"]) == pytest.approx(force, rel=1e-6)
        assert float(row["torque_sum"]) == pytest.approx(torque, rel=1e-6)
        assert float(row["duration_s"]) == pytest.approx(duration, rel=1e-6)
        assert float(row["force_norm"]) == pytest.approx(force / MAXIMA[skill][0], rel=1e-6)
        assert float(row["workload"]) == float(workload[(row["subject"], str(benchmark), str(trial_index))])
        assert row["group"] == ("test" if folder.startswith("VP3") else "control")
        assert row["assist"] == str(folder.startswith("VP3") and "_with_" in folder)
    if benchmark == 2:
        assert rows["follow_path"]["torque_norm"] == ""  # the paper's maximum is 0: not normalised


def test_the_logs_report_names_the_missing_and_truncated_files(logs_report: Path) -> None:
    page = (logs_report / "report.html").read_text()
    assert "VP3/VP3_without_1: missing fixture_forces_info1.p" in page
    assert "VP9/VP9_with_3: sct_data.p is truncated (whole records kept)" in page
    assert "VP9/VP9_spline_without_2: no samples in place (the log ends before it)" in page
    rows = _read_csv(logs_report / "trials.csv")
    assert len({(r["subject"], r["benchmark"], r["trial_index"]) for r in rows}) == 20
    assert [r["trial_index"] for r in rows if r["subject"] == "VP9" and r["benchmark"] == "1" and r["skill"] == "pick"] == list("12345")


def _copy(dlr_dataset: Path, root: Path, folder: str, names: list[str]) -> Path:
    target = root / folder
    target.mkdir(parents=True)
    for name in names:
        shutil.copy(dlr_dataset / folder / name, target / name)
    return target


def test_damaged_log_folders_are_named_and_the_whole_ones_reported(dlr_dataset: Path, tmp_path: Path) -> None:
    root = tmp_path / "logs"
    _copy(dlr_dataset, root, "VP9/VP9_with_1", ["sct_data.p", "fixture_forces_info1.p"])
    _copy(dlr_dataset, root, "VP9/VP9_with_2", ["sct_data.p"])  # a missing file
    cut = _copy(dlr_dataset, root, "VP9/VP9_without_1", ["sct_data.p", "fixture_forces_info1.p"])
    data = (cut / "sct_data.p").read_bytes()
    (cut / "sct_data.p").write_bytes(data[: len(data) // 2 + 7])  # a truncated file
    _copy(dlr_dataset, root, "VP9/VP9_without_2", ["fixture_forces_info1.p"])  # no state file
    (root / "VP9" / "VP9_with_3").mkdir()  # an empty folder
    out = subprocess.run([*_twinscope(), "report", str(root), "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    expected = [
        "VP9/VP9_with_2: missing fixture_forces_info1.p",
        "VP9/VP9_without_1: sct_data.p is truncated (whole records kept)",
        "VP9/VP9_without_2: no sct_data.p",
        "VP9/VP9_with_3: empty folder",
        "workload.csv: not found",
    ]
    page = (tmp_path / "out" / "report.html").read_text()
    for problem in expected:
        assert problem in page and problem in out.stderr, problem
    rows = _read_csv(tmp_path / "out" / "trials.csv")
    whole = {r["skill"]: r for r in rows if r["log_folder"] == "VP9/VP9_with_1"}
    for skill, (force, _torque, duration) in _readme_method(dlr_dataset / "VP9" / "VP9_with_1", None).items():
        if skill in whole:
            assert float(whole[skill]["force_sum"]) == pytest.approx(force, rel=1e-6)
            assert float(whole[skill]["duration_s"]) == pytest.approx(duration, rel=1e-6)
    no_forces = [r for r in rows if r["log_folder"] == "VP9/VP9_with_2"]
    assert no_forces and all(r["force_sum"] == "" and float(r["duration_s"]) > 0 for r in no_forces)
    assert any(r["log_folder"] == "VP9/VP9_without_1" and r["skill"] == "pick" and float(r["force_sum"]) > 0 for r in rows)
    assert not any(r["log_folder"] in ("VP9/VP9_without_2", "VP9/VP9_with_3") for r in rows)


def test_a_source_that_is_neither_a_store_nor_logs_is_refused_in_one_line(tmp_path: Path) -> None:
    out = subprocess.run(
        [*_twinscope(), "report", str(tmp_path), "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1].startswith(f"twinscope: error: {tmp_path} is neither a trial store")


def _row(subject: str, trial_index: int, force_sum: float, torque_sum: float) -> SkillRow:
    return SkillRow(
        subject=subject,
        group="test",
        benchmark=1,
        trial_index=trial_index,
        assist=False,
        skill="pick",
        duration_s=1.0,
        force_sum=force_sum,
        torque_sum=torque_sum,
        force_norm=math.nan,
        torque_norm=math.nan,
        workload=math.nan,
        outcome="placed",
        seed=None,
        log_folder="",
    )


def test_ttests_are_related_first_vs_last_and_fill_every_cell() -> None:
    first, last = [5.0, 7.0, 6.5], [4.0, 6.8, 3.0]
    rows = [_row(f"S{i}", 1, f, 0.0) for i, f in enumerate(first)] + [_row(f"S{i}", 5, f, 0.0) for i, f in enumerate(last)]
    rows.append(_row("S9", 1, 100.0, 0.0))  # no last trial: not a pair
    tests = {(t.benchmark, t.group, t.skill, t.quantity): t for t in ttests(rows)}
    assert len(tests) == 20
    pick = tests[(1, "test", "pick", "translational")]
    expected = stats.ttest_rel(first, last)
    assert (pick.t, pick.p, pick.n, pick.p_paper) == (pytest.approx(expected.statistic), pytest.approx(expected.pvalue), 3, 0.082)
    assert (
        math.isnan(tests[(1, "test", "pick", "rotational")].t)
        and "every torque_sum of these trials is 0" in tests[(1, "test", "pick", "rotational")].note
    )
    assert "at least 2" in tests[(1, "control", "pick", "translational")].note
    assert "path fixture renders no torque" in tests[(2, "control", "follow_path", "rotational")].note


def test_an_aborted_trial_is_left_out_and_the_one_run_again_fills_its_cell(tmp_path: Path) -> None:
    """An e-stopped trial keeps its series in the store, but the study's cell is the trial the subject ran again."""
    from twinscope.app.analysis.report_data import load_source
    from twinscope.app.trials.store import SeriesColumn, TrialStore

    def summary(duration: float, reason: str = "") -> dict[str, object]:
        skills = {
            skill: {"duration_s": duration, "force_sum": 10.0 * duration, "torque_sum": duration}
            for skill in ("pick", "follow_path", "place")
        }
        return {"skills": skills, "workload": 40.0, "abort_reason": reason, "steps": []}

    with TrialStore.open(tmp_path) as store:
        session = store.create_session("station", "browser")
        subject = store.add_subject(session, "Ann", "test", {"operator": "person"})
        trials = []
        for outcome, duration, reason in (("aborted", 3.0, "e-stop (page button)"), ("placed", 20.0, "")):
            with store.begin_trial(
                session, subject, benchmark=2, assist=True, trainee="Ann", seed=0, scene="dlr", trial_index=1, synthetic=False,
                columns=(SeriesColumn(name="t", kind="float64"),),
            ) as handle:  # fmt: skip
                handle.series.record(t=0.0)
                handle.finish(outcome, summary(duration, reason), {})
            trials.append(handle.trial_id)
    data = load_source(tmp_path)
    assert {row.duration_s for row in data.rows if row.subject == "Ann"} == {20.0}
    assert any(f"trial {trials[0]} " in p and "was aborted (e-stop (page button)); left out" in p for p in data.problems)
    assert not any("second complete trial" in p for p in data.problems)


def test_a_failed_trial_is_left_out_with_its_reason(tmp_path: Path) -> None:
    """A trial that could not run (a sweep worker's error) has no results; the report names it and its reason."""
    from twinscope.app.analysis.report_data import load_source
    from twinscope.app.trials.store import SeriesColumn, TrialRecording, TrialRow, TrialStore

    skills = {skill: {"duration_s": 20.0, "force_sum": 200.0, "torque_sum": 20.0} for skill in ("pick", "follow_path", "place")}
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("study", "simulated", run_key="r")
        subject = store.add_subject(session, "Ann", "test", {})
        row = TrialRow(benchmark=2, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=1, synthetic=True)
        failed = store.add_failed(session, subject, row, key="Ann/2/1", reason="RuntimeError: physics exploded")
        recording = TrialRecording((SeriesColumn(name="t", kind="float64"),))
        recording.series.record(t=0.0)
        finished = recording.seal("placed", {"skills": skills, "workload": 40.0, "steps": []}, {})
        store.add_finished(session, subject, dataclasses.replace(row, trial_index=2), finished, key="Ann/2/2")
    data = load_source(tmp_path)
    assert {(row.subject, row.trial_index, row.duration_s) for row in data.rows} == {("Ann", 2, 20.0)}
    assert any(f"trial {failed} " in p and "failed (RuntimeError: physics exploded); left out" in p for p in data.problems)
