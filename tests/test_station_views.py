"""The station's views: the endoscope's port and both cameras framed on the pad, the first-run guidance,
and the message while the simulation compiles; one real headless-Chromium page reads them back."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from twinscope.app.station import firstrun
from twinscope.app.station.headless import CHROMIUM
from twinscope.app.station.views import VIEWS, CameraPose, Viewport, camera_pose, endoscope_port, pad_corners, project
from twinscope.twin.errors import ParameterError
from twinscope.twin.scene import load_scene

VIEWPORT = {"width": 1280, "height": 720}  # the browser page [CSS px]


def _R_world_camera(wxyz: np.ndarray) -> np.ndarray:
    """The rotation of a unit quaternion (w, x, y, z), written out (not the project's helper)."""
    w, x, y, z = wxyz / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pixels(corners: np.ndarray, position: np.ndarray, wxyz: np.ndarray, fov: float, width: float, height: float) -> np.ndarray:
    """World points through viser's camera (OpenCV axes: x right, y down, z forward; vertical fov) to pixels."""
    p_camera = (corners - position) @ _R_world_camera(wxyz)  # R^T (p - t), row-wise
    assert (p_camera[:, 2] > 0).all(), "the pad is behind the camera"
    f = 0.5 * height / math.tan(0.5 * fov)
    return np.stack((0.5 * width + f * p_camera[:, 0] / p_camera[:, 2], 0.5 * height + f * p_camera[:, 1] / p_camera[:, 2]), axis=1)


def _hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of 2-D points (monotone chain, shoelace)."""
    pts = sorted(map(tuple, points))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0]) <= 0:
                out.pop()
            out.append(p)
        return out

    hull = half(pts)[:-1] + half(pts[::-1])[:-1]
    xs, ys = np.array([p[0] for p in hull]), np.array([p[1] for p in hull])
    return 0.5 * abs(float(np.dot(xs, np.roll(ys, 1)) - np.dot(ys, np.roll(xs, 1))))


def _corners_of_pad(scene_name: str) -> np.ndarray:
    """The pad box's corners from the scene file's numbers (centre, size)."""
    pad = load_scene(scene_name).pad
    cx, cy, cz = pad.center
    sx, sy, sz = pad.size
    return np.array([(cx + a * sx / 2, cy + b * sy / 2, cz + c * sz / 2) for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])


@pytest.mark.parametrize("scene_name", ["dlr", "peg_transfer"])
@pytest.mark.parametrize("size", [(1280, 720), (1400, 900)])
def test_both_views_frame_the_pad_left_of_the_panel(scene_name: str, size: tuple[int, int]) -> None:
    scene = load_scene(scene_name)
    viewport = Viewport(width=size[0], height=size[1])
    corners = _corners_of_pad(scene_name)
    assert np.allclose(np.sort(pad_corners(scene), axis=0), np.sort(corners, axis=0))
    for view in VIEWS:
        pose = camera_pose(view, scene, viewport)
        forward = np.array(pose.look_at) - np.array(pose.position)
        # an independent camera: viser's quaternion from look-at (x right, y down, z forward)
        z = forward / np.linalg.norm(forward)
        x = np.cross(z, np.array(pose.up))
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack((x, y, z), axis=1)
        w = math.sqrt(max(0.0, 1.0 + np.trace(R))) / 2
        wxyz = np.array((w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)))
        px = _pixels(corners, np.array(pose.position), wxyz, pose.fov, *size)
        assert np.allclose(px, project(corners, pose, viewport), atol=1e-6)
        assert px[:, 0].min() > 0 and px[:, 0].max() < size[0] - viewport.panel_px, (view, px)
        assert px[:, 1].min() > 0 and px[:, 1].max() < size[1], (view, px)
        assert _hull_area(px) >= 0.2 * size[0] * size[1], view
        centre = 0.5 * (px.min(axis=0) + px.max(axis=0))
        assert abs(centre[0] - 0.5 * (size[0] - viewport.panel_px)) < 0.05 * size[0], (view, centre)
    trocar = project(np.array([scene.trocar.position]), camera_pose("free", scene, viewport), viewport)[0]
    assert 0 < trocar[0] < size[0] - viewport.panel_px and 0 < trocar[1] < size[1]  # the free view shows the trocar


def test_the_endoscope_comes_in_through_its_own_port_at_a_laparoscope_angle() -> None:
    scene = load_scene("dlr")
    port = endoscope_port(scene)
    pad_top = np.array((*scene.pad.center[:2], scene.pad.top_z))
    assert port.position[2] == pytest.approx(scene.trocar.position[2])  # on the body wall, as the instrument's trocar
    assert 0.05 < np.linalg.norm(np.subtract(port.position, scene.trocar.position)[:2]) < 0.25  # beside it
    tilt = math.degrees(math.acos(-port.axis[2]))
    assert 30.0 <= tilt <= 45.0
    pose = camera_pose("endoscope", scene)
    tip = np.array(pose.position)
    assert 0.10 <= np.linalg.norm(tip - pad_top) <= 0.20
    along = np.cross(tip - np.array(port.position), np.array(port.axis))
    assert np.linalg.norm(along) < 1e-9  # the tip is on the port's axis
    assert math.degrees(pose.fov) == pytest.approx(70.0)
    assert pose.up == (0.0, 0.0, 1.0)


def test_a_bad_view_or_viewport_is_named() -> None:
    with pytest.raises(ParameterError, match="unknown view 'top'; views are: endoscope, free"):
        camera_pose("top", load_scene("dlr"))  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="panel_px"):
        Viewport(width=300, height=200)


def test_the_compile_line_is_said_only_when_the_cache_is_cold(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert firstrun.compile_notice("serve", cached=True) is None
    assert firstrun.compile_notice("trial", cached=False) == (
        "twinscope trial: compiling the simulation's kernels (first start only, about a minute)"
    )
    module = tmp_path / "cold_kernels.py"
    module.write_text("from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))  # numba caches it in tmp_path/__pycache__
    assert not firstrun.kernels_cached(("cold_kernels",))
    import cold_kernels  # type: ignore[import-not-found]

    assert cold_kernels.twice(2) == 4  # compiled and written to the cache
    assert firstrun.kernels_cached(("cold_kernels",))
    time.sleep(0.01)
    module.write_text(module.read_text() + "\n")  # a changed source: numba compiles again
    assert not firstrun.kernels_cached(("cold_kernels",))


def _camera(server: Any) -> Any:
    (client,) = server.get_clients().values()
    return client.camera


def test_the_page_shows_the_guidance_and_frames_the_pad_in_both_views(tmp_path: Path) -> None:
    """A real page: the preparing message before the station, then the guidance; each view's camera (read back
    from viser) projects the pad's corners to at least 20 % of the canvas, all of it left of the panel's rect."""
    pytest.importorskip("playwright.sync_api")
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    import viser

    from twinscope.app.station.headless import chromium_page, wait_for_station
    from twinscope.app.station.page import StationUi
    from twinscope.app.station.runner import Station

    store = tmp_path / "store"
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    station = Station(store, realtime=False)
    corners = _corners_of_pad("dlr")
    try:
        preparing = server.gui.add_markdown(firstrun.PREPARING)
        with chromium_page(f"http://127.0.0.1:{server.get_port()}/", viewport=VIEWPORT, timeout_s=120.0) as page:
            page.get_by_text("Preparing the simulation").first.wait_for(timeout=120_000)
            station.open()
            preparing.remove()
            ui = StationUi(server, station, store, "dlr")
            threading.Thread(target=ui.run, daemon=True).start()  # the UI thread, as serve() starts it
            wait_for_station(page, timeout_s=120.0)
            page.get_by_text("First time here?").first.wait_for(timeout=120_000)
            assert page.get_by_text("Preparing the simulation").count() == 0
            panel = page.locator(".mantine-Paper-root", has=page.get_by_role("button", name="Start")).last.bounding_box()
            canvas = page.locator("canvas").first.bounding_box()
            assert panel is not None and canvas is not None

            def shows(view: str) -> bool:
                camera = _camera(server)  # framed for the canvas size the browser reports
                expected = camera_pose(view, ui.view.scene, Viewport(width=camera.image_width, height=camera.image_height))  # type: ignore[arg-type]
                return bool(np.allclose(camera.position, expected.position, atol=1e-4))

            def seen() -> str:
                camera = _camera(server)
                return f"camera at {np.round(camera.position, 4)} for {camera.image_width}x{camera.image_height} px, the tab chose {ui.client_views()}"

            def report() -> None:
                """Make the page send its camera (a resize does): a loaded page can apply a camera and not report it."""
                page.set_viewport_size({"width": VIEWPORT["width"] - 1, "height": VIEWPORT["height"]})
                time.sleep(0.5)
                page.set_viewport_size(VIEWPORT)

            def until(check: Any, timeout_s: float) -> bool:
                deadline, nudged = time.time() + timeout_s, False
                while time.time() < deadline and not check():
                    if not nudged and time.time() > deadline - timeout_s / 2:
                        report()
                        nudged = True
                    time.sleep(0.2)
                return bool(check())

            def steady(view: str) -> bool:  # a page still settling may show its initial camera for a moment
                held = time.time() + 1.5
                while shows(view) and time.time() < held:
                    time.sleep(0.1)
                return shows(view)

            def choose(view: str) -> None:
                """Click the view's button until the page shows it. A loaded, software-rendered page can lose a camera
                the server set (CI; here 3 of 7 runs at load 4 to 7); a person clicks again, so does the test."""
                for _ in range(3):
                    page.get_by_role("button", name=view, exact=True).click()
                    if until(lambda: steady(view), timeout_s=30.0):
                        return
                raise AssertionError(f"the camera did not take the {view} view in 3 clicks: {seen()}")

            def framed(view: str) -> None:
                assert steady(view), f"the camera is not at the {view} view: {seen()}"
                camera = _camera(server)
                px = _pixels(corners, camera.position, camera.wxyz, camera.fov, camera.image_width, camera.image_height)
                px = px * np.array((canvas["width"] / camera.image_width, canvas["height"] / camera.image_height))
                area = _hull_area(px) / (canvas["width"] * canvas["height"])
                assert area >= 0.2, (view, area, px)
                assert px[:, 0].min() > canvas["x"] and px[:, 1].min() > canvas["y"], (view, px)
                assert px[:, 0].max() < panel["x"] and px[:, 1].max() < canvas["y"] + canvas["height"], (view, px, panel)

            assert until(lambda: steady("endoscope"), timeout_s=60.0), f"the first load's camera is not the endoscope's: {seen()}"
            framed("endoscope")  # the first load's view, framed for this canvas
            choose("free")
            framed("free")
            page.mouse.move(300, 400)
            page.mouse.down()
            page.mouse.move(500, 300, steps=8)  # the user orbits away
            page.mouse.up()
            assert until(lambda: not shows("free"), timeout_s=60.0), f"the orbit did not move the camera: {seen()}"
            choose("endoscope")
            framed("endoscope")  # chosen again, the endoscope is back at its port
            ui.stop()
    finally:
        station.close()
        server.stop()


def test_a_point_on_the_line_of_sight_projects_to_the_viewport_centre() -> None:
    pose = CameraPose(position=(0.0, 0.0, 1.0), look_at=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov=1.0)
    assert project(np.array([[0.0, 0.0, 0.0]]), pose, Viewport(width=800, height=600)) == pytest.approx(np.array([[400.0, 300.0]]))
