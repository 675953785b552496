"""Adaptive assistance per trainee: the trial cost, the fading policy and the Bayesian tuner."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twinscope.app.trials.adaptation import BayesianTuner, CostWeights, FadingPolicy, FadingRule, FadingTrial, TunerSettings, trial_cost
from twinscope.app.trials.trial import TrialLoop, TrialSpec
from twinscope.scope.sct import fixture_parameters
from twinscope.twin.errors import ParameterError, UnknownNameError

STIFFNESS = "follow_path.path_guide.stiffness"  # declared [0, 4000] N/m
DEAD_ZONE = "pick.ring_attractor.td_af"  # the pick SCT's attractor dead zone, declared [0, 0.05] m
BOUNDS = {STIFFNESS: (0.0, 4000.0), DEAD_ZONE: (0.0, 0.02)}


@pytest.fixture(scope="module")
def parameters() -> dict:
    return fixture_parameters("dlr", 2)


# --- trial_cost ------------------------------------------------------------------------------------


def _summary(**changes: object) -> dict:
    return {"path_deviation_rms_mm": 4.0, "duration_s": 40.0, "workload": 10.0, "success": True, **changes}


def test_trial_cost_weighs_deviation_time_and_workload_by_their_references() -> None:
    # By hand: 4 mm / 4 mm + 40 s / 40 s + 10 / 20 = 2.5; not placed: + 2.
    assert trial_cost(_summary()) == pytest.approx(2.5)
    assert trial_cost(_summary(success=False)) == pytest.approx(4.5)
    weights = CostWeights(deviation=2.0, time=0.0, workload=1.0, deviation_ref_mm=2.0)
    assert trial_cost(_summary(path_deviation_rms_mm=3.0), weights) == pytest.approx(2.0 * 3.0 / 2.0 + 10.0 / 20.0)


def test_trial_cost_without_path_samples() -> None:
    assert trial_cost(_summary(path_deviation_rms_mm=None, success=False)) == pytest.approx(1.0 + 0.5 + 2.0)
    with pytest.raises(ParameterError, match=r"placed trial without path samples.*CostWeights\(deviation=0.0\)"):
        trial_cost(_summary(path_deviation_rms_mm=None))
    assert trial_cost(_summary(path_deviation_rms_mm=None), CostWeights(deviation=0.0)) == pytest.approx(1.5)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"duration_s": math.nan}, r"'duration_s' must be a finite number >= 0, got nan"),
        ({"workload": -1.0}, r"'workload' must be a finite number >= 0, got -1.0"),
        ({"path_deviation_rms_mm": "3"}, r"'path_deviation_rms_mm' must be a finite number >= 0 or None"),
        ({"success": 1}, r"'success' must be true or false"),
    ],
)
def test_trial_cost_rejects_bad_values(changes: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        trial_cost(_summary(**changes))


def test_trial_cost_names_a_missing_key() -> None:
    summary = _summary()
    del summary["workload"]
    with pytest.raises(ParameterError, match=r"no 'workload'; trial_cost reads path_deviation_rms_mm, duration_s, workload, success"):
        trial_cost(summary)
    with pytest.raises(ParameterError, match="all 0"):
        CostWeights(deviation=0.0, time=0.0, workload=0.0)


def test_trial_cost_reads_a_real_trial_summary() -> None:
    # A 4 s benchmark-two trial (it times out in the pick SCT, so it has no path samples).
    summary = TrialLoop(TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=3, time_limit_s=4.0)).run()
    assert summary["outcome"] == "timeout" and summary["path_deviation_rms_mm"] is None
    expected = summary["duration_s"] / 40.0 + summary["workload"] / 20.0 + 2.0
    assert trial_cost(summary) == pytest.approx(expected)


# --- Bayesian optimisation -------------------------------------------------------------------------

# A synthetic trainee with a known optimum: a smooth bowl over the normalised stiffness u and dead zone w,
# minimum 1.0 at u = 0.62 (2480 N/m), w = 0.3 (6 mm); the quadratic form [[8, 1.6], [1.6, 4.8]] is positive definite.
OPTIMUM = {STIFFNESS: 2480.0, DEAD_ZONE: 0.006}
OPTIMAL_COST = 1.0


def bowl(values: dict[str, float]) -> float:
    du = values[STIFFNESS] / 4000.0 - 0.62
    dw = values[DEAD_ZONE] / 0.02 - 0.3
    return OPTIMAL_COST + 8.0 * du**2 + 4.8 * dw**2 + 3.2 * du * dw


def _run(tuner: BayesianTuner, cost: Callable[[dict[str, float]], float], trials: int, noise: np.random.Generator) -> list[float]:
    """Propose, observe the cost with 3 % multiplicative noise; the true cost of the incumbent after each trial."""
    incumbents = []
    for _ in range(trials):
        proposal = tuner.propose()
        tuner.observe(proposal.values, cost(proposal.values) * (1.0 + 0.03 * noise.standard_normal()))
        best = tuner.best()
        assert best is not None
        incumbents.append(cost(best.values))
    return incumbents


def test_the_bowl_has_its_optimum_where_stated() -> None:
    assert bowl(OPTIMUM) == pytest.approx(OPTIMAL_COST)
    grid = [{STIFFNESS: s, DEAD_ZONE: d} for s in np.linspace(0.0, 4000.0, 81) for d in np.linspace(0.0, 0.02, 81)]
    assert min(bowl(v) for v in grid) >= OPTIMAL_COST - 1e-12


@pytest.mark.parametrize("seed", range(10))
def test_bo_reaches_within_10_percent_of_the_optimal_cost_in_15_trials(parameters: dict, seed: int) -> None:
    tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(seed))
    incumbents = _run(tuner, bowl, 15, np.random.default_rng(1000 + seed))
    needed = next((k + 1 for k, cost in enumerate(incumbents) if cost <= 1.1 * OPTIMAL_COST), None)
    assert needed is not None, f"seed {seed}: incumbent costs {[round(c, 3) for c in incumbents]}"
    assert incumbents[-1] <= 1.1 * OPTIMAL_COST
    for value, (low, high) in zip(tuner.best().values.values(), BOUNDS.values(), strict=True):  # type: ignore[union-attr]
        assert low <= value <= high


def test_proposals_start_with_the_initial_design_then_follow_ei(parameters: dict) -> None:
    tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(0))
    empty = json.loads(json.dumps(tuner.as_table()))
    assert empty["observations"] == [] and empty["kernel"] is None and empty["incumbent"] is None and tuner.best() is None
    noise = np.random.default_rng(0)
    reasons = []
    for _ in range(8):
        proposal = tuner.propose()
        reasons.append(proposal.reason)
        assert proposal.weights == CostWeights() and set(proposal.values) == set(BOUNDS)
        assert (proposal.expected_improvement is None) == (proposal.reason == "initial design")
        tuner.observe(proposal.values, bowl(proposal.values) * (1.0 + 0.03 * noise.standard_normal()))
    assert reasons == ["initial design"] * 6 + ["expected improvement"] * 2  # 2 d + 2 seed points for two parameters
    assert tuner.propose() == tuner.propose()  # proposing again without observing changes nothing


def test_the_same_seed_gives_the_same_proposals(parameters: dict) -> None:
    def proposals(seed: int) -> list[dict[str, float]]:
        tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(seed))
        out = []
        for k in range(9):
            proposal = tuner.propose()
            out.append(proposal.values)
            tuner.observe(proposal.values, bowl(proposal.values) + 0.01 * k)
        return out

    assert proposals(4) == proposals(4)
    assert proposals(4)[0] != proposals(5)[0]


def test_a_tuner_rebuilt_from_stored_observations_proposes_the_same(parameters: dict) -> None:
    tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(7))
    _run(tuner, bowl, 9, np.random.default_rng(8))
    table = json.loads(json.dumps(tuner.as_table()))  # what the store keeps
    rebuilt = BayesianTuner.from_observations(parameters, BOUNDS, np.random.default_rng(7), table["observations"])
    assert rebuilt.propose() == tuner.propose()
    assert rebuilt.best() == tuner.best()
    assert table["seed"] == rebuilt.seed and len(table["observations"]) == 9
    kernel = table["kernel"]
    assert set(kernel["length_scales"]) == set(BOUNDS) and kernel["noise_level"] > 0.0 and "Matern" in kernel["text"]
    incumbent = table["incumbent"]
    assert incumbent["cost"] == min(
        (o["cost"] for o in table["observations"] if o["values"] == incumbent["values"]), default=None
    )  # the incumbent is one of the observations


def test_the_incumbent_is_the_best_posterior_mean_not_the_luckiest_cost(parameters: dict) -> None:
    # Two observations near the optimum, one far away whose noisy cost came out lowest by luck; the GP,
    # seeing the far point's neighbours high, should not take it as the incumbent.
    tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(0), settings=TunerSettings(n_initial=2))
    far = {STIFFNESS: 200.0, DEAD_ZONE: 0.019}
    points = [OPTIMUM, {STIFFNESS: 2600.0, DEAD_ZONE: 0.007}, {STIFFNESS: 2300.0, DEAD_ZONE: 0.005}]
    points += [{STIFFNESS: 400.0, DEAD_ZONE: 0.018}, {STIFFNESS: 100.0, DEAD_ZONE: 0.02}, far]
    for values in points:
        tuner.observe(values, bowl(values))
    tuner.observe(far, 0.9)  # a lucky repeat of the far point, below every other cost
    best = tuner.best()
    assert best is not None and best.values != far


def test_bad_bounds_give_one_clear_message(parameters: dict) -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(
        UnknownNameError, match=r"unknown fixture parameter 'follow_path.path_guide.stifness'.*valid fixture parameters are: .*"
    ):
        BayesianTuner(parameters, {"follow_path.path_guide.stifness": (0.0, 1.0)}, rng)
    with pytest.raises(UnknownNameError, match=r"did you mean 'follow_path.path_guide.stiffness'\?"):
        BayesianTuner(parameters, {"follow_path.path_guide.stifness": (0.0, 1.0)}, rng)
    with pytest.raises(
        ParameterError,
        match=r"bounds\['follow_path.path_guide.stiffness'\] \(500.0, 5000.0\) must lie in the declared range \[0.0, 4000.0\] N/m",
    ):
        BayesianTuner(parameters, {STIFFNESS: (500.0, 5000.0)}, rng)
    with pytest.raises(
        ParameterError, match=r"bounds\['pick.ring_attractor.td_af'\] low 0.01 must be below high 0.01 \(declared range \[0.0, 0.05\] m\)"
    ):
        BayesianTuner(parameters, {DEAD_ZONE: (0.01, 0.01)}, rng)
    with pytest.raises(
        ParameterError, match=r"must be \(low, high\), two finite numbers in the declared range \[0.0, 0.05\] m, got \(0.0, nan\)"
    ):
        BayesianTuner(parameters, {DEAD_ZONE: (0.0, math.nan)}, rng)
    with pytest.raises(ParameterError, match=r"tune 1 to 4 fixture parameters, got 5"):
        BayesianTuner(parameters, {key: (0.0, 0.001) for key in list(parameters)[:5]}, rng)
    with pytest.raises(ParameterError, match=r"tune 1 to 4 fixture parameters, got 0"):
        BayesianTuner(parameters, {}, rng)


def test_observations_outside_the_search_space_are_refused(parameters: dict) -> None:
    tuner = BayesianTuner(parameters, BOUNDS, np.random.default_rng(0))
    with pytest.raises(
        ParameterError, match=r"observed 'pick.ring_attractor.td_af' must be a number in the bounds \[0.0, 0.02\] m, got 0.03"
    ):
        tuner.observe({STIFFNESS: 1000.0, DEAD_ZONE: 0.03}, 1.0)
    with pytest.raises(ParameterError, match=r"exactly the tuned parameters"):
        tuner.observe({STIFFNESS: 1000.0}, 1.0)
    with pytest.raises(ParameterError, match=r"cost must be a finite number, got inf"):
        tuner.observe({STIFFNESS: 1000.0, DEAD_ZONE: 0.01}, math.inf)


# --- fading ----------------------------------------------------------------------------------------

RULE = FadingRule()


def _fade(unassisted_mm: Callable[[int], float], trials: int, seed: int, rule: FadingRule = RULE) -> list[float]:
    """A synthetic trainee: measured deviation = unassisted error * (1 - reliance * gain), 3 % noise; the gains it gets."""
    policy = FadingPolicy(rule)
    noise = np.random.default_rng(seed)
    history: list[FadingTrial] = []
    gains = []
    for k in range(trials):
        gain = policy.next_gain(history).gain
        gains.append(gain)
        measured = unassisted_mm(k) * (1.0 - rule.reliance * gain) * (1.0 + 0.03 * noise.standard_normal())
        history.append(FadingTrial(gain=gain, deviation_mm=measured))
    return gains


@pytest.mark.parametrize("seed", range(5))
def test_an_improving_trainee_gets_less_assistance(seed: int) -> None:
    gains = _fade(lambda k: 6.0 * 0.9**k, 15, seed)  # 10 % better every trial
    assert gains[0] == 1.0
    assert all(b <= a for a, b in itertools.pairwise(gains))
    assert gains[-1] == RULE.gain_low  # 0.85 ** 10 < 0.2: faded to the floor


@pytest.mark.parametrize("seed", range(5))
def test_a_trainee_who_does_not_improve_keeps_the_gain(seed: int) -> None:
    gains = _fade(lambda k: 5.0, 20, seed)
    assert min(gains) >= 1.0 - RULE.step  # at most one step down in 20 trials of 3 % noise (band 10 %)
    low_start = _fade(lambda k: 5.0, 20, seed, FadingRule(start_gain=0.5))
    assert all(0.5 * (1.0 - RULE.step) <= g <= 0.5 * (1.0 + RULE.step) for g in low_start)


def test_a_worsening_trainee_gets_more_assistance() -> None:
    # 15 % better per trial for 8 trials, then 15 % worse per trial.
    gains = _fade(lambda k: 6.0 * 0.85**k if k < 8 else 6.0 * 0.85**7 * 1.15 ** (k - 7), 20, 0)
    lowest = int(np.argmin(gains))
    assert gains[lowest] < 0.5  # faded while improving
    assert 8 <= lowest <= 11  # turns within a few trials of the worsening (the moving average lags)
    assert all(b > a for a, b in itertools.pairwise(gains[lowest + 1 :]))  # then rises every trial
    assert gains[-1] > 2.0 * gains[lowest]


def test_the_gain_correction_separates_the_trainee_from_the_fixture() -> None:
    # Same unassisted error 5 mm at gain 1.0 and 0.5: measured 2.5 mm, then 3.75 mm (reliance 0.5).
    history = [FadingTrial(gain=1.0, deviation_mm=2.5), FadingTrial(gain=0.5, deviation_mm=3.75)]
    step = FadingPolicy(FadingRule(start_gain=1.0, reliance=0.5)).next_gain(history)
    assert step.unassisted_error_mm == pytest.approx(5.0) and step.reference_mm == pytest.approx(5.0)
    assert step.reason == "steady" and step.gain == 0.5
    assert FadingPolicy(FadingRule(reliance=0.0)).next_gain(history).reason == "worsened"  # read uncorrected: 50 % worse


def test_a_trial_without_path_samples_leaves_the_gain() -> None:
    history = [FadingTrial(gain=1.0, deviation_mm=3.0), FadingTrial(gain=0.85, deviation_mm=None)]
    step = FadingPolicy().next_gain(history)
    assert step.reason == "no path samples" and step.gain == 0.85
    assert FadingPolicy().next_gain([]).gain == RULE.start_gain and json.dumps(step.as_dict())


@settings(max_examples=50, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(0.01, 100.0)), max_size=30), st.floats(0.05, 0.5))
def test_the_gain_stays_in_its_bounds(deviations: list[float | None], step: float) -> None:
    rule = FadingRule(gain_low=0.3, gain_high=0.9, start_gain=0.6, step=step)
    policy = FadingPolicy(rule)
    history: list[FadingTrial] = []
    for deviation in deviations:
        gain = policy.next_gain(history).gain
        assert rule.gain_low <= gain <= rule.gain_high
        history.append(FadingTrial(gain=gain, deviation_mm=deviation))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"gain_low": 0.8, "gain_high": 0.5, "start_gain": 0.6}, r"gain_low 0.8 must be below gain_high 0.5"),
        ({"start_gain": 0.1}, r"start_gain 0.1 must lie in \[gain_low, gain_high\] = \[0.2, 1.0\]"),
        ({"reliance": 0.95}, r"FadingRule.reliance must be a finite number in \[-1.0, 0.9\], got 0.95"),
        ({"gain_high": 1.2}, r"FadingRule.gain_high must be a finite number in \(0.0, 1.0\], got 1.2"),
    ],
)
def test_bad_fading_rules_give_one_clear_message(changes: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        FadingRule(**changes)
