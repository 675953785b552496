"""Clean stops on SIGINT and SIGTERM for the long commands (``trial``, ``study``, ``serve``, ``replay``, ``device-sim``).

A command installs the handlers once, before its work starts, and runs its loop in :func:`polled`::

    stops.install()
    with stops.polled():                  # a signal now only sets the flag
        while working and stops.received() is None:
            ...                           # one tick, one trial
    stop = stops.received()
    if stop is not None:
        print(f"twinscope trial: stopped ({stop.name}); trial 12 stored as aborted at 3.4 s", file=sys.stderr)
        return stop.exit_code             # 130 (SIGINT), 143 (SIGTERM)

Inside :func:`polled` a signal sets the flag (and calls the block's callback, if any): the loop
checks :func:`received` between ticks or trials (a function call and a global read), so a physics
tick or a store transaction is never cut in the middle. Outside it, a signal raises :class:`Stopped`
at once, as Ctrl-C raises KeyboardInterrupt, so a command stopped while it sets up ends too;
:class:`Stopped` is a :class:`SystemExit`, so ``except Exception`` does not swallow it and, uncaught,
it ends the process quietly with the exit code. A trial loop takes :func:`reason` as its stop check
(:meth:`~twinscope.app.trials.trial.TrialLoop.run`): ``"stopped by SIGINT"`` is its abort reason.

Worker processes call :func:`end_with_parent` first (Linux: the kernel sends them SIGTERM when the
parent dies, even by SIGKILL), then :func:`install`; a parent starts them inside :func:`blocked`, so
a Ctrl-C while a worker is still importing waits for the worker's handlers instead of printing a
KeyboardInterrupt traceback.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

__all__ = ["SIGNALS", "Stop", "Stopped", "blocked", "end_with_parent", "exit_code", "install", "polled", "reason", "received"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass(frozen=True)
class Stop:
    """A stop signal that came."""

    signal: int

    @property
    def name(self) -> str:
        """``SIGINT``, ``SIGTERM``."""
        return signal.Signals(self.signal).name

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports a process the signal ended: 130, 143."""
        return 128 + self.signal


class Stopped(SystemExit):
    """A stop signal came outside :func:`polled`; its code is the exit code (130, 143)."""

    def __init__(self, stop: Stop) -> None:
        super().__init__(stop.exit_code)
        self.stop = stop


_received: Stop | None = None
_callbacks: list[Callable[[], None]] = []  # of the open polled() blocks, innermost last
_depth = 0  # polled() blocks open


def _handle(signum: int, _frame: object) -> None:
    global _received
    if _received is None:
        _received = Stop(signum)
    if _depth == 0:
        raise Stopped(_received)
    for callback in _callbacks:
        callback()


def install() -> None:
    """Handle SIGINT and SIGTERM in this process from now on (main thread only); unblocks them if :func:`blocked` was inherited."""
    for signum in SIGNALS:
        signal.signal(signum, _handle)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)


def received() -> Stop | None:
    """The first stop signal that came (None: none yet)."""
    return _received


def exit_code() -> int:
    """The exit code of a command the stop signal ended (130, 143); 0 before one came."""
    return 0 if _received is None else _received.exit_code


def reason() -> str | None:
    """A trial loop's stop check: ``"stopped by SIGINT"`` once a stop signal came, else None."""
    return None if _received is None else f"stopped by {_received.name}"


@contextmanager
def polled(callback: Callable[[], None] | None = None) -> Iterator[None]:
    """Within the block a stop signal only sets the flag (and calls `callback`, e.g. to wake a waiting loop)."""
    global _depth
    _depth += 1
    if callback is not None:
        _callbacks.append(callback)
    try:
        yield
    finally:
        if callback is not None:
            _callbacks.remove(callback)
        _depth -= 1


@contextmanager
def blocked() -> Iterator[None]:
    """SIGINT and SIGTERM held back (delivered when the block ends): child processes started within start with them blocked."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def end_with_parent() -> None:
    """In a child process (multiprocessing): SIGTERM to this process when its parent ends, however it ends (Linux).

    If the parent is already gone (it died before this call), this process ends at once with exit code 143.
    """
    parent = multiprocessing.parent_process()
    if parent is None:
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the parent's own stop still ends its workers
        return
    if os.getppid() != parent.pid:
        os._exit(128 + signal.SIGTERM)
