"""The Progress tab's screenshot in README.md and docs/guide.md: one trainee's trials in two sessions against an expert's.

Writes a throw-away store: six trials of a trainee "Ada" on benchmark two in two station sessions
(illustrative figures written by this script, not a person's motion) and one real scripted expert
trial (``record_expert_trial``: run headless, stored synthetic). Then runs the station on it as
`twinscope serve` does and lets headless Chromium photograph the Progress tab:
docs/images/progress.png.

Run: python examples/05_progress_screenshot.py
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

from PIL import Image

from twinscope.app.station.headless import chromium_page, wait_for_station
from twinscope.app.station.page import StationUi, start_viser, stop_viser
from twinscope.app.station.progress import record_expert_trial
from twinscope.app.station.runner import Station
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import SERIES_COLUMNS

OUT = Path(__file__).resolve().parents[1] / "docs" / "images" / "progress.png"
# per session: (pick, follow_path, place) [s] and the path deviation [mm] of each trial (illustrative)
SESSIONS = (
    (((24.0, 38.0, 16.0), 7.1), ((21.0, 33.0, 15.0), 6.0), ((19.5, 30.0, 12.0), 5.4)),
    (((17.0, 26.0, 11.5), 4.8), ((15.0, 24.5, 10.0), 4.1), ((14.0, 21.0, 9.5), 3.6)),
)


def _write_trainee(store: TrialStore, name: str) -> None:
    for label, trials in zip(("serve, week 1", "serve, week 2"), SESSIONS, strict=True):
        session = store.create_session(label, "browser")
        subject = store.add_subject(session, name, "test", {"operator": "person"})
        for index, ((pick, follow, place), deviation) in enumerate(trials, start=1):
            handle = store.begin_trial(
                session,
                subject,
                benchmark=2,
                assist=True,
                trainee=name,
                seed=index,
                scene="dlr",
                trial_index=index,
                synthetic=False,
                columns=SERIES_COLUMNS,
            )
            skills = {
                s: {"duration_s": d, "force_sum": 0.0, "torque_sum": 0.0}
                for s, d in (("pick", pick), ("follow_path", follow), ("place", place))
            }
            summary = {
                "operator": "person",
                "outcome": "placed",
                "duration_s": pick + follow + place,
                "skills": skills,
                "path_deviation_rms_mm": deviation,
            }
            handle.finish("placed", summary, {})


def main() -> int:
    with tempfile.TemporaryDirectory() as folder:
        store_dir = Path(folder)
        with TrialStore.open(store_dir) as store:
            _write_trainee(store, "Ada")
        record_expert_trial(store_dir, "dlr", 2, True)
        with Station(store_dir, label="screenshot") as station:
            server = start_viser("127.0.0.1", 0)
            ui = StationUi(server, station, store_dir, "dlr")
            threading.Thread(target=ui.run, daemon=True).start()
            try:
                with chromium_page(f"http://127.0.0.1:{server.get_port()}/", viewport={"width": 1300, "height": 1500}) as page:
                    wait_for_station(page)
                    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
                    page.get_by_role("tab", name="Progress").click()
                    page.get_by_text("6 trials in 2 sessions").first.wait_for(timeout=120_000)
                    time.sleep(2.0)
                    panel = page.get_by_role("tab", name="Progress").locator(
                        "xpath=ancestor::div[contains(@class, 'mantine-Paper-root')][1]"
                    )
                    shot = panel.screenshot() if panel.count() else page.screenshot()
            finally:
                ui.stop()
                station.close()
                stop_viser(server)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    Path(OUT).write_bytes(shot)
    image = Image.open(OUT).convert("RGB")
    image.quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(OUT, optimize=True)  # a small PNG
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e3:.0f} kB, {image.size[0]} x {image.size[1]} px)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
