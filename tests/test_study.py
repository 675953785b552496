"""`twinscope study`: the paper's protocol, synthetic subjects that differ and learn, worker-count
independence, bad input; and its report rendered in headless Chromium."""

from __future__ import annotations

import csv
import itertools
import re
import subprocess
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.study import StudyError, load_cohort, plan_study, study_jobs
from twinscope.app.trials.workload import rate_scripted_trials
from twinscope.app.trials.workload_scales import TlxRating
from twinscope.twin.errors import UnknownNameError

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# The whole protocol (6 subjects, 60 trials) once per test session. Trials are cut at this time
# limit [s] to keep the suite short; the protocol (groups, trials, assistance) is the real one.
STUDY_TIME_LIMIT_S = 20.0
PAPER_CELLS = {
    (benchmark, group, skill, quantity)
    for benchmark, skills in ((1, ("pick", "place")), (2, ("pick", "follow_path", "place")))
    for group in ("test", "control")
    for skill in skills
    for quantity in ("translational", "rotational")
}


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as stream:
        return list(csv.DictReader(stream))


# --- the plan, without running anything --------------------------------------------------------


def test_the_plan_is_the_papers_protocol_with_subjects_that_differ_and_learn() -> None:
    plan = plan_study("paper", subjects=6, seed=11, time_limit_s=60.0)
    assert [s.group for s in plan.subjects] == ["test", "control"] * 3
    assert len(plan.trials) == 60
    for subject in plan.subjects:
        trials = [t for t in plan.trials if t.subject is subject]
        assert [(t.spec.benchmark, t.trial_index) for t in trials] == [(b, k) for b in (1, 2) for k in range(1, 6)]
        assisted = [t.trial_index for t in trials if t.spec.assist]
        assert assisted == ([2, 3, 4, 2, 3, 4] if subject.group == "test" else [])
        practice = [t.practice for t in trials]
        assert practice == sorted(practice) and practice[0] == 0.0
        delays = [t.spec.trainee_overrides["start_delay"] for t in trials]
        assert all(b < a for a, b in itertools.pairwise(delays))  # practice makes the start quicker
        assert delays[0] == subject.parameters["start_delay"]
    assert len({t.spec.seed for t in plan.trials}) == 60
    assert len({s.parameters["peak_speed"] for s in plan.subjects}) == 6  # every subject its own
    assert {t.spec.trainee for t in plan.trials} <= set(load_cohort().subjects.presets)


def test_the_plan_depends_only_on_the_seed_and_each_subject_only_on_its_own_draw() -> None:
    small, large = plan_study("paper", subjects=2, seed=5, time_limit_s=60.0), plan_study("paper", subjects=4, seed=5, time_limit_s=60.0)
    assert small.trials == large.trials[:20]
    assert plan_study("paper", subjects=2, seed=6, time_limit_s=60.0).trials != small.trials


def test_assisted_practice_counts_after_the_guidance_hypothesis() -> None:
    plan = plan_study("paper", subjects=2, seed=0, time_limit_s=60.0)
    test_trials = [t for t in plan.trials if t.subject.group == "test"]
    control_trials = [t for t in plan.trials if t.subject.group == "control"]
    bonus = load_cohort().learning.guidance_transfer
    assert test_trials[5].practice == pytest.approx(5 + 3 * bonus)
    assert control_trials[5].practice == 5.0


def test_bad_study_values_are_refused() -> None:
    with pytest.raises(UnknownNameError, match="unknown protocol 'pilot'; valid protocols are: paper, policies"):
        plan_study("pilot", subjects=6, seed=0, time_limit_s=60.0)
    with pytest.raises(StudyError, match="even number"):
        plan_study("paper", subjects=3, seed=0, time_limit_s=60.0)


def test_an_unknown_protocol_is_one_clear_error(tmp_path: Path) -> None:
    out = subprocess.run(
        [*_twinscope(), "study", "--protocol", "pilot", "--store", str(tmp_path / "store")], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == "twinscope: error: unknown protocol 'pilot'; valid protocols are: paper, policies"
    assert not (tmp_path / "store").exists()


# --- running -----------------------------------------------------------------------------------


def _study(store: Path, *, subjects: int, seed: int, workers: int, time_limit_s: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*_twinscope(), "study", "--protocol", "paper", "--subjects", str(subjects), "--seed", str(seed),
         "--workers", str(workers), "--time-limit", str(time_limit_s), "--store", str(store)],
        capture_output=True, text=True, timeout=1800, check=True,
    )  # fmt: skip


def _report(store: Path, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*_twinscope(), "report", str(store), "--out", str(out)], capture_output=True, text=True, timeout=600, check=True)


def test_the_trials_do_not_depend_on_the_number_of_workers(tmp_path: Path) -> None:
    for workers in (1, 2):
        _study(tmp_path / f"store{workers}", subjects=2, seed=3, workers=workers, time_limit_s=2.0)
        _report(tmp_path / f"store{workers}", tmp_path / f"report{workers}")
    one, two = ((tmp_path / f"report{w}" / "trials.csv").read_text() for w in (1, 2))
    assert one == two
    assert len(one.splitlines()) == 1 + 2 * 5 * 5


@pytest.fixture(scope="session")
def paper_study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, float]:
    """The whole paper protocol with 6 synthetic subjects (2 workers) and its report; (store, report, wall s)."""
    root = tmp_path_factory.mktemp("paper_study")
    start = time.monotonic()
    run = _study(root / "store", subjects=6, seed=2024, workers=2, time_limit_s=STUDY_TIME_LIMIT_S)
    wall = time.monotonic() - start
    assert "60/60 trials" in run.stderr and "ETA" in run.stderr
    _report(root / "store", root / "report")
    return root / "store", root / "report", wall


def test_the_study_stores_the_whole_protocol(paper_study: tuple[Path, Path, float]) -> None:
    store_dir, _, wall = paper_study
    with TrialStore.open(store_dir) as store:
        (session,) = store.sessions()
        assert session.source == "simulated"
        subjects = store.subjects(session.session_id)
        trials = store.trials(session_id=session.session_id, status=None)
        assert store.integrity_check()
    assert [s.group for s in subjects] == ["test", "control"] * 3
    assert len(trials) == 60 and all(t.status == "complete" and t.synthetic for t in trials)
    for subject in subjects:
        mine = sorted((t.benchmark, t.trial_index, t.assist) for t in trials if t.subject_id == subject.subject_id)
        assisted = subject.group == "test"
        assert mine == [(b, k, assisted and k in (2, 3, 4)) for b in (1, 2) for k in range(1, 6)]
        assert subject.parameters["cohort_model"]["tau_trials"] == load_cohort().learning.tau_trials
    overrides = {tuple(sorted(t.summary["trainee_overrides"].items())) for t in trials if t.summary}
    assert len(overrides) == 60
    print(f"6-subject study, 2 workers, time limit {STUDY_TIME_LIMIT_S} s: {wall:.0f} s wall")


def test_the_report_of_the_study_renders_in_headless_chromium(paper_study: tuple[Path, Path, float]) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    _, report_dir, _ = paper_study
    page_file = report_dir / "report.html"
    text = page_file.read_text()
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", text)  # nothing to fetch: opens offline
    assert "SYNTHETIC" in text and "tau_trials" in text and "maxima taken from the data" in text
    pngs = sorted(report_dir.glob("*.png"))
    assert len(pngs) == 5 and all(p.stat().st_size > 1000 for p in pngs)
    for png in pngs:
        svg = png.with_suffix(".svg")
        assert ElementTree.parse(svg).getroot().tag.endswith("svg")
    requests: list[str] = []
    with sync_api.sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.on("request", lambda request: requests.append(request.url))
            page.goto(page_file.as_uri())
            page.wait_for_load_state("load")
            images = page.evaluate(
                "Array.from(document.images).map(i => ({id: i.closest('figure').id, complete: i.complete,"
                " w: i.naturalWidth, h: i.naturalHeight, shown: i.getBoundingClientRect().width}))"
            )
            cells = page.evaluate(
                "Array.from(document.querySelectorAll('table')).find(t => t.innerText.includes('p (paper)'))"
                ".querySelectorAll('tbody tr').length"
            )
        finally:
            browser.close()
    assert sorted(i["id"] for i in images) == sorted(p.stem for p in pngs)
    assert all(i["complete"] and i["w"] > 100 and i["h"] > 100 and i["shown"] > 100 for i in images), images
    assert all(url.startswith(("file:", "data:")) for url in requests), requests
    assert cells == len(PAPER_CELLS)


def test_the_study_reports_every_cell_of_the_papers_ttest_table(paper_study: tuple[Path, Path, float]) -> None:
    _, report_dir, _ = paper_study
    tests = _read_csv(report_dir / "ttests.csv")
    assert list(tests[0])[:7] == ["benchmark", "group", "skill", "quantity", "t", "p", "n"]
    assert {(int(t["benchmark"]), t["group"], t["skill"], t["quantity"]) for t in tests} == PAPER_CELLS
    assert len(tests) == len(PAPER_CELLS)
    for t in tests:
        if t["skill"] == "follow_path" and t["quantity"] == "rotational":
            assert t["t"] == t["p"] == "" and "no torque" in t["note"]
        elif t["t"]:
            assert 0.0 <= float(t["p"]) <= 1.0 and int(t["n"]) >= 2
        else:
            assert t["note"]  # why a cell is empty
    rows = _read_csv(report_dir / "trials.csv")
    for column in ("subject", "group", "benchmark", "trial_index", "assist", "skill", "duration_s", "force_sum",
                   "torque_sum", "force_norm", "torque_norm", "workload"):  # fmt: skip
        assert column in rows[0]
    assert len(rows) == 6 * 5 * (2 + 3)
    assert {r["trial_index"] for r in rows} == set("12345") and {r["group"] for r in rows} == {"test", "control"}
    norms = [float(r["force_norm"]) for r in rows if r["force_norm"]]
    assert norms and max(norms) == 1.0 and min(norms) >= 0.0  # normalised by the data's maximum
    assert all(0 <= float(r["workload"]) <= 20 for r in rows)


# --- workload scales -----------------------------------------------------------------------------


def test_an_ows_study_keeps_its_run_key_and_a_nasa_tlx_study_is_another_run() -> None:
    ows = plan_study("paper", subjects=2, seed=7, time_limit_s=2.0)
    assert ows.workload == "ows"
    assert study_jobs(ows)[0] == "study-7599994c29331a75cc9900f3767bbd3cc15c1be5"  # the key dad8633 (before scales) gave it
    tlx = plan_study("paper", subjects=2, seed=7, time_limit_s=2.0, workload="nasa-tlx")
    assert tlx.trials == ows.trials and study_jobs(tlx)[0] != study_jobs(ows)[0]
    with pytest.raises(UnknownNameError, match="unknown workload scale 'tlx'; valid workload scales are: ows, nasa-tlx"):
        plan_study("paper", subjects=2, seed=7, workload="tlx")  # type: ignore[arg-type]


def test_bad_workload_options_exit_2_naming_the_choices(tmp_path: Path) -> None:
    for extra, message in (
        (["--protocol", "paper", "--workload", "tlx"], "argument --workload: invalid choice: 'tlx' (choose from 'ows', 'nasa-tlx')"),
        (["--protocol", "policies", "--workload", "nasa-tlx"], "--workload nasa-tlx is an option of --protocol paper"),
    ):
        out = subprocess.run(
            [*_twinscope(), "study", *extra, "--store", str(tmp_path / "store")], capture_output=True, text=True, timeout=120
        )
        assert out.returncode == 2 and message in out.stderr.strip().splitlines()[-1], out.stderr
    assert not (tmp_path / "store").exists()


def test_a_nasa_tlx_study_stores_modelled_ratings_marked_synthetic_and_reports_them(tmp_path: Path) -> None:
    store_dir, report_dir = tmp_path / "store", tmp_path / "report"
    subprocess.run(
        [*_twinscope(), "study", "--protocol", "paper", "--subjects", "2", "--seed", "4", "--workers", "1", "--time-limit", "2",
         "--workload", "nasa-tlx", "--store", str(store_dir)],
        capture_output=True, text=True, timeout=1800, check=True,
    )  # fmt: skip
    with TrialStore.open(store_dir) as store:
        (session,) = store.sessions()
        assert session.workload_scale == "nasa-tlx"
        trials = store.trials(session_id=session.session_id)
        ratings = store.workload_ratings(session.session_id)
        assert len(trials) == 20 and set(ratings) == {t.trial_id for t in trials}  # every trial, once
        for trial in trials:
            stored = ratings[trial.trial_id]
            assert stored.synthetic and stored.rater == "model"
            rating = stored.rating
            assert isinstance(rating, TlxRating) and rating.weights is not None
            # temporal demand is 15 + 10 per minute on task, on the 5-grid (docs/calibration.md#nasa-tlx-model)
            assert trial.summary is not None
            assert rating.temporal_demand == 5 * round((15 + 10 * trial.summary["duration_s"] / 60) / 5)
            values = list(rating.subscales().values())
            assert trial.summary["workload"] == pytest.approx(sum(values) / 6) and trial.summary["workload_scale"] == "nasa-tlx"
            assert trial.summary["workload_synthetic"] is True
            assert store.metrics(trial.trial_id)["workload_tlx_raw"] == pytest.approx(sum(values) / 6)
        assert rate_scripted_trials(store, session.session_id) == 0  # a resume stores nothing twice
    subprocess.run(
        [*_twinscope(), "report", str(store_dir), "--session", str(session.session_id), "--out", str(report_dir)],
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    rows = _read_csv(report_dir / "workload_tlx.csv")
    assert sorted(int(r["trial_id"]) for r in rows) == sorted(ratings)
    for row in rows:
        rating = ratings[int(row["trial_id"])].rating
        assert isinstance(rating, TlxRating) and row["synthetic"] == "True"
        assert float(row["raw"]) == pytest.approx(rating.raw) and float(row["weighted"]) == pytest.approx(rating.weighted)
    assert all(r["workload"] == "" for r in _read_csv(report_dir / "trials.csv"))  # no OWS rating: Figure 8 stays the OWS's
    stats = [s for s in _read_csv(report_dir / "group_stats.csv") if s["quantity"] == "workload_tlx_raw"]
    assert len(stats) == 2 * 2 * 5 and all(s["n"] == "1" for s in stats)  # one subject per group
    page = (report_dir / "report.html").read_text()
    assert "20 trials rated on NASA-TLX" in page and "<strong>20 of them SYNTHETIC</strong>" in page
