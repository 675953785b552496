"""What a newcomer is told: the page's first-run guidance, and the message while the simulation compiles.

numba compiles the tick's kernels on their first call and keeps them in its cache
(``cache=True``); on a fresh install (or after a kernel's source changed) the first trial or the
station's warm-up waits for that. :func:`kernels_cached` tells, without compiling anything, whether
every kernel module has a cache entry newer than its source; :func:`compile_notice` is the one line
the CLI prints (stderr) when it has not.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

__all__ = ["GUIDANCE", "KERNEL_MODULES", "PREPARING", "compile_notice", "kernels_cached"]

GUIDANCE = (
    "**First time here?** Choose *Operator* **me (gizmo)** to drive yourself, then *Start*. "
    "Drag the gizmo: it is your hand on the handle. *Clutch pressed* moves your hand without the instrument; "
    "the *Grip* slider closes the jaws. **E-STOP** (or the Escape key) stops a trial at once. "
    "*View*: **endoscope** looks through the endoscope's port, **free** lets you orbit."
)
PREPARING = (
    "**Preparing the simulation:** compiling its kernels (first start only, about a minute). The station appears here when it is ready."
)
KERNEL_MODULES = (  # every module of numba kernels a trial calls
    "twinscope.twin.spatial",
    "twinscope.twin.ik_kernel",
    "twinscope.twin.odt_kernel",
    "twinscope.fixtures.kernel",
    "twinscope.app.operator.hand",
    "twinscope.app.operator.trainee_kernel",
    "twinscope.app.operator.device_kernel",
    "twinscope.app.operator.teleop_kernel",
)


def _cached(dispatcher: Any, source: Path) -> bool:
    """Whether numba's cache holds an index for `dispatcher` written after `source` last changed."""
    try:
        index = Path(dispatcher._cache._cache_file._index_path)  # numba 0.68 (pinned): where load_overload looks
    except AttributeError:  # another numba: not known, so the notice is printed
        return False
    return index.is_file() and index.stat().st_mtime >= source.stat().st_mtime


def kernels_cached(modules: tuple[str, ...] = KERNEL_MODULES) -> bool:
    """Whether every module of `modules` has at least one kernel in numba's cache, newer than the module's source.

    Imports the modules (a trial imports them anyway) but compiles nothing.
    """
    from numba.core.dispatcher import Dispatcher

    for name in modules:
        module = importlib.import_module(name)
        source = Path(module.__file__ or "")
        kernels = [value for value in vars(module).values() if isinstance(value, Dispatcher) and value.__module__ == name]
        if kernels and not any(_cached(kernel, source) for kernel in kernels):
            return False
    return True


def compile_notice(command: str, cached: bool) -> str | None:
    """The line `command` prints before it compiles (None: the cache is warm, nothing to say)."""
    if cached:
        return None
    return f"twinscope {command}: compiling the simulation's kernels (first start only, about a minute)"
