"""The Progress tab in a real headless Chromium: a person's trials under one name in two sessions of a store
are listed from both; an odd name is refused in the page with the name rule, nothing stored; opened to
the network, the page and the command warn that names are not authenticated."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.test_station_access import HOST, _choose, _field, _Serve
from tests.test_trainees import _person_trial, _skills
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trainees import NOT_AUTHENTICATED


def test_the_progress_tab_lists_a_trainees_trials_of_two_sessions_and_an_odd_name_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from twinscope.app.station.headless import chromium_page, wait_for_station

    store = tmp_path / "store"
    with TrialStore.open(store) as opened:
        monday, tuesday = opened.create_session("serve on Monday", "browser"), opened.create_session("serve on Tuesday", "browser")
        first = _person_trial(
            opened, monday, "Ada", benchmark=2, outcome="placed", duration=71.5, skills=_skills(25, 31, 15), path_deviation_rms_mm=6.2
        )
        second = _person_trial(
            opened, tuesday, "ada", benchmark=2, outcome="placed", duration=52.3, skills=_skills(19, 22, 11), path_deviation_rms_mm=3.9
        )
    serve = _Serve("--host", HOST, "--port", "0", "--store", str(store))
    try:
        url = serve.address(rf"open (http://{re.escape(HOST)}:\d+/\?token=[A-Za-z0-9_-]+) in a browser").group(1)
        serve.address(re.escape(f"twinscope serve: warning: {NOT_AUTHENTICATED}"))  # the command says it (once, after the address)
        with chromium_page(url, viewport={"width": 1000, "height": 800}, timeout_s=120.0) as page:
            wait_for_station(page, timeout_s=120.0)
            page.get_by_text(NOT_AUTHENTICATED).first.wait_for(timeout=120_000)  # the page too
            page.get_by_role("tab", name="Progress").click()
            page.get_by_text("2 trials in 2 sessions (1, 2) on dlr").first.wait_for(timeout=120_000)
            listed = page.locator("table").filter(has_text="deviation").first.inner_text()
            assert re.search(rf"{first}\s+{monday}\s+\d{{4}}-\d\d-\d\d \d\d:\d\d\s+b2 on\s+placed\s+71\.5", listed), listed
            assert re.search(rf"{second}\s+{tuesday}\s+\d{{4}}-\d\d-\d\d \d\d:\d\d\s+b2 on\s+placed\s+52\.3", listed), listed
            page.get_by_text(f"52.3 s (trial {second})").first.wait_for(timeout=120_000)  # the personal best

            page.get_by_role("tab", name="Trial").click()
            _choose(page, "Operator", "me (gizmo)")
            _field(page, "Your name").fill("Ada </script>")
            _field(page, "Your name").press("Tab")
            page.get_by_role("button", name="Start").click()
            page.get_by_text("Name refused").first.wait_for(timeout=120_000)
            refusal = page.locator("p", has_text="Name refused").first.inner_text()
            assert "a trainee name is 1 to 40 characters" in refusal and "'<'" in refusal and "'/'" in refusal, refusal
    finally:
        assert serve.stop() == 143  # SIGTERM
    with TrialStore.open(store) as opened:
        assert [r.trial_id for r in opened.trials(status=None)] == [first, second]  # the refused name started nothing
        assert len(opened.sessions()) == 3  # the two written and the serve's own
