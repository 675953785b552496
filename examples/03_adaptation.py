"""Adaptive assistance on synthetic trainees: the figures of docs/calibration.md#adaptation.

1. Bayesian optimisation on a trainee with a known optimum (the bowl of tests/test_adaptation.py over the
   path stiffness and the pick attractor's dead zone, minimum cost 1.0, 3 % noise): the trials each
   seed needs until the incumbent's true cost is within 10 % of the optimum.
2. Fading against trial-to-trial noise: the gain after 10 trials of a trainee who does not improve
   and of one who improves 10 % a trial, for several noise levels (log-normal, sigma = cv) and dead
   bands, 200 seeds each (median [10th-90th percentile]).

Run: python examples/03_adaptation.py
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from twinscope.app.trials.adaptation import BayesianTuner, FadingPolicy, FadingRule, FadingTrial
from twinscope.scope.sct import fixture_parameters

STIFFNESS = "follow_path.path_guide.stiffness"
DEAD_ZONE = "pick.ring_attractor.td_af"
BOUNDS = {STIFFNESS: (0.0, 4000.0), DEAD_ZONE: (0.0, 0.02)}


def bowl(values: dict[str, float]) -> float:
    du = values[STIFFNESS] / 4000.0 - 0.62
    dw = values[DEAD_ZONE] / 0.02 - 0.3
    return 1.0 + 8.0 * du**2 + 4.8 * dw**2 + 3.2 * du * dw


def trials_to_optimum(seed: int) -> int | None:
    tuner = BayesianTuner(fixture_parameters("dlr", 2), BOUNDS, np.random.default_rng(seed))
    noise = np.random.default_rng(1000 + seed)
    for trial in range(1, 16):
        proposal = tuner.propose()
        tuner.observe(proposal.values, bowl(proposal.values) * (1.0 + 0.03 * noise.standard_normal()))
        best = tuner.best()
        if best is not None and bowl(best.values) <= 1.1:
            return trial
    return None


def gain_after(unassisted_mm: Callable[[int], float], trials: int, seed: int, rule: FadingRule, cv: float) -> float:
    policy = FadingPolicy(rule)
    noise = np.random.default_rng(seed)
    history: list[FadingTrial] = []
    for k in range(trials):
        gain = policy.next_gain(history).gain
        measured = unassisted_mm(k) * (1.0 - rule.reliance * gain) * float(np.exp(cv * noise.standard_normal()))
        history.append(FadingTrial(gain=gain, deviation_mm=measured))
    return policy.next_gain(history).gain


def spread(values: list[float]) -> str:
    return f"{np.median(values):.2f} [{np.percentile(values, 10):.2f}-{np.percentile(values, 90):.2f}]"


def main() -> None:
    needed = [trials_to_optimum(seed) for seed in range(10)]
    print(f"BO, seeds 0-9: trials to within 10 % of the optimal cost: {needed}")
    print("fading, gain after 10 trials: cv, band, not improving, improving 10 %/trial")
    for cv in (0.03, 0.1, 0.3):
        for band in (0.1, 0.3, 0.5):
            rule = FadingRule(band=band)
            flat = [gain_after(lambda k: 5.0, 10, seed, rule, cv) for seed in range(200)]
            improving = [gain_after(lambda k: 6.0 * 0.9**k, 10, seed, rule, cv) for seed in range(200)]
            print(f"  {cv:.2f}  {band:.1f}  {spread(flat)}  {spread(improving)}")


if __name__ == "__main__":
    main()
