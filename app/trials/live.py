"""A trial in real time with a device a hand holds (``twinscope trial --device network|sigma7``).

The one trial loop (:class:`~twinscope.app.trials.trial.TrialLoop`), paced to the wall clock at 1 kHz
(:class:`~twinscope.app.trials.pacing.Pacer`) with the cyclic garbage collector off, and stored as
``twinscope trial`` stores a scripted one. A period longer than the device's ``[safety] stall_after``
cuts the force and aborts the trial; so does a stop request (a signal) or the device's e-stop button.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from typing import Any

from twinscope.app.devices.interface import OperatorDevice
from twinscope.app.trials.pacing import Pacer, stall_reason
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialLoop, TrialSpec, begin_stored_trial, skill_metrics
from twinscope.twin.errors import TwinscopeError


class TrialStopped(TwinscopeError):
    """A stop request came before the trial began."""


def run_paced(
    loop: TrialLoop, *, stop: Callable[[], str | None] = lambda: None, after_tick: Callable[[TrialLoop], None] | None = None
) -> Pacer:
    """Tick `loop` once per millisecond of wall time until it ends; `stop()` returning a reason aborts it.

    `after_tick` runs after every tick (a bench's fault injection). Returns the pacer with the periods.
    """
    pacer = Pacer()
    device = loop.device
    stall_after = loop.device_params.safety.stall_after if device is not None and device.haptic else float("inf")
    clock = time.perf_counter
    gc.disable()  # a collection costs up to a few ms on a tick
    try:
        pacer.start()
        wall_start = clock()
        while loop.outcome is None:
            start = pacer.wait()
            reason = stop()
            if reason is not None:
                loop.abort(reason)
            elif pacer.last_period_s > stall_after:
                loop.abort(stall_reason(pacer.last_period_s))
            else:
                loop.advance()
            pacer.worked(start, clock())
            if after_tick is not None:
                after_tick(loop)
        loop.wall_time_s = clock() - wall_start
    finally:
        gc.enable()
    return pacer


def run_live_trial(
    store: TrialStore,
    session_id: int,
    spec: TrialSpec,
    device: OperatorDevice,
    *,
    stop: Callable[[], str | None] = lambda: None,
    after_tick: Callable[[TrialLoop], None] | None = None,
) -> dict[str, Any]:
    """Run one trial with `device` in real time and store it; its summary with ``trial_id`` and the loop's timing."""
    loop = TrialLoop(spec, device)  # the device's start() waits for it (a network device's first datagram)
    if stop() is not None:
        raise TrialStopped(f"{stop()} before the device connected; nothing stored")
    with begin_stored_trial(store, session_id, None, spec, trial_index=None, synthetic=device.synthetic) as handle:
        loop.attach(handle)
        pacer = run_paced(loop, stop=stop, after_tick=after_tick)
        rate = pacer.rate(window=len(pacer.periods) or 1)
        summary = loop.summary()
        summary["station"] = {
            "period_us_p50": rate.period_us_p50,
            "period_us_p99": rate.period_us_p99,
            "overruns": rate.overruns,
            "slips": rate.slips,
        }
        handle.finish(summary["outcome"], summary, skill_metrics(summary))
    return {"trial_id": handle.trial_id, **summary}
