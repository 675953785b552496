"""Run in each worker process of the embedded cluster at its start (Dask's worker preload)."""

from __future__ import annotations

import signal

from twinscope.app import stops
from twinscope.app.trials import trial  # noqa: F401  (imported now, while the cluster starts, not in the first trial)


def dask_setup(worker: object) -> None:
    """The terminal's Ctrl-C reaches the whole process group, but only the driver acts on it (its trials end aborted);
    a driver killed outright takes its workers with it (SIGTERM from the kernel)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stops.end_with_parent()
