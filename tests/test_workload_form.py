"""The station's NASA-TLX form in a real headless Chromium: a person's trial ends with it, the rating is
stored (once, though a second tab submits too) and `twinscope report --session N` shows it."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from tests.test_project import _twinscope
from tests.test_study import _read_csv
from tests.test_web import SMALL, _choose, _field, server  # noqa: F401  # server: the fixture
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.station.workload_form import UNANSWERED, WorkloadForm, pair_label
from twinscope.app.trials.store import SeriesColumn, TrialStore
from twinscope.app.trials.workload_scales import PAIRS, SUBSCALE_LABELS, SUBSCALES, TlxRating

RATINGS = {"mental_demand": 70, "physical_demand": 20, "temporal_demand": 45, "performance": 30, "effort": 65, "frustration": 5}
RANKING = ("effort", "mental_demand", "temporal_demand", "performance", "physical_demand", "frustration")  # who wins each pair
RAW = (70 + 20 + 45 + 30 + 65 + 5) / 6
WEIGHTED = (5 * 65 + 4 * 70 + 3 * 45 + 2 * 30 + 1 * 20 + 0 * 5) / 15  # effort 5, mental 4, temporal 3, performance 2, physical 1


def _slider_box(page: Any, label: str) -> Any:
    """The number box beside a labelled slider (the slider's own input is hidden)."""
    return page.locator(".mantine-Flex-root", has=page.get_by_text(label, exact=True)).last.locator("input:not([type=hidden])").first


def test_a_persons_trial_ends_with_the_nasa_tlx_form_and_its_rating_lands_once_in_store_and_report(server: tuple, tmp_path: Path) -> None:  # noqa: F811
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from twinscope.app.station.headless import chromium_page, wait_for_station

    url, store, _, _ = server
    with chromium_page(url, viewport={"width": 1100, "height": 900}, timeout_s=120.0) as page:
        wait_for_station(page)
        _choose(page, "Workload scale", "NASA-TLX")
        page.get_by_text("the next trials are rated on NASA-TLX").first.wait_for(timeout=60_000)
        _choose(page, "Operator", "me (gizmo)")
        _field(page, "Your name").fill("Mia")
        _field(page, "Your name").press("Tab")
        _field(page, "Time limit [s]").fill("2")
        _field(page, "Time limit [s]").press("Tab")
        time.sleep(0.5)
        page.get_by_role("button", name="Start").click()
        page.get_by_text("Rate trial 1 on NASA-TLX, then Submit.").wait_for(timeout=180_000)  # the trial timed out: the form

        for name, value in RATINGS.items():
            box = _slider_box(page, SUBSCALE_LABELS[name])
            box.fill(str(value))
            box.press("Tab")
        page.get_by_text("Pairwise: which contributed more? (optional)").click()
        for pair in PAIRS:
            winner = min(pair, key=RANKING.index)
            _choose(page, pair_label(pair), SUBSCALE_LABELS[winner].split(" (")[0])
        time.sleep(1.0)  # the last values reach the server before the click
        page.get_by_role("button", name="Submit rating").click()
        page.get_by_text("Trial 1: rating saved (NASA-TLX raw 39.2, weighted 54.7 of 100).").wait_for(timeout=60_000)

        other = page.context.browser.new_page(viewport=SMALL)  # a second tab submits for the same trial
        other.set_default_timeout(120_000)
        other.goto(url)
        wait_for_station(other)
        other.get_by_role("button", name="Submit rating").click()
        other.get_by_text("Rating not saved").first.wait_for(timeout=60_000)
        assert other.get_by_text("trial 1 was already rated (nasa-tlx").count() >= 1
        other.close()

    with TrialStore.open(store) as opened:
        (trial,) = opened.trials()
        stored = opened.workload_rating(trial.trial_id)
        rows = opened._read("SELECT count(*) AS n FROM workload_ratings")[0]["n"]
    assert (trial.outcome, trial.trainee, trial.synthetic) == ("timeout", "Mia", False)
    assert rows == 1  # the second tab's submit stored nothing
    assert stored is not None and not stored.synthetic and stored.rater.startswith("client ")
    rating = stored.rating
    assert isinstance(rating, TlxRating) and rating.subscales() == RATINGS
    assert rating.weights is not None and rating.weights.counts() == {name: 5 - RANKING.index(name) for name in SUBSCALES}
    assert rating.raw == pytest.approx(RAW) and rating.weighted == pytest.approx(WEIGHTED)
    assert trial.summary is not None and trial.summary["workload"] == pytest.approx(RAW)

    out = tmp_path / "report"
    subprocess.run(
        [*_twinscope(), "report", str(store), "--session", str(trial.session_id), "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    (row,) = _read_csv(out / "workload_tlx.csv")
    assert (row["subject"], row["synthetic"], row["rater"]) == ("Mia", "False", stored.rater)
    assert float(row["raw"]) == pytest.approx(RAW) and float(row["weighted"]) == pytest.approx(WEIGHTED)
    assert {name: int(row[name]) for name in SUBSCALES} == RATINGS
    page_text = (out / "report.html").read_text()
    assert "<strong>0 of them SYNTHETIC</strong>" in page_text and f"person ({stored.rater})" in page_text


class _Tab(SimpleNamespace):
    """A browser tab as the form's callbacks see it: its id, and the notifications it was shown."""

    def __init__(self, client_id: int) -> None:
        super().__init__(client_id=client_id, notes=[])

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


def test_the_form_refuses_half_answered_comparisons_and_off_grid_values_and_stores_nothing(tmp_path: Path) -> None:
    """No browser: the form's callbacks on a real viser server and store."""
    import viser

    store_dir = tmp_path / "store"
    with TrialStore.open(store_dir) as store:
        session = store.create_session("station", "browser", workload_scale="nasa-tlx")
        with store.begin_trial(session, None, benchmark=2, assist=True, trainee="Mia", seed=0, scene="dlr", trial_index=None,
                               synthetic=False, columns=(SeriesColumn(name="t", kind="float64"),)) as handle:  # fmt: skip
            handle.finish("timeout", {"workload": None}, {})
    tab = _Tab(7)
    saved: list[bool] = []
    viser_server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        form = WorkloadForm(viser_server.gui, store_dir, lambda: session, lambda client, title, body, **_: client.add_notification(title, body),
                            lambda: saved.append(True))  # fmt: skip
        form.add_scale_choice()
        form.add_form()
        form.open(handle.trial_id)
        assert form.folder.visible and form.pairs_folder.visible and not form.ows.visible  # the session's scale: NASA-TLX
        for name, value in RATINGS.items():
            form.tlx[name].value = value
        form.pairs[PAIRS[0]].value = "mental demand"  # one of 15 answered
        form._on_submit(SimpleNamespace(client=tab, client_id=7))  # type: ignore[arg-type]
        form.pairs[PAIRS[0]].value = UNANSWERED
        form.tlx["effort"].value = 53  # typed into the number box: off the grid
        form._on_submit(SimpleNamespace(client=tab, client_id=7))  # type: ignore[arg-type]
        assert [title for title, _ in tab.notes] == ["Rating not saved"] * 2
        assert tab.notes[0][1].startswith("TlxWeights: needs all 15 pairwise choices; 14 unanswered: mental_demand or temporal_demand")
        assert tab.notes[1][1] == "TlxRating.effort must be a multiple of 5 from 0 to 100, got 53"
        with TrialStore.open(store_dir) as store:
            assert store.workload_rating(handle.trial_id) is None and not saved
        form.tlx["effort"].value = 65
        form._on_submit(SimpleNamespace(client=tab, client_id=7))  # type: ignore[arg-type]
        assert tab.notes[-1] == ("Rating saved", f"trial {handle.trial_id}: NASA-TLX raw 39.2 of 100") and saved == [True]
    finally:
        viser_server.stop()
    with TrialStore.open(store_dir) as store:
        stored = store.workload_rating(handle.trial_id)
    assert stored is not None and stored.rater == "client 7" and isinstance(stored.rating, TlxRating)
    assert stored.rating.subscales() == RATINGS and stored.rating.weights is None  # no comparisons: raw only
