"""Synthetic workload ratings of a scripted trial: on the Overall Workload Scale (0..20) and on NASA-TLX.

A documented model, not a measurement; reports label every value it produces as synthetic. Both
models read the same :class:`WorkloadDrivers`, what the trial made the trainee do (the trial
summary keeps them as ``workload_drivers``):

- OWS: a workload model file, the shipped one by name (``assets/workload/dlr.toml`` is ``dlr``) or
  any path (:func:`workload_model`).
- NASA-TLX: :class:`TlxModel` (:func:`modelled_rating` with ``"nasa-tlx"``). Assumptions: each
  subscale is a base level plus linear terms of the drivers that plausibly feed it (mental demand:
  time, failures, detours; physical demand: time, clutches, hand force; temporal demand: time;
  performance (0 perfect): failures, detours; effort: time, failures, clutches, hand force;
  frustration: failures, clutches), clipped to 0..100 and rounded to the scale's 5-step grid, as
  people answer. The modelled person answers each pairwise comparison with the subscale they rated
  higher (the earlier one of :data:`~twinscope.app.trials.workload_scales.SUBSCALES` on a tie), so
  the weights are the subscales' ranks (5, 4, .., 0). No noise: the same drivers give the same
  rating. The coefficients are set so that trials like the study's (about 1 min, a regrasp now and
  then) land at a raw TLX of 20-40; docs/calibration.md#nasa-tlx-model says where they stand.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import cache
from pathlib import Path

from twinscope.app.trials.store import AlreadyRatedError, TrialStore
from twinscope.app.trials.workload_scales import (
    OWS_MAX,
    PAIRS,
    SUBSCALES,
    TLX_MAX,
    TLX_STEP,
    OwsRating,
    TlxRating,
    TlxWeights,
    WorkloadRating,
    WorkloadScale,
    require_scale,
)
from twinscope.twin.config import check_ranges, parameter, read_asset

__all__ = ["TlxModel", "TlxTerms", "WorkloadDrivers", "WorkloadModel", "modelled_rating", "rate_scripted_trials", "workload_model"]


@dataclass(frozen=True, kw_only=True)
class WorkloadDrivers:
    """What a trial made the trainee do, the workload models' input."""

    duration_s: float = parameter("s", 0.0)  # time on task [s]
    failures: int = parameter("-", 0)  # grasp failures, drops en route, dropoff failures
    clutches: int = parameter("-", 0)  # clutch presses (re-centring the hand)
    mean_hand_force_N: float = parameter("N", 0.0)  # mean |force of the hand on the handle| [N]
    path_ratio: float = parameter("-", 0.0)  # TCP path length over the direct reach-carry-place length

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def extra_path(self) -> float:
        """Detours: the path ratio above one [-]."""
        return max(0.0, self.path_ratio - 1.0)

    def as_table(self) -> dict[str, float]:
        return asdict(self)


def _linear(terms: WorkloadModel | TlxTerms, drivers: WorkloadDrivers) -> float:
    """base + per_minute * T/60 s + per_failure * failures + per_clutch * clutches + per_newton * F + per_extra_path * extra."""
    return (
        terms.base
        + terms.per_minute * drivers.duration_s / 60.0
        + terms.per_failure * drivers.failures
        + terms.per_clutch * drivers.clutches
        + terms.per_newton * drivers.mean_hand_force_N
        + terms.per_extra_path * drivers.extra_path
    )


@dataclass(frozen=True, kw_only=True)
class WorkloadModel:
    base: float = parameter("-", 0.0, 20.0)
    per_minute: float = parameter("1/min", 0.0, 20.0)
    per_failure: float = parameter("-", 0.0, 20.0)
    per_clutch: float = parameter("-", 0.0, 20.0)
    per_newton: float = parameter("1/N", 0.0, 20.0)
    per_extra_path: float = parameter("-", 0.0, 20.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    def rating(self, drivers: WorkloadDrivers) -> int:
        """The Overall Workload Scale rating a person would give after such a trial, 0..20."""
        value = _linear(self, drivers)
        if not math.isfinite(value):
            return int(OWS_MAX)
        return int(min(OWS_MAX, max(0, round(value))))


@cache
def workload_model(name_or_path: str | Path = "dlr") -> WorkloadModel:
    """A shipped workload model by name (``dlr``) or a workload model file by path; checked whole."""
    return read_asset(WorkloadModel, "workload", name_or_path)


@dataclass(frozen=True, kw_only=True)
class TlxTerms:
    """One NASA-TLX subscale's model: base + per_minute * T/60 s + per_failure * failures + ... (0..100)."""

    base: float = parameter("-", 0.0, 100.0, default=0.0)
    per_minute: float = parameter("1/min", 0.0, 100.0, default=0.0)
    per_failure: float = parameter("-", 0.0, 100.0, default=0.0)
    per_clutch: float = parameter("-", 0.0, 100.0, default=0.0)
    per_newton: float = parameter("1/N", 0.0, 100.0, default=0.0)
    per_extra_path: float = parameter("-", 0.0, 100.0, default=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    def value(self, drivers: WorkloadDrivers) -> int:
        """The subscale's rating, clipped to 0..100 and rounded to the 5-step grid."""
        value = _linear(self, drivers)
        clipped = min(float(TLX_MAX), max(0.0, value)) if math.isfinite(value) else float(TLX_MAX)
        return int(TLX_STEP * round(clipped / TLX_STEP))


@dataclass(frozen=True, kw_only=True)
class TlxModel:
    """The modelled NASA-TLX of a scripted trial: one :class:`TlxTerms` per subscale (module docstring)."""

    mental_demand: TlxTerms = field(default_factory=lambda: TlxTerms(base=20.0, per_minute=8.0, per_failure=5.0, per_extra_path=10.0))
    physical_demand: TlxTerms = field(default_factory=lambda: TlxTerms(base=10.0, per_minute=4.0, per_clutch=1.0, per_newton=15.0))
    temporal_demand: TlxTerms = field(default_factory=lambda: TlxTerms(base=15.0, per_minute=10.0))
    performance: TlxTerms = field(default_factory=lambda: TlxTerms(base=10.0, per_failure=10.0, per_extra_path=10.0))
    effort: TlxTerms = field(default_factory=lambda: TlxTerms(base=20.0, per_minute=6.0, per_failure=4.0, per_clutch=1.0, per_newton=8.0))
    frustration: TlxTerms = field(default_factory=lambda: TlxTerms(base=5.0, per_failure=10.0, per_clutch=1.0))

    def rating(self, drivers: WorkloadDrivers) -> TlxRating:
        """The six subscales and the weights of the modelled pairwise comparisons."""
        values = {name: getattr(self, name).value(drivers) for name in SUBSCALES}
        choices = {(a, b): a if values[a] >= values[b] else b for a, b in PAIRS}
        return TlxRating(**values, weights=TlxWeights.from_choices(choices))


def modelled_rating(scale: WorkloadScale, drivers: WorkloadDrivers) -> WorkloadRating:
    """The synthetic rating of a trial with these drivers on `scale` (the shipped models)."""
    if require_scale(scale) == "ows":
        return OwsRating(overall=workload_model().rating(drivers))
    return TlxModel().rating(drivers)


def rate_scripted_trials(store: TrialStore, session_id: int) -> int:
    """Store the modelled rating (synthetic, rater ``model``) of every complete scripted trial of the session
    that has none, on the session's scale, from its summary's ``workload_drivers``; how many were stored."""
    scale = store.session(session_id).workload_scale
    rated = store.workload_ratings(session_id)
    stored = 0
    for trial in store.trials(session_id=session_id):
        drivers = (trial.summary or {}).get("workload_drivers")
        if trial.trial_id in rated or not trial.synthetic or drivers is None:
            continue
        try:
            store.rate_workload(trial.trial_id, modelled_rating(scale, WorkloadDrivers(**drivers)), rater="model", synthetic=True)
        except AlreadyRatedError:  # rated meanwhile (another resume of the same run): that rating stays
            continue
        stored += 1
    return stored
