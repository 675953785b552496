"""Workload scales (OWS, NASA-TLX raw and weighted), their validation, and the modelled ratings of scripted trials."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from twinscope.app.trials.workload import TlxModel, WorkloadDrivers, modelled_rating, workload_model
from twinscope.app.trials.workload_scales import PAIRS, SUBSCALES, OwsRating, TlxRating, TlxWeights, rating_from_table
from twinscope.twin.errors import ParameterError, UnknownNameError

RATINGS = {"mental_demand": 70, "physical_demand": 20, "temporal_demand": 45, "performance": 30, "effort": 65, "frustration": 5}


def test_raw_and_weighted_tlx_are_the_mean_and_the_weighted_sum_over_15() -> None:
    weights = {"mental_demand": 4, "physical_demand": 0, "temporal_demand": 3, "performance": 2, "effort": 5, "frustration": 1}
    rating = TlxRating(**RATINGS, weights=TlxWeights(**weights))
    assert rating.raw == pytest.approx(235 / 6)  # 70 + 20 + 45 + 30 + 65 + 5
    assert rating.weighted == pytest.approx((4 * 70 + 0 + 3 * 45 + 2 * 30 + 5 * 65 + 1 * 5) / 15)  # 805 / 15
    assert TlxRating(**RATINGS).weighted is None  # without weights only the raw
    assert rating_from_table("nasa-tlx", rating.as_table()) == rating
    assert rating_from_table("ows", OwsRating(overall=7).as_table()) == OwsRating(overall=7.0)


@pytest.mark.parametrize(
    ("field", "value"),
    [("effort", 53), ("effort", 105), ("effort", -5), ("effort", True), ("effort", math.nan), ("effort", "50"), ("effort", 52.5)],
)
def test_a_subscale_off_the_grid_is_refused_with_the_valid_range(field: str, value: Any) -> None:
    with pytest.raises(ParameterError, match=rf"TlxRating.{field} must be a multiple of 5 from 0 to 100, got {value!r}"):
        TlxRating(**{**RATINGS, field: value})


def test_grid_values_given_as_floats_are_kept_as_whole_numbers() -> None:
    assert TlxRating(**{**RATINGS, "effort": 65.0}).effort == 65 and isinstance(TlxRating(**{**RATINGS, "effort": 65.0}).effort, int)


def test_an_incomplete_or_misnamed_rating_is_refused_naming_what_is_missing() -> None:
    partial = {name: value for name, value in RATINGS.items() if name not in ("effort", "frustration")}
    with pytest.raises(ParameterError, match="ratings are incomplete: effort, frustration missing; a NASA-TLX rating has all six"):
        TlxRating.from_answers(partial)
    with pytest.raises(UnknownNameError, match="unknown NASA-TLX subscale 'fatigue'; valid NASA-TLX subscales are: mental_demand"):
        TlxRating.from_answers({**RATINGS, "fatigue": 10})


@pytest.mark.parametrize("value", [-1, 20.5, math.inf, None, False])
def test_an_ows_rating_outside_0_to_20_is_refused(value: Any) -> None:
    with pytest.raises(ParameterError, match=rf"OwsRating.overall must be a number from 0 to 20, got {value!r}"):
        OwsRating(overall=value)


def test_weights_that_do_not_sum_to_15_or_cannot_come_from_the_comparisons_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"the six weights must sum to 15 .*, got 14"):
        TlxWeights(mental_demand=5, physical_demand=4, temporal_demand=3, performance=2, effort=0, frustration=0)
    with pytest.raises(ParameterError, match="cannot come from the 15 pairwise comparisons: the 2 least chosen subscales meet in 1"):
        TlxWeights(mental_demand=5, physical_demand=5, temporal_demand=5, performance=0, effort=0, frustration=0)
    with pytest.raises(ParameterError, match=r"TlxWeights.effort must be a whole number from 0 to 5, got 6"):
        TlxWeights(mental_demand=4, physical_demand=2, temporal_demand=2, performance=1, effort=6, frustration=0)


def test_the_weights_accepted_are_exactly_those_some_set_of_15_choices_gives() -> None:
    """Every one of the 2**15 ways to answer the comparisons, counted; then every vector of six counts 0..5 summing to 15."""
    possible = set()
    for answers in itertools.product((0, 1), repeat=len(PAIRS)):
        counts = dict.fromkeys(SUBSCALES, 0)
        for pair, pick in zip(PAIRS, answers, strict=True):
            counts[pair[pick]] += 1
        possible.add(tuple(counts.values()))
    for counts in itertools.product(range(6), repeat=6):
        if sum(counts) != 15:
            continue
        given = dict(zip(SUBSCALES, counts, strict=True))
        if counts in possible:
            assert TlxWeights(**given).counts() == given
        else:
            with pytest.raises(ParameterError, match="cannot come from the 15 pairwise comparisons"):
                TlxWeights(**given)


def test_weights_from_choices_count_the_chosen_and_refuse_gaps_and_strangers() -> None:
    rng = np.random.default_rng(5)
    choices = {pair: pair[int(rng.integers(2))] for pair in PAIRS}
    expected = {name: sum(chosen == name for chosen in choices.values()) for name in SUBSCALES}
    assert TlxWeights.from_choices(choices).counts() == expected
    missing = dict(list(choices.items())[1:])
    with pytest.raises(ParameterError, match="needs all 15 pairwise choices; 1 unanswered: mental_demand or physical_demand"):
        TlxWeights.from_choices(missing)
    with pytest.raises(ParameterError, match="pair mental_demand or physical_demand: the choice is one of the two, got 'effort'"):
        TlxWeights.from_choices({**choices, PAIRS[0]: "effort"})


DRIVERS = WorkloadDrivers(duration_s=60.0, failures=1, clutches=3, mean_hand_force_N=0.5, path_ratio=1.3)


def test_the_modelled_tlx_of_a_trial_follows_its_documented_terms() -> None:
    rating = modelled_rating("nasa-tlx", DRIVERS)
    assert isinstance(rating, TlxRating)
    # by hand from the terms in the docstring's drivers (1 min, 1 failure, 3 clutches, 0.5 N, 0.3 detour), to the 5-grid
    assert rating.subscales() == {
        "mental_demand": 35,  # 20 + 8 + 5 + 3 = 36
        "physical_demand": 25,  # 10 + 4 + 3 + 7.5 = 24.5
        "temporal_demand": 25,  # 15 + 10
        "performance": 25,  # 10 + 10 + 3 = 23
        "effort": 35,  # 20 + 6 + 4 + 3 + 4 = 37
        "frustration": 20,  # 5 + 10 + 3 = 18
    }
    assert rating.weights is not None  # ranks, ties to the earlier subscale
    assert rating.weights.counts() == {
        "mental_demand": 5,
        "physical_demand": 3,
        "temporal_demand": 2,
        "performance": 1,
        "effort": 4,
        "frustration": 0,
    }
    assert modelled_rating("nasa-tlx", DRIVERS) == rating  # no noise: the same trial, the same rating


def test_more_failures_never_lower_a_modelled_subscale_and_extremes_stay_on_the_scale() -> None:
    model = TlxModel()
    few, many = model.rating(DRIVERS), model.rating(WorkloadDrivers(**{**DRIVERS.as_table(), "failures": 6}))
    assert all(many.subscales()[name] >= few.subscales()[name] for name in SUBSCALES)
    assert many.frustration > few.frustration and many.performance > few.performance
    huge = model.rating(WorkloadDrivers(duration_s=1e6, failures=1000, clutches=1000, mean_hand_force_N=100.0, path_ratio=50.0))
    assert set(huge.subscales().values()) == {100}
    idle = model.rating(WorkloadDrivers(duration_s=0.0, failures=0, clutches=0, mean_hand_force_N=0.0, path_ratio=1.0))
    assert idle.subscales() == dict(zip(SUBSCALES, (20, 10, 15, 10, 20, 5), strict=True))  # the bases


def test_the_ows_model_reads_the_same_drivers() -> None:
    # assets/workload/dlr.toml: 2 + 3/min + 1.5/failure + 0.3/clutch + 1.0/N + 1.5 * detour = 8.35 -> 8
    assert workload_model().rating(DRIVERS) == 8
    assert modelled_rating("ows", DRIVERS) == OwsRating(overall=8)
    with pytest.raises(UnknownNameError, match="unknown workload scale 'tlx'; valid workload scales are: ows, nasa-tlx"):
        modelled_rating("tlx", DRIVERS)  # type: ignore[arg-type]
