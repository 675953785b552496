"""Learning a path from demonstrations (fixtures/learning.py): DTW, GMR, spread and stiffness."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from twinscope.fixtures.learned import LearnedPath, StiffnessRule
from twinscope.fixtures.learning import (
    MIN_DEMONSTRATIONS,
    LearningError,
    LearningSettings,
    dtw,
    gmr,
    learn_path,
    resample_by_arc_length,
    spread_across,
)

RULE = StiffnessRule(k_max=3000.0, k_min=300.0, spread_floor=0.002)


def reference_dtw(a: np.ndarray, b: np.ndarray, window: float) -> float:
    """Textbook O(NM) DTW over every cell, cells outside the Sakoe-Chiba band left infinite."""
    n, m = len(a), len(b)
    D = [[math.inf] * (m + 1) for _ in range(n + 1)]
    D[0][0] = 0.0
    for i, j in itertools.product(range(1, n + 1), range(1, m + 1)):
        diagonal = (i - 1) * (m - 1) / max(n - 1, 1)
        if abs((j - 1) - diagonal) > window:
            continue
        cost = math.dist(a[i - 1], b[j - 1])
        D[i][j] = cost + min(D[i - 1][j], D[i][j - 1], D[i - 1][j - 1])
    return D[n][m]


@pytest.mark.parametrize("seed", range(12))
def test_dtw_matches_the_plain_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, d = int(rng.integers(2, 12)), int(rng.integers(2, 12)), int(rng.integers(1, 4))
    a, b = rng.normal(size=(n, d)), rng.normal(size=(m, d))
    for window in (1, 2, 3, max(n, m)):
        cost, path = dtw(a, b, window)
        assert cost == pytest.approx(reference_dtw(a, b, window), rel=1e-12)
        # A warping path: from corner to corner, steps of (1,0), (0,1) or (1,1), its cost the sum along it.
        assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (n - 1, m - 1)
        assert all(tuple(s) in {(1, 0), (0, 1), (1, 1)} for s in np.diff(path, axis=0))
        assert cost == pytest.approx(sum(math.dist(a[i], b[j]) for i, j in path), rel=1e-12)


def test_dtw_aligns_a_time_warped_copy_at_no_cost() -> None:
    t = np.linspace(0.0, 1.0, 60)
    a = np.column_stack([np.sin(2 * np.pi * t), t])
    b = a[np.r_[0:20, np.repeat(np.arange(20, 40), 2), 40:60]]  # the middle slowed to half speed
    cost, _ = dtw(a, b, 25)
    assert cost == pytest.approx(0.0, abs=1e-12)


def test_gmr_agrees_with_the_conditional_of_samples_from_the_mixture() -> None:
    """GMR's mean and covariance of x given t, against those of samples of the joint mixture near t (standard error ~0.002)."""
    rng = np.random.default_rng(3)
    weights = np.array([0.3, 0.7])
    means = np.array([[0.2, 1.0, -1.0], [0.6, -0.5, 0.5]])
    A = rng.normal(size=(2, 3, 3)) * 0.1
    covariances = np.einsum("kij,klj->kil", A, A) + 0.002 * np.eye(3)  # t's sd about 0.2, x's about 0.1-0.3
    k = rng.choice(2, size=2_000_000, p=weights)
    samples = np.empty((k.size, 3))
    for c in range(2):
        samples[k == c] = rng.multivariate_normal(means[c], covariances[c], size=int((k == c).sum()))
    for t0 in (0.3, 0.45, 0.6):
        near = samples[np.abs(samples[:, 0] - t0) < 0.005, 1:]
        mean, cov = gmr(weights, means, covariances, np.array([t0]))
        assert mean[0] == pytest.approx(near.mean(axis=0), abs=0.01)
        assert cov[0] == pytest.approx(np.cov(near.T), abs=0.01)


def test_resampling_by_arc_length_spaces_evenly_and_drops_tremor() -> None:
    rng = np.random.default_rng(0)
    line = np.column_stack([np.linspace(0.0, 0.1, 50), np.zeros(50), np.zeros(50)])
    rest = line[-1] + rng.normal(scale=5e-6, size=(2000, 3))  # the hand at rest: 5 um tremor
    out = resample_by_arc_length(np.vstack([line, rest]), 11, min_step=2e-4)
    assert np.diff(out[:, 0]) == pytest.approx(np.full(10, 0.01), abs=2e-5)


def _sine_demos(count: int, noise: float, seed: int) -> list[np.ndarray]:
    """Demonstrations of a sine in y over x at z 0.2 m [m], each at its own speed profile, with noise across it."""
    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(count):
        u = np.linspace(0.0, 1.0, int(rng.integers(300, 600))) ** rng.uniform(0.8, 1.25)
        x = 0.33 + 0.06 * u
        y = -0.38 + 0.014 * np.sin(2 * np.pi * u) + rng.normal(scale=noise) * np.sin(np.pi * u)
        demos.append(np.column_stack([x, y, np.full_like(x, 0.2)]))
    return demos


def _learn(demos: list[np.ndarray], seed: int = 0) -> LearnedPath:
    learned, _ = learn_path(
        demos, scene="dlr", sources=[f"d{i}" for i in range(len(demos))], synthetic=True, rule=RULE, settings=LearningSettings(seed=seed)
    )
    return learned


def test_the_mean_path_of_noisy_sines_is_the_sine() -> None:
    learned = _learn(_sine_demos(8, 0.001, seed=1))
    p = np.array(learned.points)
    truth = -0.38 + 0.014 * np.sin(2 * np.pi * (p[:, 0] - 0.33) / 0.06)
    assert np.sqrt(np.mean((p[:, 1] - truth) ** 2)) < 0.0005
    assert len(p) <= 64 and learned.method == "dtw+gmr"


def test_stiffness_is_high_where_demonstrations_agree_and_low_where_they_differ() -> None:
    """Agreeing within 0.3 mm over the first half, spread 6 mm (1 sd) across the path over the second."""
    rng = np.random.default_rng(7)
    demos = []
    for _ in range(8):
        u = np.linspace(0.0, 1.0, 400)
        bend = rng.normal(scale=0.006) * np.clip((u - 0.5) / 0.15, 0.0, 1.0)
        y = bend + rng.normal(scale=0.0003, size=u.size) * 0.1
        demos.append(np.column_stack([0.1 * u, y, np.zeros_like(u)]))
    learned = _learn(demos)
    x = np.array(learned.points)[:, 0]
    k = np.array(learned.stiffness)
    agree, differ = k[x < 0.04], k[x > 0.07]
    assert agree.mean() >= 3.0 * differ.mean()
    assert min(agree) == pytest.approx(RULE.k_max)
    assert (k >= RULE.k_min).all() and (k <= RULE.k_max).all()


def test_spread_is_across_the_path_not_along_it() -> None:
    mean = np.column_stack([np.linspace(0.0, 0.1, 20), np.zeros(20), np.zeros(20)])
    cov = np.tile(np.diag([1e-4, 4e-6, 1e-6]), (20, 1, 1))  # 10 mm along, 2 mm and 1 mm across
    assert spread_across(mean, cov) == pytest.approx(np.full(20, 0.002))


def test_learning_is_deterministic_for_a_seed() -> None:
    demos = _sine_demos(4, 0.002, seed=2)
    assert _learn(demos, seed=5).to_toml() == _learn(demos, seed=5).to_toml()


def test_too_few_demonstrations_name_the_minimum() -> None:
    with pytest.raises(LearningError, match=f"at least {MIN_DEMONSTRATIONS} demonstrations, got 1"):
        _learn(_sine_demos(1, 0.001, seed=0))


def test_a_non_finite_sample_is_named() -> None:
    demos = _sine_demos(3, 0.001, seed=0)
    demos[1][17, 2] = np.nan
    with pytest.raises(LearningError, match=r"demonstration d1: 1 non-finite position sample.*index 17"):
        _learn(demos)
