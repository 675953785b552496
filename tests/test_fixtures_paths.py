"""Paths and the path-following fixture's closest-point tracking (true closest point, no branch jumps); the
one curve pooled from several sessions' logged closest points, and the scene's path-fixture curve from the logs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.dlr_logs import find_trial_folders, read_trial
from twinscope.fixtures import (
    FixtureParameterError,
    PathParams,
    PathTracker,
    PolynomialCurve,
    SineCurve,
    SplineCurve,
    pool_sessions,
)
from twinscope.scope.sct import load_benchmark
from twinscope.twin.scene import Scene


@pytest.fixture(scope="module")
def sine(scene: Scene) -> SineCurve:
    return SineCurve.from_scene(scene.path)


def _curves(sine: SineCurve) -> list:
    waypoints = tuple(tuple(p) for p in sine.points(np.linspace(0.0, 1.0, 9)))
    return [
        sine,
        PolynomialCurve(coefficients=((0.325, 0.075), (-0.381, 0.02, -0.05, 0.03), (0.205, 0.0, 0.01))),
        SplineCurve(waypoints=waypoints),
    ]


def _max_curvature(curve, samples: int = 20001) -> float:
    kappa = 0.0
    for s in np.linspace(0.0, 1.0, samples):
        _, d1, d2 = curve.evaluate(float(s))
        d1, d2 = np.array(d1), np.array(d2)
        kappa = max(kappa, np.linalg.norm(np.cross(d1, d2)) / np.linalg.norm(d1) ** 3)
    return kappa


def test_sine_curve_is_the_scene_path(scene: Scene, sine: SineCurve) -> None:
    s = np.linspace(0.0, 1.0, 101)
    np.testing.assert_allclose(sine.points(s), scene.path.point(s), atol=1e-15)
    np.testing.assert_allclose([sine.evaluate(float(x))[0] for x in s], scene.path.point(s), atol=1e-15)


def test_curve_derivatives_match_finite_differences(sine: SineCurve) -> None:
    h = 1e-6
    for curve in _curves(sine):
        for s in np.linspace(0.01, 0.99, 37):
            s = float(s)
            c, d1, d2 = (np.array(v) for v in curve.evaluate(s))
            cp, d1p, _ = (np.array(v) for v in curve.evaluate(s + h))
            cm, d1m, _ = (np.array(v) for v in curve.evaluate(s - h))
            np.testing.assert_allclose(d1, (cp - cm) / (2 * h), atol=1e-6)
            np.testing.assert_allclose(d2, (d1p - d1m) / (2 * h), atol=1e-4 * max(1.0, np.abs(d2).max()))
            np.testing.assert_allclose(curve.points(np.array([s]))[0], c, atol=1e-14)


def test_spline_passes_through_its_waypoints(sine: SineCurve) -> None:
    spline = _curves(sine)[2]
    for u, w in zip(spline._breaks, spline.waypoints, strict=True):
        np.testing.assert_allclose(spline.evaluate(u)[0], w, atol=1e-14)


def test_tracked_point_is_the_true_closest_point_and_moves_no_more_than_the_geometry_allows(sine: SineCurve) -> None:
    """A POI wandering within 3 mm of the path while progressing along it at about 5 cm/s.

    Projection onto a curve is 1/(1 - kappa d)-Lipschitz for a POI at distance d < 1/kappa (kappa the
    curvature): on the concave side the closest point moves a little more than the POI, never more.
    """
    rng = np.random.default_rng(11)
    tracker = PathTracker(PathParams(curve=sine, td_af=0.001))
    kappa = _max_curvature(sine)
    dense_s = np.linspace(0.0, 1.0, 100001)
    dense = sine.points(dense_s)
    offset = np.zeros(3)
    s_true = 0.02
    p_prev = c_prev = None
    checked = 0
    for k in range(2400):
        s_true += 0.05 * 1e-3 / np.linalg.norm(sine.evaluate(s_true)[1])  # 5 cm/s along the path
        offset = np.clip(offset + rng.normal(scale=1e-4, size=3), -0.0017, 0.0017)  # |offset| <= 3 mm
        p = np.array(sine.evaluate(min(s_true, 1.0))[0]) + offset
        c = np.array(sine.evaluate(tracker.update(tuple(p)))[0])
        if k % 20 == 0:
            nearest = dense[np.argmin(((dense - p) ** 2).sum(axis=1))]
            assert np.linalg.norm(c - nearest) <= 2e-6
            assert np.linalg.norm(p - c) <= np.linalg.norm(p - nearest) + 1e-12
            checked += 1
        if p_prev is not None:
            d = max(np.linalg.norm(p - c), np.linalg.norm(p_prev - c_prev))
            assert kappa * d < 1.0
            bound = np.linalg.norm(p - p_prev) / (1.0 - kappa * d)
            assert np.linalg.norm(c - c_prev) <= bound * (1 + 1e-6) + 1e-12
        p_prev, c_prev = p, c
    assert checked == 120 and s_true > 0.95


def test_tracker_does_not_jump_to_a_far_branch(sine: SineCurve) -> None:
    """Beyond the crest's centre of curvature the global closest point jumps between the two flanks."""
    tracker = PathTracker(PathParams(curve=sine, td_af=0.001))
    crest, d1, d2 = (np.array(v) for v in sine.evaluate(0.25))
    radius = np.linalg.norm(d1) ** 3 / np.linalg.norm(np.cross(d1, d2))
    inward = -math.copysign(1.0, sine.amplitude)  # toward the crest's centre of curvature (the amplitude is signed)
    start = crest + (-0.01, inward * 3.0 * radius, 0.0)
    dense = sine.points(np.linspace(0.0, 1.0, 100001))
    params = tracker.params
    p_prev = c_prev = g_prev = None
    largest_global_jump = 0.0
    for k in range(201):  # 0.1 mm per tick across the crest
        p = start + (1e-4 * k, 0.0, 0.0)
        c = np.array(sine.evaluate(tracker.update(tuple(p)))[0])
        g = dense[np.argmin(((dense - p) ** 2).sum(axis=1))]
        if p_prev is not None:
            largest_global_jump = max(largest_global_jump, np.linalg.norm(g - g_prev))
            window = params.search_gain * np.linalg.norm(p - p_prev) + params.search_floor
            assert np.linalg.norm(c - c_prev) <= 1.01 * window
        p_prev, c_prev, g_prev = p, c, g
    assert largest_global_jump > 0.005  # the test would catch a tracker that followed the global minimum


def test_tracker_progresses_along_the_path_to_its_end(sine: SineCurve) -> None:
    tracker = PathTracker(PathParams(curve=sine, td_af=0.001))
    previous = -1.0
    s_true = 0.0
    while s_true < 1.0:
        s = tracker.update(sine.evaluate(s_true)[0])
        assert s >= previous - 1e-12 and abs(s - s_true) < 1e-9
        previous = s
        s_true = min(1.0, s_true + 0.1e-3 / np.linalg.norm(sine.evaluate(s_true)[1]))
    assert tracker.update(sine.evaluate(1.0)[0]) == pytest.approx(1.0)


def test_reset_searches_the_whole_curve_again(sine: SineCurve) -> None:
    tracker = PathTracker(PathParams(curve=sine, td_af=0.001))
    tracker.update(sine.evaluate(0.1)[0])
    tracker.reset()
    assert tracker.s is None
    assert tracker.update(sine.evaluate(0.9)[0]) == pytest.approx(0.9, abs=1e-9)


# ------------------------------------------------------------------------------ pooled curve
def _sessions(curve: SplineCurve, shifts: list[tuple[float, float]], rng: np.random.Generator) -> list[np.ndarray]:
    """Points on `curve` moved by each shift in x, y: most along it, a tenth piled up on its ends (a clamped closest point)."""
    sessions = []
    for dx, dy in shifts:
        s = np.concatenate([rng.uniform(0.0, 1.0, 3000), np.zeros(200), np.ones(100)])
        sessions.append(curve.points(s) + (dx, dy, 0.0))
    return sessions


def test_pooled_sessions_give_the_one_curve_and_each_session_s_translation() -> None:
    rng = np.random.default_rng(4)
    x = np.linspace(0.334, 0.394, 13)
    true = SplineCurve(waypoints=tuple((xi, -0.381 - 0.015 * math.sin(2 * math.pi * (xi - 0.319) / 0.086), 0.205) for xi in x))
    shifts = [(0.0032, 0.0018), (0.0, 0.0), (-0.001, 0.0025)]
    pooled = pool_sessions(_sessions(true, shifts, rng), z=0.205)
    median = np.median(np.array(shifts), axis=0)  # the pooled curve sits at the sessions' median translation
    np.testing.assert_allclose(pooled.offsets, np.array(shifts) - median, atol=5e-6)
    dense = true.points(np.linspace(0.0, 1.0, 20001))[:, :2] + median
    got = SplineCurve(waypoints=pooled.waypoints).points(np.linspace(0.0, 1.0, 2001))
    gap = np.min(np.linalg.norm(got[:, None, :2] - dense[None], axis=2), axis=1)
    assert gap.max() < 3e-5 and pooled.residual_max < 5e-5
    assert all(p[2] == 0.205 for p in pooled.waypoints)
    assert np.linalg.norm(np.array(pooled.waypoints[0][:2]) - dense[0]) < 1e-4  # the ends are the curve's
    assert np.linalg.norm(np.array(pooled.waypoints[-1][:2]) - dense[-1]) < 1e-4


@pytest.mark.parametrize(
    ("sessions", "options", "message"),
    [
        ([], {}, "needs at least one session"),
        ([np.zeros((5, 3))], {}, "session 0 must be at least 10 finite 3-D points, got shape \\(5, 3\\)"),
        ([np.full((20, 3), np.nan)], {}, "session 0 must be at least 10 finite"),
        ([np.zeros((20, 2))], {}, "session 0 must be at least 10 finite 3-D points, got shape \\(20, 2\\)"),
        ([np.random.default_rng(0).uniform(size=(20, 3))], {"waypoints": 65}, "waypoints must be 2 to 64"),
    ],
)
def test_pool_sessions_refuses_what_it_cannot_pool(sessions: list[np.ndarray], options: dict, message: str) -> None:
    with pytest.raises(FixtureParameterError, match=message):
        pool_sessions(sessions, z=0.205, **options)


def _logged_curve_points(root: Path) -> dict[str, np.ndarray]:
    """Per participant, the closest points the real path fixture logged in the follow_path and place states."""
    benchmark = load_benchmark(2)
    states = sorted({s for sct in benchmark.sequence if sct.name in ("follow_path", "place") for s in sct.states})
    sessions: dict[str, list[np.ndarray]] = {}
    for folder in find_trial_folders(root):
        trial = read_trial(folder)
        if trial.benchmark != 2 or not trial.has("sct_data", "point_on_spline_data2"):
            continue
        names = np.array(trial.states()[1])
        points = trial.streams["point_on_spline_data2"].matrix(3)
        n = min(len(names), len(points))  # one record per stream and cycle; a truncated file ends early
        keep = np.isin(names[:n], states) & (points[:n, 2] > 0.1)  # z 0: the logger's value before start_state
        sessions.setdefault(trial.participant, []).append(points[:n][keep])
    return {name: np.concatenate(parts) for name, parts in sessions.items()}


def test_the_scene_s_path_fixture_curve_is_the_pooled_logged_curve(dlr_dataset: Path, scene: Scene) -> None:
    sessions = _logged_curve_points(dlr_dataset)
    assert scene.path_fixture is not None and scene.path_fixture.kind == "spline"
    pooled = pool_sessions(list(sessions.values()), z=scene.path_fixture.points[0][2])
    np.testing.assert_allclose(scene.path_fixture.points, pooled.waypoints, atol=1e-6)  # as written, to the micrometre
    assert pooled.residual_rms < 5e-5 and pooled.residual_max < 2e-4
    # One rigid curve per session: each participant's curve alone is the other's moved by the offsets' difference.
    alone = {name: SplineCurve(waypoints=pool_sessions([points], z=0.205).waypoints) for name, points in sessions.items()}
    (a, curve_a), (b, curve_b) = alone.items()
    offsets = dict(zip(sessions, pooled.offsets, strict=True))
    move = np.array(offsets[a]) - np.array(offsets[b])
    inner = curve_b.points(np.linspace(0.05, 0.95, 500))[:, :2] + move
    dense = curve_a.points(np.linspace(0.0, 1.0, 20001))[:, :2]
    assert np.min(np.linalg.norm(inner[:, None] - dense[None], axis=2), axis=1).max() < 1e-4
    assert 2e-3 < np.linalg.norm(move) < 6e-3  # and the sessions' curves do differ (the pad stood elsewhere)
