"""Synthetic workload rating of a scripted trial on the Overall Workload Scale (0..20).

A documented model, not a measurement: a workload model file, the shipped one by name
(``assets/workload/dlr.toml`` is ``dlr``) or any path (:func:`workload_model`); reports label every
value it produces as synthetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from twinscope.twin.config import check_ranges, parameter, read_asset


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

    def rating(self, *, duration_s: float, failures: int, clutches: int, mean_hand_force_N: float, path_ratio: float) -> int:
        """The rating a person would give after such a trial, 0..20."""
        value = (
            self.base
            + self.per_minute * duration_s / 60.0
            + self.per_failure * failures
            + self.per_clutch * clutches
            + self.per_newton * mean_hand_force_N
            + self.per_extra_path * max(0.0, path_ratio - 1.0)
        )
        if not math.isfinite(value):
            return 20
        return int(min(20, max(0, round(value))))


@cache
def workload_model(name_or_path: str | Path = "dlr") -> WorkloadModel:
    """A shipped workload model by name (``dlr``) or a workload model file by path; checked whole."""
    return read_asset(WorkloadModel, "workload", name_or_path)
