"""`twinscope report` on a sweep: the cells' metrics with 95 % intervals, the trials, the figures, what is left out.

The intervals are checked against numbers derived without the code under test: quantiles from printed
tables (Student t: 12.7062 for 1, 4.3027 for 2, 2.7764 for 4 degrees of freedom; normal: 1.95996) and
the formulas written out by hand.
"""

from __future__ import annotations

import csv
import math
import re
import statistics
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from tests.test_project import _twinscope
from tests.test_study import CHROMIUM, CHROMIUM_ARGS
from twinscope.app.analysis.report import build_report
from twinscope.app.analysis.report_data import ReportError, choose_session, load_source
from twinscope.app.analysis.sweep_report import SweepReportFiles, t_interval, wilson_interval
from twinscope.app.trials.store import SeriesColumn, StoreError, TrialStore
from twinscope.app.trials.trial import TrialSpec, begin_stored_trial, run_and_store

T_975 = {1: 12.7062, 2: 4.3027, 4: 2.7764}  # Student t, 0.975 quantile, by degrees of freedom (printed table)
Z_975 = 1.95996  # standard normal, 0.975 quantile
STIFFNESS = "follow_path.path_guide.stiffness"
METRICS = ("success_rate", "duration_s", "pick_force_sum", "follow_path_force_sum", "place_force_sum", "workload", "max_rendered_force_N")


def _read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as stream:
        reader = csv.DictReader(stream)
        return list(reader.fieldnames or []), list(reader)


def _hand_t(values: list[float]) -> tuple[float, float, float]:
    mean = sum(values) / len(values)
    half = T_975[len(values) - 1] * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def test_intervals_on_constructed_numbers_match_the_hand_computed_ones() -> None:
    five = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])  # s = sqrt(2.5), se = sqrt(0.5)
    assert (five.mean, five.n) == (3.0, 5)
    assert (five.ci_low, five.ci_high) == (
        pytest.approx(3.0 - 2.7764 * math.sqrt(0.5), abs=1e-4),
        pytest.approx(3.0 + 2.7764 * math.sqrt(0.5), abs=1e-4),
    )
    two = t_interval([2.0, 4.0, math.nan])  # NaN is not a value; s = sqrt(2), se = 1
    assert (two.mean, two.n, two.ci_low, two.ci_high) == (
        3.0,
        2,
        pytest.approx(3.0 - 12.7062, abs=1e-3),
        pytest.approx(3.0 + 12.7062, abs=1e-3),
    )
    one = t_interval([7.0])
    assert (one.mean, one.n) == (7.0, 1) and math.isnan(one.ci_low) and math.isnan(one.ci_high)
    none = t_interval([])
    assert none.n == 0 and math.isnan(none.mean) and math.isnan(none.ci_low)

    seven = wilson_interval(7, 10)  # the textbook example: 0.3968 .. 0.8922
    assert (seven.mean, seven.n, seven.ci_low, seven.ci_high) == (0.7, 10, pytest.approx(0.3968, abs=1e-4), pytest.approx(0.8922, abs=1e-4))
    zero, all_ten = wilson_interval(0, 10), wilson_interval(10, 10)  # ends: [0, z²/(n+z²)] and [n/(n+z²), 1]
    assert (zero.ci_low, zero.ci_high) == (0.0, pytest.approx(Z_975**2 / (10 + Z_975**2), abs=1e-5))
    assert (all_ten.ci_low, all_ten.ci_high) == (pytest.approx(10 / (10 + Z_975**2), abs=1e-5), 1.0)
    single = wilson_interval(1, 1)
    assert single.mean == 1.0 and math.isnan(single.ci_low) and math.isnan(single.ci_high)


# --- a real store: short real trials of a sweep over the path stiffness and assistance ------------

SWEEP = {"name": "path-stiffness", "swept": [STIFFNESS, "assist"]}
CELLS = {0: {STIFFNESS: 0.0, "assist": False}, 1: {STIFFNESS: 1500.0, "assist": True}}


def _sweep(cell: int, preset: str, seed_index: int) -> dict[str, Any]:
    return {**SWEEP, "parameters": CELLS[cell], "preset": preset, "subject": None, "seed_index": seed_index, "cell": cell}


def _spec(cell: int, preset: str, seed_index: int) -> TrialSpec:
    return TrialSpec(benchmark=2, assist=bool(CELLS[cell]["assist"]), trainee=preset, seed=100 * cell + seed_index, time_limit_s=12.0)


@pytest.fixture(scope="module")
def sweep_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    """Cell 0 x expert: 3 trials; cell 1 x expert: 2 (and one lost mid-trial); cell 1 x novice: 1; one trial aborted."""
    folder = tmp_path_factory.mktemp("sweep_store")
    special = {}
    with TrialStore.open(folder) as store:
        session = store.create_session("sweep path-stiffness", "simulated")
        for cell, preset, seed_index in (
            (0, "expert", 0),
            (0, "expert", 1),
            (0, "expert", 2),
            (1, "expert", 0),
            (1, "expert", 1),
            (1, "novice", 0),
        ):
            run_and_store(store, session, None, _spec(cell, preset, seed_index), extra={"sweep": _sweep(cell, preset, seed_index)})
        aborted = run_and_store(
            store, session, None, _spec(0, "expert", 3), extra={"sweep": _sweep(0, "expert", 3)}, stop=lambda: "stop signal (test)"
        )
        special["aborted"] = aborted["trial_id"]
        with begin_stored_trial(store, session, None, _spec(1, "expert", 2), trial_index=None, synthetic=True) as handle:
            handle.abandon("worker lost mid-trial (test)")
        special["incomplete"] = handle.trial_id
    return folder, special


@pytest.fixture(scope="module")
def sweep_report(sweep_store: tuple[Path, dict[str, int]], tmp_path_factory: pytest.TempPathFactory) -> SweepReportFiles:
    written = build_report(sweep_store[0], tmp_path_factory.mktemp("sweep_report"))
    assert isinstance(written, SweepReportFiles)
    return written


def test_the_cells_csv_has_every_cell_and_preset_with_intervals(
    sweep_store: tuple[Path, dict[str, int]], sweep_report: SweepReportFiles
) -> None:
    columns, rows = _read_csv(sweep_report.cells_csv)
    expected = ["cell", STIFFNESS, "assist", "preset", "n"] + [
        f"{m}_{part}" for m in METRICS for part in ("mean", "ci_low", "ci_high", "n")
    ]
    assert columns == expected
    assert [(r["cell"], r[STIFFNESS], r["assist"], r["preset"], r["n"]) for r in rows] == [
        ("0", "0.0", "False", "expert", "3"),
        ("1", "1500.0", "True", "expert", "2"),
        ("1", "1500.0", "True", "novice", "1"),
    ]
    with TrialStore.open(sweep_store[0]) as store:
        summaries = [r.summary for r in store.trials() if r.outcome != "aborted"]
    expert0 = [s for s in summaries if s is not None and s["sweep"]["cell"] == 0]
    assert len(expert0) == 3 and all(s["outcome"] == "timeout" for s in expert0)  # 12 s: none placed
    first = rows[0]
    # success: 0 of 3, Wilson [0, z²/(n+z²)]; duration over placed trials: none
    assert (float(first["success_rate_mean"]), float(first["success_rate_ci_low"])) == (0.0, 0.0)
    assert float(first["success_rate_ci_high"]) == pytest.approx(Z_975**2 / (3 + Z_975**2), abs=1e-5)
    assert (first["duration_s_mean"], first["duration_s_ci_low"], first["duration_s_n"]) == ("", "", "0")
    for metric, value_of in (
        ("pick_force_sum", lambda s: s["skills"]["pick"]["force_sum"]),
        ("max_rendered_force_N", lambda s: s["max_rendered_force_N"]),
        ("workload", lambda s: s["workload"]),
    ):
        mean, low, high = _hand_t([float(value_of(s)) for s in expert0])
        assert float(first[f"{metric}_mean"]) == pytest.approx(mean, rel=1e-9), metric
        assert (float(first[f"{metric}_ci_low"]), float(first[f"{metric}_ci_high"])) == (
            pytest.approx(low, rel=1e-4, abs=1e-6),
            pytest.approx(high, rel=1e-4, abs=1e-6),
        ), metric
    assert all(s["skills"]["pick"]["force_sum"] > 0 for s in expert0)  # a real deviation, not the empty case
    lone = rows[2]  # one trial: a mean, no interval
    assert lone["workload_n"] == "1" and lone["workload_mean"] != "" and (lone["workload_ci_low"], lone["workload_ci_high"]) == ("", "")
    assert (lone["success_rate_ci_low"], lone["success_rate_ci_high"]) == ("", "")


def test_the_trials_csv_has_one_row_per_reported_trial_and_the_left_out_are_named(
    sweep_store: tuple[Path, dict[str, int]], sweep_report: SweepReportFiles
) -> None:
    columns, rows = _read_csv(sweep_report.trials_csv)
    assert columns[:10] == ["trial_id", "cell", STIFFNESS, "assist", "preset", "subject", "seed_index", "seed", "outcome", "success"]
    assert columns[10:] == ["duration_s", "pick_force_sum", "follow_path_force_sum", "place_force_sum", "workload", "max_rendered_force_N"]
    assert [(r["cell"], r["preset"], r["seed_index"], r["seed"]) for r in rows] == [
        ("0", "expert", "0", "0"), ("0", "expert", "1", "1"), ("0", "expert", "2", "2"),
        ("1", "expert", "0", "100"), ("1", "expert", "1", "101"), ("1", "novice", "0", "100"),
    ]  # fmt: skip
    left_out = {int(r["trial_id"]) for r in rows} & set(sweep_store[1].values())
    assert not left_out
    assert all(r["place_force_sum"] == "" for r in rows)  # never reached in 12 s: missing, not 0
    aborted, incomplete = sweep_store[1]["aborted"], sweep_store[1]["incomplete"]
    assert len(sweep_report.problems) == 2
    assert any(
        p.startswith(f"trial {aborted} (cell 0, expert, seed index 3") and "aborted (stop signal (test))" in p
        for p in sweep_report.problems
    )
    assert any(p.startswith(f"trial {incomplete} ") and "incomplete: worker lost mid-trial (test)" in p for p in sweep_report.problems)
    page = sweep_report.html.read_text()
    for problem in sweep_report.problems:
        assert problem in page
    assert "SYNTHETIC" in page and "path-stiffness" in page


def test_a_figure_per_metric_against_the_numeric_parameter_embedded_in_the_page(sweep_report: SweepReportFiles) -> None:
    stems = {f.stem for f in sweep_report.figures}
    assert stems == {f"sweep_{m}_vs_{STIFFNESS}" for m in METRICS}  # assist is not a number: lines, not an axis
    out = sweep_report.html.parent
    for stem in stems:
        assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = sweep_report.html.read_text()
    assert page.count('<img src="data:image/png;base64,') == len(METRICS)
    caption = next(f.caption for f in sweep_report.figures if f.stem.startswith("sweep_pick_force_sum"))
    assert "a panel per value of assist, one line per preset" in caption and "Averaged over" not in caption


def test_the_sweep_report_renders_offline_in_headless_chromium(sweep_report: SweepReportFiles) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", sweep_report.html.read_text())  # nothing to fetch
    requests: list[str] = []
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.on("request", lambda request: requests.append(request.url))
            page.goto(sweep_report.html.as_uri())
            page.wait_for_load_state("load")
            images = page.evaluate(
                "Array.from(document.images).map(i => ({id: i.closest('figure').id, complete: i.complete,"
                " w: i.naturalWidth, h: i.naturalHeight}))"
            )
            left_out = page.evaluate("document.querySelectorAll('ul.problems li').length")
        finally:
            browser.close()
    assert sorted(i["id"] for i in images) == sorted(f.stem for f in sweep_report.figures)
    assert all(i["complete"] and i["w"] > 100 and i["h"] > 100 for i in images), images
    assert all(url.startswith(("file:", "data:")) for url in requests), requests
    assert left_out == 2


def test_the_command_line_reports_the_latest_session_a_sweep(sweep_store: tuple[Path, dict[str, int]], tmp_path: Path) -> None:
    out = subprocess.run(
        [*_twinscope(), "report", str(sweep_store[0]), "--out", str(tmp_path)], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "sweep report written to" in out.stdout and "3 cell x preset rows, 6 trials, 2 trials left out" in out.stdout
    assert f"twinscope: report: trial {sweep_store[1]['aborted']} " in out.stderr
    assert (tmp_path / "sweep_cells.csv").is_file() and (tmp_path / "report.html").is_file()


# --- constructed stores: which session, several numeric parameters ---------------------------------


def _summary(
    sweep: Mapping[str, Any] | None, *, outcome: str = "timeout", duration_s: float = 10.0, pick_force: float = 1.0
) -> dict[str, Any]:
    skills = {skill: {"duration_s": 0.0, "force_sum": 0.0, "torque_sum": 0.0} for skill in ("pick", "follow_path", "place")}
    skills["pick"] = {"duration_s": 3.0, "force_sum": pick_force, "torque_sum": 0.0}
    summary: dict[str, Any] = {"outcome": outcome, "duration_s": duration_s, "skills": skills, "workload": 6.0, "max_rendered_force_N": 1.5}
    summary["steps"] = []
    if sweep is not None:
        summary["sweep"] = dict(sweep)
    return summary


def _store_trial(
    store: TrialStore, session: int, summary: dict[str, Any], *, subject: int | None = None, trial_index: int | None = None
) -> int:
    with store.begin_trial(
        session, subject, benchmark=2, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=trial_index, synthetic=True,
        columns=(SeriesColumn(name="t", kind="float64"),),
    ) as handle:  # fmt: skip
        handle.series.record(t=0.0)
        handle.finish(summary["outcome"], summary, {})
    return handle.trial_id


def test_the_default_session_is_the_latest_study_or_sweep(tmp_path: Path) -> None:
    sweep = {**SWEEP, "parameters": CELLS[0], "preset": "novice", "subject": None, "seed_index": 0, "cell": 0}
    with TrialStore.open(tmp_path) as store:
        study = store.create_session("study", "simulated")
        subject = store.add_subject(study, "S01", "test", {})
        _store_trial(store, study, _summary(None), subject=subject, trial_index=1)
        swept = store.create_session("sweep", "simulated")
        _store_trial(store, swept, _summary(sweep))
        single = store.create_session("one trial", "simulated")  # neither a study nor a sweep
        _store_trial(store, single, _summary(None))
        assert (choose_session(store, None).session_id, choose_session(store, None).kind) == (swept, "sweep")
        assert choose_session(store, study).kind == "study" and choose_session(store, single).kind == "study"
        later = store.create_session("later study", "simulated")
        _store_trial(store, later, _summary(None), subject=store.add_subject(later, "S01", "test", {}), trial_index=1)
        assert (choose_session(store, None).session_id, choose_session(store, None).kind) == (later, "study")
        with pytest.raises(StoreError, match="99"):
            choose_session(store, 99)
    assert load_source(tmp_path).title.startswith(f"session {later}:")
    with pytest.raises(ReportError, match=f"session {swept} of .* is a sweep"):
        load_source(tmp_path, session_id=swept)
    written = build_report(tmp_path, tmp_path / "out", session_id=swept)
    assert isinstance(written, SweepReportFiles) and written.trial_rows == 1


def test_two_numeric_parameters_each_averaged_over_the_other_and_placed_durations_only(tmp_path: Path) -> None:
    grid = {0: (100.0, 0.5), 1: (100.0, 2.0), 2: (900.0, 0.5), 3: (900.0, 2.0)}
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("sweep", "simulated")
        for cell, (stiffness, ring) in grid.items():
            for seed_index, (outcome, duration) in enumerate((("placed", 20.0), ("placed", 22.0), ("placed", 27.0), ("timeout", 60.0))):
                sweep = {
                    "name": "two", "swept": [STIFFNESS, "ring_attractor.stiffness"], "parameters": {STIFFNESS: stiffness, "ring_attractor.stiffness": ring},
                    "preset": "novice", "subject": None, "seed_index": seed_index, "cell": cell,
                }  # fmt: skip
                _store_trial(store, session, _summary(sweep, outcome=outcome, duration_s=duration + cell))
    written = build_report(tmp_path, tmp_path / "out")
    assert isinstance(written, SweepReportFiles) and written.cell_rows == 4 and not written.problems
    _, rows = _read_csv(written.cells_csv)
    for row in rows:  # durations of the 3 placed trials: 20, 22, 27 (+ cell); the timeout does not count
        mean, low, high = _hand_t([20.0 + int(row["cell"]), 22.0 + int(row["cell"]), 27.0 + int(row["cell"])])
        assert (row["duration_s_n"], float(row["duration_s_mean"])) == ("3", pytest.approx(mean))
        assert (float(row["duration_s_ci_low"]), float(row["duration_s_ci_high"])) == (
            pytest.approx(low, abs=1e-3),
            pytest.approx(high, abs=1e-3),
        )
        centre = (0.75 + Z_975**2 / 8) / (1 + Z_975**2 / 4)  # Wilson, 3 of 4
        half = Z_975 * math.sqrt(0.75 * 0.25 / 4 + Z_975**2 / 64) / (1 + Z_975**2 / 4)
        assert float(row["success_rate_mean"]) == 0.75
        assert (float(row["success_rate_ci_low"]), float(row["success_rate_ci_high"])) == (
            pytest.approx(centre - half, abs=1e-5),
            pytest.approx(centre + half, abs=1e-5),
        )
    captions = {f.stem: f.caption for f in written.figures}
    assert len(captions) == 2 * len(METRICS)
    assert "Averaged over ring_attractor.stiffness" in captions[f"sweep_duration_s_vs_{STIFFNESS}"]
    assert f"Averaged over {STIFFNESS}" in captions["sweep_duration_s_vs_ring_attractor.stiffness"]


def test_only_a_non_numeric_parameter_swept_gives_the_cells_and_no_figure(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("sweep", "simulated")
        for cell, assist in enumerate((False, True)):
            sweep = {"name": "assist", "swept": ["assist"], "parameters": {"assist": assist}, "preset": "novice", "subject": None}
            _store_trial(store, session, _summary({**sweep, "seed_index": 0, "cell": cell}))
    written = build_report(tmp_path, tmp_path / "out")
    assert isinstance(written, SweepReportFiles) and written.figures == () and written.cell_rows == 2
    assert "No numeric swept parameter" in written.html.read_text()


def test_a_swept_parameter_named_like_a_column_is_refused_naming_it(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("sweep", "simulated")
        sweep = {
            "name": "odd",
            "swept": ["seed"],
            "parameters": {"seed": 3.0},
            "preset": "novice",
            "subject": None,
            "seed_index": 0,
            "cell": 0,
        }
        _store_trial(store, session, _summary(sweep))
    with pytest.raises(
        ReportError, match=re.escape("swept parameter 'seed' has the name of a column of sweep_trials.csv; its columns are: trial_id, cell")
    ):
        build_report(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_a_failed_and_an_aborted_trial_are_named_with_the_trial_the_resume_ran_again(tmp_path: Path) -> None:
    from twinscope.app.trials.store import FinishedTrial, TrialOutcome, TrialRecording, TrialRow

    def finished(outcome: TrialOutcome, summary: dict[str, Any]) -> FinishedTrial:
        recording = TrialRecording((SeriesColumn(name="t", kind="float64"),))
        recording.series.record(t=0.0)
        return recording.seal(outcome, summary, {})

    row = TrialRow(benchmark=2, assist=True, trainee="novice", seed=0, scene="dlr", trial_index=None, synthetic=True)
    labels = {**SWEEP, "parameters": CELLS[1], "preset": "novice", "subject": None, "cell": 1}
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("sweep", "simulated", run_key="sweep-test")
        failed = store.add_failed(session, None, row, key="k0", reason="RuntimeError: physics exploded")
        aborted_summary = {**_summary({**labels, "seed_index": 1}), "abort_reason": "stop signal (SIGINT)"}
        aborted = store.add_finished(session, None, row, finished("aborted", aborted_summary), key="k1")
        again = [
            store.add_finished(session, None, row, finished("timeout", _summary({**labels, "seed_index": k})), key=f"k{k}") for k in (0, 1)
        ]
        store.add_failed(session, None, row, key="k2", reason="MemoryError")  # never run again
    written = build_report(tmp_path, tmp_path / "out")
    assert isinstance(written, SweepReportFiles) and written.trial_rows == 2
    assert written.problems == (
        f"trial {failed} (novice, seed 0) failed (RuntimeError: physics exploded); left out, run again as trial {again[0]}",
        f"trial {aborted} (cell 1, novice, seed index 1, seed 0) was aborted (stop signal (SIGINT)); left out, run again as trial {again[1]}",
        f"trial {again[1] + 1} (novice, seed 0) failed (MemoryError); left out",
    )
