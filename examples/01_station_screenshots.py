"""The training station's screenshots in README.md and docs/guide.md.

Runs the station as `twinscope serve` does (simulation process, viser server, UI thread) with a
throw-away store, starts scripted trials of the intermediate preset (assistance on), pauses each
when the wanted state has lasted long enough, and lets headless Chromium (1280 x 720) photograph
the page into docs/images/: station_benchmark1.png (benchmark one, endoscope view: the blue
attractive cylinder over the ring, the yellow pad guard, the red workspace limit), and benchmark
two with the ring carried along the green path fixture in each view, station_endoscope.png (the
first view, through the endoscope's port) and station_free.png (nearly from above). The PNGs are
stored with a 256-colour palette to keep them small.

Run: python examples/01_station_screenshots.py
"""

from __future__ import annotations

import io
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import NamedTuple

from PIL import Image

from twinscope.app.station.headless import chromium_page, wait_for_station
from twinscope.app.station.page import StationUi, start_viser, stop_viser
from twinscope.app.station.runner import Station, StationSettings

IMAGES = Path(__file__).resolve().parents[1] / "docs" / "images"


class Shot(NamedTuple):
    benchmark: int
    state: str  # photographed this far into this SCT state
    after_s: float  # [s] of simulated time
    views: dict[str, str]  # view -> file name


SHOTS = (
    Shot(1, "x_y_perfectly_over_ring", 1.0, {"endoscope": "station_benchmark1.png"}),
    Shot(2, "transition_with_spline", 6.0, {"endoscope": "station_endoscope.png", "free": "station_free.png"}),
)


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


def _save(png: bytes, out: Path) -> None:
    Image.open(io.BytesIO(png)).convert("RGB").quantize(colors=256).save(out, optimize=True)
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB)")


def main() -> int:
    IMAGES.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        store = Path(folder)
        with Station(store, label="screenshots") as station:
            server = start_viser("127.0.0.1", 0)
            ui = StationUi(server, station, store, "dlr")
            threading.Thread(target=ui.run, daemon=True).start()
            try:
                with chromium_page(f"http://127.0.0.1:{server.get_port()}/", viewport={"width": 1280, "height": 720}) as page:
                    wait_for_station(page)
                    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")
                    for shot in SHOTS:
                        station.start(StationSettings(benchmark=shot.benchmark, assist=True, trainee="intermediate", seed=0))
                        _pause_in(station, shot.state, shot.after_s)
                        page.get_by_text("paused · trial").first.wait_for(timeout=120_000)
                        for view, name in shot.views.items():
                            page.get_by_role("button", name=view, exact=True).click()
                            page.mouse.move(5, 5)  # no hint of the view buttons over the panel
                            time.sleep(3.0)  # the camera's move, the last frames and the panel
                            _save(page.screenshot(), IMAGES / name)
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
