"""Trainees by name: the rule a person's name follows, and a person's trials across sessions.

A trainee is local and unauthenticated: the name a person types in the station (stored as the
trial's ``trainee``, operator ``person`` in its summary) is the identity, compared case-insensitively
(:func:`name_key`). :func:`trainee_name` is the one check of a name; :func:`known_trainees` and
:func:`trainee_trials` read the trial store (no schema of their own).
"""

from __future__ import annotations

import unicodedata

from twinscope.app.operator.trainee import trainee_presets
from twinscope.app.trials.store import TrialRecord, TrialStatus, TrialStore
from twinscope.twin.errors import TwinscopeError

__all__ = [
    "MAX_NAME_CHARS",
    "NAME_RULE",
    "NOT_AUTHENTICATED",
    "TraineeNameError",
    "known_trainees",
    "name_key",
    "trainee_name",
    "trainee_trials",
]

MAX_NAME_CHARS = 40
PUNCTUATION = frozenset(" -.'\u2019")  # space, hyphen, full stop, apostrophe (typewriter and typographic)
NAME_RULE = (
    f"a trainee name is 1 to {MAX_NAME_CHARS} characters: letters (any script), digits, spaces, '-', '.' and "
    "apostrophes, and not a scripted preset's name"
)
NOT_AUTHENTICATED = "trainee names are not authenticated: anyone with the station's address (and its token) can train under any name"


class TraineeNameError(TwinscopeError):
    """A trainee name breaks :data:`NAME_RULE`."""


def _allowed(char: str) -> bool:
    category = unicodedata.category(char)
    return category[0] in "LM" or category == "Nd" or char in PUNCTUATION  # M: the marks some scripts write letters with


def trainee_name(raw: str, known: tuple[str, ...] = ()) -> str:
    """The name as stored: NFC, trimmed, and spelt as a `known` name that is the same trainee; else TraineeNameError."""
    name = unicodedata.normalize("NFC", raw).strip()
    if not name:
        raise TraineeNameError(f"{NAME_RULE}; got an empty name")
    if len(name) > MAX_NAME_CHARS:
        raise TraineeNameError(f"{NAME_RULE}; got {len(name)} characters")
    bad = sorted({char for char in name if not _allowed(char)})
    if bad:
        shown = ", ".join(repr(char) if char.isprintable() else f"U+{ord(char):04X}" for char in bad)
        raise TraineeNameError(f"{NAME_RULE}; got {shown}")
    if name_key(name) in {name_key(preset) for preset in trainee_presets()}:
        raise TraineeNameError(f"{NAME_RULE} ({', '.join(trainee_presets())}); got {name!r}")
    return next((other for other in known if name_key(other) == name_key(name)), name)


def name_key(name: str) -> str:
    """A trainee's identity: two names are the same trainee when their keys are equal (case-insensitive)."""
    return unicodedata.normalize("NFC", name).strip().casefold()


def _person_trials(store: TrialStore, status: TrialStatus | None) -> list[TrialRecord]:
    """Trials a person drove (the station's summary says operator ``person``); trials without a summary are left out."""
    return [r for r in store.trials(status=status) if (r.summary or {}).get("operator") == "person"]


def known_trainees(store: TrialStore) -> tuple[str, ...]:
    """The names people trained under in the store (each trainee once, as last spelt), sorted case-insensitively."""
    names = {name_key(r.trainee): r.trainee for r in _person_trials(store, "complete")}
    return tuple(sorted(names.values(), key=name_key))


def trainee_trials(store: TrialStore, name: str, *, status: TrialStatus | None = "complete") -> list[TrialRecord]:
    """The person's trials under `name` (case-insensitive) in every session of the store, by trial id."""
    key = name_key(name)
    return [r for r in _person_trials(store, status) if name_key(r.trainee) == key]
