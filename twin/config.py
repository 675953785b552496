"""Parameter dataclasses filled from TOML tables, with every error naming the key.

A parameter class is a ``@dataclass(frozen=True, kw_only=True)`` whose fields are declared with
:func:`parameter` (unit and valid range in the field's metadata). :func:`from_table` builds one from a
TOML table: it rejects unknown and missing keys (listing the valid ones) and values of the wrong
type; :func:`check_ranges`, called from the class's ``__post_init__``, rejects values outside their
range, so a parameter set built in code (e.g. with overrides) is checked the same way.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any, TypeVar

from twinscope.twin.errors import ParameterError

T = TypeVar("T")


def parameter(unit: str, low: float | None = None, high: float | None = None, *, low_open: bool = False) -> Any:
    """A dataclass field holding a finite number [unit] in [low, high] (``(low, high]`` with low_open)."""
    return dataclasses.field(metadata={"unit": unit, "low": low, "high": high, "low_open": low_open})


def _describe(owner: str, name: str, unit: str) -> str:
    return f"{owner}.{name} [{unit}]" if unit else f"{owner}.{name}"


def check_value(owner: str, name: str, value: object, spec: Mapping[str, Any]) -> None:
    """Raise ParameterError unless value is a finite number (or a tuple of them) within spec's range."""
    values = value if isinstance(value, tuple) else (value,)
    where = _describe(owner, name, spec["unit"])
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f"{where} must be a finite number, got {value!r}")
        low, high = spec["low"], spec["high"]
        if low is not None and (v <= low if spec["low_open"] else v < low):
            bound = f"> {low!r}" if spec["low_open"] else f">= {low!r}"
            raise ParameterError(f"{where} must be {bound}, got {value!r}")
        if high is not None and v > high:
            raise ParameterError(f"{where} must be <= {high!r}, got {value!r}")


def check_ranges(obj: object) -> None:
    """Check every field of a parameter dataclass declared with :func:`parameter`."""
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        if "unit" in f.metadata:
            check_value(owner, f.name, getattr(obj, f.name), f.metadata)


def field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def from_table(cls: type[T], table: Mapping[str, Any], *, where: str, kind: str) -> T:
    """Build cls from a TOML table; `where` names the file and table in messages, `kind` the parameters.

    Lists become tuples; every other value is passed as it is and checked by the class itself.
    """
    valid = field_names(cls)
    for key in table:
        if key not in valid:
            raise ParameterError(f"{where}: unknown {kind} parameter {key!r}; valid {kind} parameters are: {', '.join(valid)}")
    missing = [name for name in valid if name not in table]
    if missing:
        raise ParameterError(f"{where}: missing {kind} parameter(s) {', '.join(missing)}")
    values = {key: tuple(value) if isinstance(value, list) else value for key, value in table.items()}
    try:
        return cls(**values)
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None


__all__ = ["check_ranges", "check_value", "field_names", "from_table", "parameter"]
