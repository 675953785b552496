"""The scene estimate: the committed dlr scene is its output; its fits and its TOML writer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.scene_estimate import SceneEstimateError, consensus_point, estimate_scene, fit_sine, scene_toml
from twinscope.twin.errors import AssetError
from twinscope.twin.scene import Scene, load_scene

TOLERANCE = 2e-4  # [m]: the scene file holds 0.1 mm
MOVED = 5e-4  # [m] how far the physical events moved the pad, ring and pin from the committed file's (0.1-0.3 mm)
PATH_MOVED = 2e-3  # [m] and the path's sine (up to 1.4 mm, its height)


def test_the_committed_dlr_scene_agrees_with_the_estimate_from_the_logs(dlr_dataset: Path, scene: Scene) -> None:
    """dlr.toml was written by the estimator when it took the grasp from the logged SCOPE states and paired
    the cut-short logs' states by time stamps; the physical events add the two cut-short logs' releases
    (15 placed trials, not 13) and leave their tails' states out of the path fit. Within these
    tolerances the file still is the estimate; writing the estimate into it (`twinscope estimate-scene
    ../shared/dlr-dataset --out assets/scenes/dlr.toml`) makes it exact again (docs/calibration.md#scene-estimate)."""
    estimate = estimate_scene(dlr_dataset)
    assert len(estimate.trials) == 16 and len(estimate.placed_trials) == 15
    assert {name for name, _ in estimate.skipped} == {"VP3_spline_with_1", "VP3_spline_with_3", "VP3_spline_without_1", "VP3_without_1"}
    # positions: the jaws' close with hysteresis comes 0.01-0.03 s after the old threshold's, the TCP still settling
    assert scene.pad.top_z == pytest.approx(estimate.pad_top, abs=MOVED)
    np.testing.assert_allclose(scene.ring("ring").center, estimate.ring_center, atol=MOVED)
    np.testing.assert_allclose(scene.pin("goal").base, estimate.goal_pin, atol=MOVED)
    np.testing.assert_allclose(scene.start.tcp_position, estimate.start_position, atol=TOLERANCE)
    assert estimate.path is not None  # 543 fewer samples: the cut-short logs' last state is no longer held over their tails
    for key in ("x_start", "x_end", "y_center", "amplitude", "z"):
        assert getattr(scene.path, key) == pytest.approx(getattr(estimate.path, key), abs=PATH_MOVED), key
    assert math.degrees(scene.logs.tcp_yaw) == pytest.approx(math.degrees(estimate.tcp_yaw), abs=3.0)
    # the logged frame turned about the jaws makes the implied goal pins agree far better
    assert estimate.pin_spread_m < 0.7 * estimate.pin_spread_untuned_m
    assert math.degrees(estimate.tcp_yaw) == pytest.approx(92.0, abs=5.0)
    # the layout stays valid: pins on the pad, the ring clear of every pin
    for pin in scene.pins:
        assert pin.base[2] == pytest.approx(scene.pad.top_z)
        gap = math.dist(pin.base[:2], scene.ring("ring").center[:2])
        assert gap > scene.ring("ring").major_radius + scene.ring("ring").tube_radius + pin.radius


def test_the_written_scene_holds_the_estimate_and_keeps_every_other_key(dlr_dataset: Path, scene: Scene, tmp_path: Path) -> None:
    estimate = estimate_scene(dlr_dataset)
    text = scene_toml(estimate, scene, "dlr-dataset: VP3, VP9")
    written = tmp_path / "dlr.toml"
    written.write_text(text.replace('urdf = "mirosurge"', f'urdf = "{scene.robot.urdf_path}"'))
    loaded = load_scene(written)
    assert loaded.pad.top_z == pytest.approx(estimate.pad_top, abs=1e-4)
    np.testing.assert_allclose(loaded.pin("goal").base, estimate.goal_pin, atol=1e-4)
    np.testing.assert_allclose(loaded.ring("ring").center, estimate.ring_center, atol=1e-4)
    assert estimate.path is not None and loaded.path.z == pytest.approx(estimate.path.z, abs=1e-4)
    assert loaded.logs.tcp_yaw == pytest.approx(estimate.tcp_yaw, abs=1e-4)
    # every line the estimate does not write is the template's
    kept = [line for line in scene.source.read_text().splitlines() if not line.lstrip().startswith("# estimate-scene:")]
    lines = text.splitlines()
    assert sum(line in lines for line in kept) >= len(kept) - 15  # the 14 written values (and the [logs] block)
    # written again over itself, nothing changes
    assert scene_toml(estimate, loaded, "dlr-dataset: VP3, VP9").replace(f'urdf = "{scene.robot.urdf_path}"', 'urdf = "mirosurge"') == text


def test_a_scene_from_one_participant_keeps_the_templates_closing_axis(dlr_dataset: Path, scene: Scene) -> None:
    """The leave-one-participant-out estimator: only the named participants' trials, tcp_yaw from the template."""
    for participant in ("VP3", "VP9"):
        estimate = estimate_scene(dlr_dataset, participants={participant}, fit_tcp_yaw=False)
        assert estimate.trials and all(name.startswith(f"{participant}_") for name in estimate.trials)
        assert estimate.tcp_yaw == scene.logs.tcp_yaw and not estimate.tcp_yaw_fitted
    with pytest.raises(SceneEstimateError, match=r"no trials of VP7; participants are: VP3, VP9"):
        estimate_scene(dlr_dataset, participants={"VP7", "VP9"})
    refitted = estimate_scene(dlr_dataset, participants={"VP9"})
    assert refitted.tcp_yaw_fitted and abs(refitted.tcp_yaw - scene.logs.tcp_yaw) > math.radians(10.0)  # barely identified by one


def test_the_sine_fit_recovers_a_mirrored_period() -> None:
    rng = np.random.default_rng(3)
    x = rng.uniform(0.33, 0.40, 400)
    y = -0.38 - 0.0135 * np.sin(2.0 * math.pi * (x - 0.318) / 0.088) + rng.normal(0.0, 2e-4, x.size)
    fit = fit_sine(np.column_stack([x, y, np.full_like(x, 0.205)]), "synthetic")
    assert fit.amplitude == pytest.approx(-0.0135, abs=3e-4)
    assert (fit.x_start, fit.x_end, fit.y_center) == pytest.approx((0.318, 0.406, -0.38), abs=1e-3)
    assert fit.rms_m < 3e-4


def test_the_consensus_point_ignores_an_outlier() -> None:
    rng = np.random.default_rng(5)
    points = np.vstack([rng.normal((0.40, -0.385), 0.001, (12, 2)), [[0.41, -0.37]]])
    centre, inliers = consensus_point(points, 0.0035)
    assert inliers == 12
    assert math.dist(centre, (0.40, -0.385)) < 0.002


def test_a_scene_with_a_signed_amplitude_and_a_log_frame_loads(scene: Scene, tmp_path: Path) -> None:
    text = scene.source.read_text().replace('urdf = "../robots/mirosurge.urdf"', f'urdf = "{scene.robot.urdf_path}"')
    path = tmp_path / "scene.toml"
    path.write_text(text)
    loaded = load_scene(path)
    assert loaded.path.amplitude < 0.0
    T = loaded.logs.T_logtcp_tcp
    np.testing.assert_allclose(T[:3, 2], (0.0, 0.0, 1.0), atol=1e-12)  # a turn about the jaws' axis
    path.write_text(text.replace(f"tcp_yaw = {_yaw_text(text)}", 'tcp_yaw = "ninety"'))
    with pytest.raises(AssetError, match=r"\[logs.tcp_yaw\] must be a finite number"):
        load_scene(path)


def _yaw_text(text: str) -> str:
    return next(line.split("=", 1)[1].strip() for line in text.splitlines() if line.startswith("tcp_yaw"))
