"""Workload rating scales: the Overall Workload Scale (OWS) and NASA-TLX, with their validation.

- OWS (Vidulich and Tsang 1987; the scale of paper 001): one rating, 0 very low .. 20 very high.
- NASA-TLX (Hart and Staveland 1988): six subscales (:data:`SUBSCALES`), each rated 0..100 in steps
  of 5 (performance: 0 perfect .. 100 failure). The raw TLX is the mean of the six. Optional weights
  come from the 15 pairwise comparisons (:data:`PAIRS`: which of the two subscales contributed more
  to the workload); a subscale's weight is how often it was chosen (0..5, the six sum to 15), and the
  weighted TLX is sum(weight_i * rating_i) / 15.

Use: build an :class:`OwsRating` or a :class:`TlxRating` (from keyword fields, or from a mapping with
:meth:`TlxRating.from_answers`; weights with :meth:`TlxWeights.from_choices`) and give it to
:meth:`~twinscope.app.trials.store.TrialStore.rate_workload`. Bad input raises one
:class:`~twinscope.twin.errors.ParameterError` naming the field, the problem and the valid range.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Literal, get_args

from twinscope.twin.errors import ParameterError, UnknownNameError

__all__ = [
    "OWS_MAX",
    "PAIRS",
    "SUBSCALES",
    "SUBSCALE_LABELS",
    "TLX_MAX",
    "TLX_STEP",
    "WORKLOAD_SCALES",
    "OwsRating",
    "TlxRating",
    "TlxWeights",
    "WorkloadRating",
    "WorkloadScale",
    "rating_from_table",
    "require_scale",
]

WorkloadScale = Literal["ows", "nasa-tlx"]
WORKLOAD_SCALES: tuple[WorkloadScale, ...] = get_args(WorkloadScale)
OWS_MAX = 20.0  # top of the Overall Workload Scale
TLX_MAX = 100  # top of a NASA-TLX subscale
TLX_STEP = 5  # a NASA-TLX subscale's grid (21 marks)
SUBSCALES = ("mental_demand", "physical_demand", "temporal_demand", "performance", "effort", "frustration")
SUBSCALE_LABELS = {
    "mental_demand": "mental demand",
    "physical_demand": "physical demand",
    "temporal_demand": "temporal demand",
    "performance": "performance (0 perfect, 100 failure)",
    "effort": "effort",
    "frustration": "frustration",
}
PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(SUBSCALES, 2))  # the 15 pairwise comparisons
N_PAIRS = len(PAIRS)


def require_scale(scale: object) -> WorkloadScale:
    """`scale` as a :data:`WorkloadScale`, or an UnknownNameError listing the scales."""
    if scale not in WORKLOAD_SCALES:
        raise UnknownNameError("workload scale", str(scale), WORKLOAD_SCALES)
    return scale


def _whole(value: object, owner: str, field: str, *, high: int, step: int, what: str) -> int:
    """`value` as an int on the grid 0, step, .., high, or a ParameterError saying so."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"must be {what}, got {value!r}", owner=owner, field=field)
    whole = round(value)
    if not (value == whole and 0 <= whole <= high and whole % step == 0):
        raise ParameterError(f"must be {what}, got {value!r}", owner=owner, field=field)
    return whole


@dataclass(frozen=True, kw_only=True)
class OwsRating:
    """An Overall Workload Scale rating: `overall` from 0 (very low) to 20 (very high)."""

    scale: ClassVar[WorkloadScale] = "ows"
    overall: float

    def __post_init__(self) -> None:
        value = self.overall
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and 0.0 <= value <= OWS_MAX):
            raise ParameterError(f"must be a number from 0 to {OWS_MAX:g}, got {value!r}", owner="OwsRating", field="overall")
        object.__setattr__(self, "overall", float(value))

    @property
    def workload(self) -> float:
        """What the trial's summary keeps as ``workload``: the rating itself."""
        return self.overall

    def metrics(self) -> dict[str, float]:
        return {"workload_ows": self.overall}

    def as_table(self) -> dict[str, Any]:
        return {"overall": self.overall}


@dataclass(frozen=True, kw_only=True)
class TlxWeights:
    """NASA-TLX weights: per subscale how often the 15 pairwise comparisons chose it (0..5, summing to 15)."""

    mental_demand: int
    physical_demand: int
    temporal_demand: int
    performance: int
    effort: int
    frustration: int

    def __post_init__(self) -> None:
        for name in SUBSCALES:
            object.__setattr__(
                self, name, _whole(getattr(self, name), "TlxWeights", name, high=5, step=1, what="a whole number from 0 to 5")
            )
        counts = self.counts()
        total = sum(counts.values())
        if total != N_PAIRS:
            raise ParameterError(
                f"the six weights must sum to {N_PAIRS} (one per pairwise comparison), got {total}: {_listed(counts)}", owner="TlxWeights"
            )
        # Landau's theorem: counts are the wins of a round robin iff the k smallest sum to at least k(k-1)/2.
        ordered = sorted(counts.values())
        for k in range(1, len(ordered) + 1):
            if sum(ordered[:k]) < k * (k - 1) // 2:
                raise ParameterError(
                    f"{_listed(counts)} cannot come from the {N_PAIRS} pairwise comparisons: the {k} least chosen subscales"
                    f" meet in {k * (k - 1) // 2} comparisons among themselves but are chosen {sum(ordered[:k])} times in all",
                    owner="TlxWeights",
                )

    @classmethod
    def from_choices(cls, choices: Mapping[tuple[str, str], str]) -> TlxWeights:
        """The weights of the 15 answers: each pair of :data:`PAIRS` -> the subscale chosen of the two."""
        unknown = [pair for pair in choices if pair not in PAIRS]
        if unknown:
            raise ParameterError(f"has no pair {unknown[0]!r}; the pairs are those of PAIRS, e.g. {PAIRS[0]!r}", owner="TlxWeights")
        missing = [pair for pair in PAIRS if pair not in choices]
        if missing:
            shown = ", ".join(f"{a} or {b}" for a, b in missing)
            raise ParameterError(f"needs all {N_PAIRS} pairwise choices; {len(missing)} unanswered: {shown}", owner="TlxWeights")
        counts = dict.fromkeys(SUBSCALES, 0)
        for pair, chosen in choices.items():
            if chosen not in pair:
                raise ParameterError(f"pair {pair[0]} or {pair[1]}: the choice is one of the two, got {chosen!r}", owner="TlxWeights")
            counts[chosen] += 1
        return cls(**counts)

    def counts(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in SUBSCALES}


@dataclass(frozen=True, kw_only=True)
class TlxRating:
    """A NASA-TLX rating: the six subscales (0..100 in steps of 5) and, when compared, their weights."""

    scale: ClassVar[WorkloadScale] = "nasa-tlx"
    mental_demand: int
    physical_demand: int
    temporal_demand: int
    performance: int
    effort: int
    frustration: int
    weights: TlxWeights | None = None

    def __post_init__(self) -> None:
        grid = f"a multiple of {TLX_STEP} from 0 to {TLX_MAX}"
        for name in SUBSCALES:
            object.__setattr__(self, name, _whole(getattr(self, name), "TlxRating", name, high=TLX_MAX, step=TLX_STEP, what=grid))
        if self.weights is not None and not isinstance(self.weights, TlxWeights):
            raise ParameterError(f"must be TlxWeights or None, got {self.weights!r}", owner="TlxRating", field="weights")

    @classmethod
    def from_answers(cls, ratings: Mapping[str, object], weights: Mapping[str, object] | None = None) -> TlxRating:
        """A rating from subscale -> value (all six) and, optionally, subscale -> weight (all six)."""
        for what, given in (("ratings", ratings), ("weights", weights)):
            if given is None:
                continue
            unknown = sorted(set(given) - set(SUBSCALES))
            if unknown:
                raise UnknownNameError("NASA-TLX subscale", unknown[0], SUBSCALES)
            missing = [name for name in SUBSCALES if name not in given]
            if missing:
                raise ParameterError(
                    f"{what} are incomplete: {', '.join(missing)} missing; a NASA-TLX rating has all six subscales: {', '.join(SUBSCALES)}",
                    owner="TlxRating",
                )
        return cls(**ratings, weights=None if weights is None else TlxWeights(**weights))  # type: ignore[arg-type]  # checked on construction

    def subscales(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in SUBSCALES}

    @property
    def raw(self) -> float:
        """The raw TLX: the mean of the six subscales, 0..100."""
        return sum(self.subscales().values()) / len(SUBSCALES)

    @property
    def weighted(self) -> float | None:
        """The weighted TLX, sum(weight * rating) / 15, 0..100; None without weights."""
        if self.weights is None:
            return None
        weights = self.weights.counts()
        return sum(weights[name] * value for name, value in self.subscales().items()) / N_PAIRS

    @property
    def workload(self) -> float:
        """What the trial's summary keeps as ``workload``: the raw TLX."""
        return self.raw

    def metrics(self) -> dict[str, float]:
        values = {"workload_tlx_raw": self.raw, **{f"workload_tlx.{name}": float(value) for name, value in self.subscales().items()}}
        if self.weighted is not None:
            values["workload_tlx_weighted"] = self.weighted
        return values

    def as_table(self) -> dict[str, Any]:
        return {"ratings": self.subscales(), "weights": None if self.weights is None else asdict(self.weights)}


WorkloadRating = OwsRating | TlxRating


def rating_from_table(scale: WorkloadScale, table: Mapping[str, Any]) -> WorkloadRating:
    """The rating that :meth:`OwsRating.as_table` or :meth:`TlxRating.as_table` wrote."""
    if require_scale(scale) == "ows":
        return OwsRating(overall=table["overall"])
    return TlxRating.from_answers(table["ratings"], table["weights"])


def _listed(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{name} {count}" for name, count in counts.items())
