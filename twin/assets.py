"""Where assets are: every kind is found by the name of a shipped one or by a path.

A shipped asset lives in the ``twinscope.assets`` package, one folder per kind (:data:`KINDS`):
``scenes/dlr.toml`` is the scene ``dlr``, ``sct/dlr/`` the SCT set ``dlr`` (a folder holding
``benchmarks.toml`` and the SCT files it lists). A name is letters, digits, ``_`` and ``-``;
anything else (or a :class:`~pathlib.Path`) is a path, relative to the current folder when a user
gives it and to the naming file's folder when a file names it (the reader in
:mod:`twinscope.twin.config` does that).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from twinscope.twin.errors import AssetError, UnknownNameError


@dataclass(frozen=True)
class AssetKind:
    """One kind of asset: what messages call it, its folder among the shipped assets, its file suffix."""

    label: str  # "scene", "SCT set", ...
    folder: str  # under twinscope/assets
    suffix: str  # ".toml", ".urdf"; "" for a folder


KINDS: dict[str, AssetKind] = {
    "scene": AssetKind("scene", "scenes", ".toml"),
    "sct_set": AssetKind("SCT set", "sct", ""),
    "robot": AssetKind("robot", "robots", ".urdf"),
    "device": AssetKind("device", "devices", ".toml"),
    "teleop": AssetKind("teleoperation preset", "teleop", ".toml"),
    "trainees": AssetKind("trainee preset file", "trainees", ".toml"),
    "cohort": AssetKind("cohort model", "cohorts", ".toml"),
    "workload": AssetKind("workload model", "workload", ".toml"),
    "study": AssetKind("study facts file", "studies", ".toml"),
    "path": AssetKind("learned path", "paths", ".toml"),
}
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def is_name(text: str) -> bool:
    """True for the name of an asset ("dlr"), False for a path ("../scenes/dlr.toml", "my.toml")."""
    return bool(_NAME.match(text))


def _folder(kind: str) -> Path:
    return Path(str(resources.files("twinscope.assets").joinpath(KINDS[kind].folder)))


def names(kind: str) -> list[str]:
    """The names of the shipped assets of a kind (see :data:`KINDS`)."""
    suffix = KINDS[kind].suffix
    entries = _folder(kind).iterdir()
    if suffix:
        return sorted(p.name.removesuffix(suffix) for p in entries if p.name.endswith(suffix))
    return sorted(p.name for p in entries if (p / "benchmarks.toml").is_file())


def locate(kind: str, name_or_path: str | Path) -> Path:
    """The file (or folder) of a shipped asset by name, or the given path made absolute.

    An unknown name raises :class:`UnknownNameError` listing the shipped names; a path that does not
    exist, or is a folder where the kind is a file (or the other way round), raises :class:`AssetError`.
    """
    label, suffix = KINDS[kind].label, KINDS[kind].suffix
    if isinstance(name_or_path, str) and is_name(name_or_path):
        shipped = names(kind)
        if name_or_path not in shipped:
            hint = f" (or give the path of a {suffix} file)" if suffix else " (or give the path of a folder holding benchmarks.toml)"
            raise UnknownNameError(label, name_or_path, shipped, hint=hint)
        return _folder(kind) / f"{name_or_path}{suffix}"
    path = Path(name_or_path).resolve()
    if suffix and path.is_dir():
        raise AssetError(f"{label} file {path} is a folder, not a {suffix} file")
    if not suffix and path.is_file():
        raise AssetError(f"{label} folder {path} is a file, not a folder holding benchmarks.toml")
    if not (path.is_file() if suffix else path.is_dir()):
        raise AssetError(f"{label} {'file' if suffix else 'folder'} {path} does not exist")
    return path


def shown(kind: str, name_or_path: str | Path) -> str:
    """How messages and records name an asset: a shipped one by its name, anything else by its path."""
    if isinstance(name_or_path, str) and is_name(name_or_path):
        return name_or_path
    path = Path(name_or_path).absolute()  # not resolved: an installed asset may be a link out of the package
    shipped = _folder(kind).resolve()
    if path.parent.resolve() == shipped and path.name.removesuffix(KINDS[kind].suffix) in names(kind):
        return path.name.removesuffix(KINDS[kind].suffix)
    return str(path)


__all__ = ["KINDS", "AssetKind", "is_name", "locate", "names", "shown"]
