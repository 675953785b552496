"""The exception hierarchy shared by every twinscope package.

Every error a user can provoke is a :class:`TwinscopeError`; its message names the bad value and,
where there is a finite set, the valid choices.
"""

from __future__ import annotations


class TwinscopeError(Exception):
    """Root of all errors raised on purpose by twinscope."""


class ConfigError(TwinscopeError):
    """A parameter, a data file or the name of one is wrong: the family of :class:`ParameterError` and :class:`AssetError`."""


class ParameterError(ConfigError):
    """A parameter is missing, unknown, of the wrong type or out of range.

    ``owner`` is the parameter class and ``field`` the parameter (a dotted path below the class for
    a nested one); ``detail`` says what is wrong ("must be a finite number in [0.0, 1.0], got 2.0"),
    so that the reader of a file can restate the error with the file and the key path.
    """

    def __init__(self, detail: str, *, owner: str | None = None, field: str | None = None) -> None:
        self.detail = detail
        self.owner = owner
        self.field = field
        subject = ".".join(part for part in (owner, field) if part)
        super().__init__(f"{subject} {detail}" if field else (f"{subject}: {detail}" if subject else detail))


class AssetError(ConfigError):
    """An asset file (scene, SCT, robot, device, preset, ...) is missing or malformed; the message names the file and the key."""


class UnknownNameError(TwinscopeError, KeyError):
    """A name (frame, joint, object, state, asset, ...) that does not exist was asked for."""

    def __init__(self, kind: str, name: str, valid: list[str] | tuple[str, ...], *, hint: str = "") -> None:
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; valid {kind}s are: {', '.join(self.valid)}{hint}")

    def __str__(self) -> str:  # KeyError would otherwise quote the whole message
        return self.args[0]


class InvalidCommandError(TwinscopeError):
    """A motion command contains non-finite values or has the wrong shape."""


class TargetBehindTrocarError(TwinscopeError):
    """A TCP target lies outside the patient (not deep enough past the trocar point)."""


class UnreachableTargetError(TwinscopeError):
    """No posture reaches a target through the trocar within the joint limits."""


class DeviceError(TwinscopeError):
    """An operator device cannot be used: its backend is not installed, its SDK is missing, or it is not connected."""
