"""The training station's screenshots in README.md: benchmark one and two, assistance on.

Runs the station as `twinscope serve` does (simulation process, viser server, UI thread) with a
throw-away store, starts a scripted trial of the intermediate preset, pauses it when the wanted
state has lasted long enough, and lets headless Chromium photograph the page:
docs/station_benchmark1.png (picking the ring: the blue attractive cylinder over it, the yellow pad
guard, the red workspace limit) and docs/station_benchmark2.png (carrying it along the green path
fixture, with the fading TCP trace and the force arrows).

Run: python examples/01_station_screenshots.py
"""

from __future__ import annotations

import sys
import tempfile
import threading
import time
from pathlib import Path

from twinscope.app.station.headless import chromium_page, wait_for_station
from twinscope.app.station.page import StationUi, start_viser, stop_viser
from twinscope.app.station.runner import Station, StationSettings

DOCS = Path(__file__).resolve().parents[1] / "docs"
SHOTS = {1: ("x_y_perfectly_over_ring", 1.0), 2: ("transition_with_spline", 6.0)}  # state, seconds into it [s]


def _pause_in(station: Station, state: str, after_s: float, timeout_s: float = 240.0) -> None:
    """Pause the running trial `after_s` of simulated time into `state`."""
    deadline = time.time() + timeout_s
    seq = 0
    while time.time() < deadline:
        snapshot = station.snapshot(seq)
        if snapshot is not None:
            seq = snapshot.seq
            entered = [t for name, t in snapshot.visited if name == state]
            if snapshot.phase == "running" and entered and snapshot.t >= entered[-1] + after_s:
                station.pause(True)
                return
        time.sleep(0.005)
    raise TimeoutError(f"the trial did not reach {state}")


def main() -> int:
    with tempfile.TemporaryDirectory() as folder:
        store = Path(folder)
        with Station(store, label="screenshots") as station:
            server = start_viser("127.0.0.1", 0)
            ui = StationUi(server, station, store, "dlr")
            threading.Thread(target=ui.run, daemon=True).start()
            try:
                with chromium_page(f"http://127.0.0.1:{server.get_port()}/", viewport={"width": 1400, "height": 860}) as page:
                    wait_for_station(page)
                    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
                    for benchmark, (state, after_s) in SHOTS.items():
                        station.start(StationSettings(benchmark=benchmark, assist=True, trainee="intermediate", seed=0))
                        _pause_in(station, state, after_s)
                        page.get_by_text("paused · trial").first.wait_for(timeout=120_000)
                        time.sleep(3.0)  # the last frames and the panel
                        out = DOCS / f"station_benchmark{benchmark}.png"
                        page.screenshot(path=str(out))
                        print(f"wrote {out}")
                        station.abort("screenshot taken")
                        while station.phase != "idle":
                            time.sleep(0.1)
            finally:
                ui.stop()
                station.close()  # before the server: its last event still updates the page
                stop_viser(server)
    return 0


if __name__ == "__main__":
    sys.exit(main())
