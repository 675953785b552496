"""Parameter classes, and the one reader that fills them from TOML files.

A parameter class is a ``@dataclass(frozen=True, kw_only=True)``; its fields say what its table
holds. A number is declared with :func:`parameter` (unit and valid range next to the field); the
class's ``__post_init__`` calls :func:`check_ranges`, so an object built in code is checked against
the same declaration as one read from a file. :func:`read_asset` (an asset by name or path) and
:func:`read_file` (a file by path) build a class, or any field type below, from TOML, checking
types, ranges, required and unknown keys, tables included, recursively; every message names the
file, the key path and what is valid (``dlr.toml: [pad.contact_stiffness] must be a finite number
> 0.0 N/m, got -3.0``).

Field types the reader knows:

- ``float`` (an int is taken too), ``int``, ``bool``, ``str`` (non-empty);
- ``Path``: a file named relative to the file being read, or, with ``parameter(asset=KIND)``, a
  shipped asset's name (:mod:`twinscope.twin.assets`), unless no asset has that name and a file
  or folder of that name lies beside the file being read;
- ``Literal[...]``: one of the choices;
- ``tuple[X, Y, Z]`` (that many entries) and ``tuple[X, ...]`` (``parameter(min_items=N)`` for at
  least N): a TOML list;
- a parameter class: a table; ``tuple[Class, ...]``: an array of tables (``[[key]]``);
  ``dict[str, X]``: a table of named entries;
- ``A | B | ...`` of parameter classes with a ``kind: Literal[...]`` field: a table whose ``kind``
  picks the class;
- ``X | None``: X or left out (give the field the default None).

A field with a default may be left out of the file. ``parameter(key="from")`` reads the field from
another key (for TOML keys that are Python keywords).
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import tomllib
import types
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

from twinscope.twin import assets
from twinscope.twin.errors import AssetError, ParameterError

_KEY = "twinscope"  # the dataclass field metadata entry holding a Declaration


@dataclass(frozen=True)
class Bound:
    """A range bound that comes from elsewhere (a device's limit): its value and where it is set."""

    value: float
    source: str  # what the value is, e.g. "the limit of the device in sigma7.toml [rendering.max_linear_stiffness]"


@dataclass(frozen=True)
class Declaration:
    """What a field may hold, beyond its type: unit and range of a number, its key in the file, ..."""

    unit: str | None = None  # a number's unit ("-" dimensionless); None: not a number
    low: float | Bound | None = None
    high: float | Bound | None = None
    low_open: bool = False  # (low, high] instead of [low, high]
    key: str | None = None  # the key in the file, when it is not the field's name
    asset: str | None = None  # a Path field may name a shipped asset of this kind
    min_items: int = 0  # a list needs at least this many entries
    what: str | None = None  # how to describe a valid value in messages, when the type says too little
    nan_ok: bool = False  # a number may be NaN (for "not given", e.g. a table cell left empty)

    def limits(self) -> tuple[float | None, float | None]:
        """The range's low and high bound as numbers (None: unbounded)."""
        return _bound(self.low), _bound(self.high)

    def interval(self) -> str:
        """The valid range with its unit, e.g. "in [0.0, 1.0] m", "> 0.0 kg", "N m" (unbounded)."""
        unit = "" if self.unit in (None, "-", "") else f" {self.unit}"
        low, high = _bound(self.low), _bound(self.high)
        if low is not None and high is not None:
            text = f"in {'(' if self.low_open else '['}{low!r}, {high!r}]{unit}"
        elif low is not None:
            text = f"{'>' if self.low_open else '>='} {low!r}{unit}"
        elif high is not None:
            text = f"<= {high!r}{unit}"
        else:
            return f"in {self.unit}" if unit else ""
        return text

    def notes(self) -> str:
        """Where the bounds that come from elsewhere are set, e.g. " (4000.0 N/m is the limit of the device in ...)"."""
        unit = "" if self.unit in (None, "-", "") else f" {self.unit}"
        sources = [f"{b.value!r}{unit} is {b.source}" for b in (self.low, self.high) if isinstance(b, Bound)]
        return f" ({'; '.join(sources)})" if sources else ""


def _bound(bound: float | Bound | None) -> float | None:
    return bound.value if isinstance(bound, Bound) else bound


def parameter(
    unit: str | None = None,
    low: float | Bound | None = None,
    high: float | Bound | None = None,
    *,
    low_open: bool = False,
    default: Any = dataclasses.MISSING,
    default_factory: Any = dataclasses.MISSING,
    key: str | None = None,
    asset: str | None = None,
    min_items: int = 0,
    what: str | None = None,
    nan_ok: bool = False,
) -> Any:
    """A dataclass field with its declaration: a number [unit] in [low, high] (``(low, high]`` with low_open), or,
    without a unit, a field of another type with its file key, asset kind, least number of entries or description;
    nan_ok: NaN is valid too."""
    declaration = Declaration(unit, low, high, low_open, key, asset, min_items, what, nan_ok)
    return dataclasses.field(default=default, default_factory=default_factory, metadata={_KEY: declaration})


def declared_as(cls: type, name: str, *, default: Any = dataclasses.MISSING) -> Any:
    """A field with the declaration of field `name` of parameter class `cls` (same unit and range): a file key
    that sets that parameter is checked against its one declaration."""
    return dataclasses.field(default=default, metadata={_KEY: declaration(cls, name)})


def declaration(cls: type, name: str) -> Declaration:
    """The declaration of field `name` of a parameter class (the empty one when it has none)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get(_KEY, _PLAIN)
    raise KeyError(f"{cls.__name__} has no field {name!r}")


_PLAIN = Declaration()


def check_value(
    value: object, spec: Declaration, *, owner: str | None = None, field: str | None = None, error: type[ParameterError] = ParameterError
) -> None:
    """Raise `error` unless value is a finite number (or a tuple or mapping of them) in spec's range."""
    values = tuple(value.values()) if isinstance(value, Mapping) else (value if isinstance(value, tuple) else (value,))
    low, high = _bound(spec.low), _bound(spec.high)
    for v in values:
        if spec.nan_ok and isinstance(v, float) and math.isnan(v):
            continue
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
        ok = ok and (low is None or (v > low if spec.low_open else v >= low)) and (high is None or v <= high)
        if not ok:
            what = (
                f"{len(values)} finite numbers"
                if isinstance(value, tuple)
                else ("finite numbers" if isinstance(value, Mapping) else "a finite number")
            )
            raise error(
                f"must be {_join(what, spec.interval(), 'or nan' if spec.nan_ok else '')}, got {value!r}{spec.notes()}",
                owner=owner,
                field=field,
            )


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """ "; did you mean 'x'?" naming the choice closest to a misspelt word (difflib), or "" when none is close."""
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def _join(*parts: str) -> str:
    return " ".join(p for p in parts if p)


def check_ranges(obj: object, error: type[ParameterError] = ParameterError) -> None:
    """Check every number field of a parameter class against its declaration (call it from ``__post_init__``)."""
    owner = type(obj).__name__
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        spec = f.metadata.get(_KEY)
        value = getattr(obj, f.name)
        if spec is not None and spec.unit is not None and value is not None:
            check_value(value, spec, owner=owner, field=f.name, error=error)


def field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def key_path(keys: tuple[str | int, ...]) -> str:
    """("pins", 0, "radius") -> "pins[0].radius"."""
    text = ""
    for key in keys:
        text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else key)
    return text


def where(source: Path, keys: tuple[str | int, ...] | str = ()) -> str:
    """How messages name a place in a file: "dlr.toml: [pad.center]" (or just the file)."""
    path = keys if isinstance(keys, str) else key_path(keys)
    return f"{source.name}: [{path}]" if path else source.name


def read_file(tp: Any, path: Path, *, kind: str, error: type[AssetError] = AssetError, given: Mapping[str, Any] | None = None) -> Any:
    """Read a TOML file into `tp` (a parameter class or another field type); `kind` names the file in messages.

    `given` are values of the top-level class's fields that are not in the file (e.g. its source).
    """
    if not path.is_file():
        raise error(f"{kind} file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path.name} is not valid TOML: {exc}") from exc
    return _Reader(path, error).read(tp, data, (), _PLAIN, given or {})


def read_asset(tp: Any, kind: str, name_or_path: str | Path, *, error: type[AssetError] = AssetError, with_source: bool = False) -> Any:
    """Read an asset of a kind (:data:`twinscope.twin.assets.KINDS`), shipped by name or by path, into `tp`.

    With `with_source`, the top-level class's ``source`` field is the file read.
    """
    path = assets.locate(kind, name_or_path)
    return read_file(tp, path, kind=assets.KINDS[kind].label, error=error, given={"source": path} if with_source else None)


def _describe(tp: Any, spec: Declaration = _PLAIN) -> str:
    """A valid value of a field type, in words ("a finite number > 0.0 m", "a table", "one of: a, b")."""
    if spec.what:
        return spec.what
    origin, args = get_origin(tp), get_args(tp)
    if tp is float or tp is int:
        return _join("a finite number" if tp is float else "an integer", spec.interval(), "or nan" if spec.nan_ok else "")
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a non-empty string"
    if tp is Path:
        return f"the name of a shipped {spec.asset} or a path" if spec.asset else "a path"
    if origin is Literal:
        return "one of: " + ", ".join(str(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = args[0]
            if dataclasses.is_dataclass(item):
                return "an array of tables"
            least = "a non-empty list" if spec.min_items == 1 else (f"a list of at least {spec.min_items}" if spec.min_items else "a list")
            return f"{least} of {_plural(item, spec)}"
        return f"a list of {len(args)} {_plural(args[0], spec)}"
    if origin is dict:
        return f"a table of {_plural(args[1], spec)}"
    if _is_union(tp):
        options = [a for a in args if a is not type(None)]
        return _describe(options[0], spec) if len(options) == 1 else "a table with a valid kind"
    if dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _plural(tp: Any, spec: Declaration) -> str:
    if get_origin(tp) is Literal:
        return "names out of: " + ", ".join(str(a) for a in get_args(tp))
    if tp is float:
        return _join("finite numbers", spec.interval())
    if tp is str:
        return "strings"
    if dataclasses.is_dataclass(tp):
        return "tables"
    return _describe(tp, spec)


def _is_union(tp: Any) -> bool:
    return get_origin(tp) is Union or isinstance(tp, types.UnionType)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def _is_number(value: object) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


class _Reader:
    def __init__(self, source: Path, error: type[AssetError]) -> None:
        self.source = source
        self.error = error

    def fail(self, keys: tuple[str | int, ...], detail: str) -> AssetError:
        return self.error(f"{where(self.source, keys)} {detail}" if keys else f"{self.source.name}: {detail}")

    def wrong(self, keys: tuple[str | int, ...], tp: Any, spec: Declaration, value: Any) -> AssetError:
        return self.fail(keys, f"must be {_describe(tp, spec)}, got {value!r}")

    def read(self, tp: Any, value: Any, keys: tuple[str | int, ...], spec: Declaration, given: Mapping[str, Any]) -> Any:
        origin, args = get_origin(tp), get_args(tp)
        if _is_union(tp):
            options = [a for a in args if a is not type(None)]
            if len(options) == 1:
                return self.read(options[0], value, keys, spec, {})
            return self.kind_of(options, value, keys)
        if tp is float or tp is int:
            nan = spec.nan_ok and isinstance(value, float) and math.isnan(value)
            if not (_is_number(value) or nan) or (tp is int and not isinstance(value, int)):
                raise self.wrong(keys, tp, spec, value)
            self.check(value, spec, keys)
            return float(value) if tp is float else value
        if tp is bool:
            if not isinstance(value, bool):
                raise self.wrong(keys, tp, spec, value)
            return value
        if tp is str:
            if not isinstance(value, str) or not value:
                raise self.wrong(keys, tp, spec, value)
            return value
        if tp is Path:
            if not isinstance(value, str) or not value:
                raise self.wrong(keys, tp, spec, value)
            return self.path(value, keys, spec)
        if origin is Literal:
            if value not in args or isinstance(value, bool):
                choices = [str(a) for a in args]
                raise self.fail(keys, f"is {value!r}; valid choices are: {', '.join(choices)}{did_you_mean(str(value), choices)}")
            return value
        if origin is tuple:
            return self.sequence(tp, args, value, keys, spec)
        if origin is dict:
            if not isinstance(value, dict):
                raise self.wrong(keys, tp, spec, value)
            return {name: self.read(args[1], item, (*keys, name), spec, {}) for name, item in value.items()}
        if dataclasses.is_dataclass(tp):
            return self.table(tp, value, keys, given)  # type: ignore[arg-type]
        raise TypeError(f"the reader does not know the field type {tp!r}")

    def check(self, value: Any, spec: Declaration, keys: tuple[str | int, ...]) -> None:
        if spec.unit is not None:
            try:
                check_value(value, spec)
            except ParameterError as exc:
                raise self.fail(keys, exc.detail) from None

    def sequence(self, tp: Any, args: tuple[Any, ...], value: Any, keys: tuple[str | int, ...], spec: Declaration) -> tuple[Any, ...]:
        if not isinstance(value, list):
            raise self.wrong(keys, tp, spec, value)
        if len(args) == 2 and args[1] is Ellipsis:
            item_types = [args[0]] * len(value)
            if len(value) < spec.min_items:
                raise self.wrong(keys, tp, spec, value)
        else:
            item_types = list(args)
            if len(value) != len(args):
                raise self.wrong(keys, tp, spec, value)
        items = []
        for index, (item_type, item) in enumerate(zip(item_types, value, strict=True)):
            if dataclasses.is_dataclass(item_type):
                items.append(self.read(item_type, item, (*keys, index), _PLAIN, {}))
                continue
            try:
                items.append(self.read(item_type, item, keys, _PLAIN, {}))
            except AssetError:  # an entry of a plain list: the message shows the whole list, or the bad name
                if get_origin(item_type) is Literal:
                    choices = [str(a) for a in get_args(item_type)]
                    raise self.fail(
                        keys, f"has {item!r}; valid choices are: {', '.join(choices)}{did_you_mean(str(item), choices)}"
                    ) from None
                raise self.wrong(keys, tp, spec, value) from None
        if spec.unit is not None:
            try:
                check_value(tuple(items), spec)
            except ParameterError:
                raise self.fail(keys, f"must be {_describe(tp, spec)}, got {value!r}{spec.notes()}") from None
        return tuple(items)

    def table(self, cls: type, value: Any, keys: tuple[str | int, ...], given: Mapping[str, Any]) -> Any:
        if not isinstance(value, dict):
            raise self.fail(keys, f"must be a table, got {value!r}")
        hints = _hints(cls)
        fields = [f for f in dataclasses.fields(cls) if f.init and f.name not in given]
        file_keys = {(f.metadata.get(_KEY, _PLAIN).key or f.name): f for f in fields}
        for key in value:
            if key not in file_keys:
                raise self.fail((*keys, key), f"is not a known key; valid keys are: {', '.join(file_keys)}{did_you_mean(key, file_keys)}")
        values: dict[str, Any] = dict(given)
        for key, f in file_keys.items():
            spec = f.metadata.get(_KEY, _PLAIN)
            if key in value:
                values[f.name] = self.read(hints[f.name], value[key], (*keys, key), spec, {})
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise self.fail((*keys, key), f"is missing; it must be {_describe(hints[f.name], spec)}")
        try:
            return cls(**values)
        except ParameterError as exc:
            inner = tuple(exc.field.split(".")) if exc.field else ()
            raise self.fail((*keys, *inner), exc.detail) from None

    def kind_of(self, options: list[type], value: Any, keys: tuple[str | int, ...]) -> Any:
        """A table whose `kind` key picks one of the classes."""
        if not isinstance(value, dict):
            raise self.fail(keys, f"must be a table, got {value!r}")
        kinds = {get_args(_hints(cls)["kind"])[0]: cls for cls in options}
        if "kind" not in value:
            raise self.fail((*keys, "kind"), f"is missing; valid kinds are: {', '.join(kinds)}")
        if not isinstance(value["kind"], str) or value["kind"] not in kinds:
            raise self.fail(
                (*keys, "kind"), f"is {value['kind']!r}; valid choices are: {', '.join(kinds)}{did_you_mean(str(value['kind']), kinds)}"
            )
        return self.table(kinds[value["kind"]], value, keys, {})

    def path(self, value: str, keys: tuple[str | int, ...], spec: Declaration) -> Path:
        beside = (self.source.parent / value).resolve()
        if spec.asset and assets.is_name(value) and not (value not in assets.names(spec.asset) and beside.exists()):
            if value not in assets.names(spec.asset):
                shipped = ", ".join(assets.names(spec.asset))
                raise self.fail(
                    keys, f"is {value!r}, which is no shipped {spec.asset} ({shipped}); a path relative to {self.source.name} works too"
                )
            return assets.locate(spec.asset, value)
        if not beside.exists():
            raise self.fail(keys, f"names {value!r}, but {beside} does not exist")
        suffix = assets.KINDS[spec.asset].suffix if spec.asset else None
        if suffix and beside.is_dir():
            raise self.fail(keys, f"names {value!r}, but {beside} is a folder, not a {suffix} file")
        if suffix == "" and beside.is_file():
            raise self.fail(keys, f"names {value!r}, but {beside} is a file, not a folder holding benchmarks.toml")
        return beside


__all__ = [
    "Bound",
    "Declaration",
    "check_ranges",
    "check_value",
    "declaration",
    "declared_as",
    "did_you_mean",
    "field_names",
    "key_path",
    "parameter",
    "read_asset",
    "read_file",
    "where",
]
