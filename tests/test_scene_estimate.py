"""The scene estimate: the committed dlr scene is its output; its fits and its TOML writer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.scene_estimate import consensus_point, estimate_scene, fit_sine, scene_toml
from twinscope.twin.errors import AssetError
from twinscope.twin.scene import Scene, load_scene

TOLERANCE = 2e-4  # [m]: the scene file holds 0.1 mm


def test_the_committed_dlr_scene_is_the_estimate_from_the_logs(dlr_dataset: Path, scene: Scene, tmp_path: Path) -> None:
    estimate = estimate_scene(dlr_dataset)
    assert len(estimate.trials) == 16 and len(estimate.placed_trials) == 13
    assert {name for name, _ in estimate.skipped} == {"VP3_spline_with_1", "VP3_spline_with_3", "VP3_spline_without_1", "VP3_without_1"}
    assert scene.pad.top_z == pytest.approx(estimate.pad_top, abs=TOLERANCE)
    np.testing.assert_allclose(scene.ring("ring").center, estimate.ring_center, atol=TOLERANCE)
    np.testing.assert_allclose(scene.pin("goal").base, estimate.goal_pin, atol=TOLERANCE)
    np.testing.assert_allclose(scene.start.tcp_position, estimate.start_position, atol=TOLERANCE)
    path = scene.path
    fit = estimate.path
    for key in ("x_start", "x_end", "y_center", "amplitude", "z"):
        assert getattr(path, key) == pytest.approx(getattr(fit, key), abs=TOLERANCE), key
    assert scene.logs.tcp_yaw == pytest.approx(estimate.tcp_yaw, abs=1e-3)
    # the logged frame turned about the jaws makes the implied goal pins agree far better
    assert estimate.pin_spread_m < 0.6 * estimate.pin_spread_untuned_m
    assert math.degrees(estimate.tcp_yaw) == pytest.approx(92.0, abs=5.0)
    # the layout stays valid: pins on the pad, the ring clear of every pin
    for pin in scene.pins:
        assert pin.base[2] == pytest.approx(scene.pad.top_z)
        gap = math.dist(pin.base[:2], scene.ring("ring").center[:2])
        assert gap > scene.ring("ring").major_radius + scene.ring("ring").tube_radius + pin.radius
    # writing the estimate into the committed file changes nothing
    written = tmp_path / "dlr.toml"
    label = "dlr-dataset: VP3, VP9"
    written.write_text(scene_toml(estimate, scene, label))
    assert written.read_text() == scene.source.read_text()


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
