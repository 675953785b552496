"""Trial speed: one whole headless trial on one core, and what each part of the tick costs.

The trial is the intermediate trainee on benchmark two with assistance on, seed 0, run to its end
(trainee, device, teleoperation, RDT, ODT, SCOPE, fixtures, metrics); on another scene
(``--scene``, ``--sct``) its SCT set's last benchmark. `real_time_factor` is
simulated over wall time of that run. The per-part figures come from a second run of the same trial
with each part timed (the timers add a little), as mean microseconds per tick.
"""

from __future__ import annotations

import time
from typing import Any

from twinscope.app.devices.simulated import SimulatedDevice
from twinscope.app.trials.trial import TrialLoop, TrialSpec
from twinscope.scope.sct import load_benchmarks
from twinscope.twin.scene import load_scene


def _timed(owner: object, method: str, totals: dict[str, int], part: str) -> None:
    inner = getattr(owner, method)

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter_ns()
        try:
            return inner(*args, **kwargs)
        finally:
            totals[part] = totals.get(part, 0) + time.perf_counter_ns() - start

    setattr(owner, method, timed)


def run(scene: str = "dlr", sct: str | None = None) -> dict[str, Any]:
    benchmark = max(load_benchmarks(sct if sct is not None else load_scene(scene).info.sct))
    spec = TrialSpec(benchmark=benchmark, assist=True, trainee="intermediate", seed=0, scene=scene, sct=sct)
    summary = TrialLoop(spec).run()
    figures: dict[str, Any] = {
        "benchmark": benchmark,
        "outcome": summary["outcome"],
        "sim_time_s": summary["sim_time_s"],
        "wall_time_s": summary["wall_time_s"],
        "real_time_factor": summary["sim_time_s"] / summary["wall_time_s"],
        "tick_us_p50": summary["tick_us_p50"],
        "tick_us_p99": summary["tick_us_p99"],
    }
    loop = TrialLoop(spec)
    device = loop.device
    assert isinstance(device, SimulatedDevice)  # the spec's scripted trainee on the virtual device
    totals: dict[str, int] = {}
    parts = (
        (device.hand, "step", "trainee"), (device.virtual, "step", "device"), (loop.guard, "apply", "guard"), (loop.teleop, "step", "teleop"),
        (loop.twin.robot, "step", "rdt"), (loop.twin.objects, "step", "odt"), (loop.twin, "check_sync", "sync"),
        (loop.engine, "tick", "scope"), (loop.pipeline, "tick", "fixtures"), (loop, "_measure", "metrics"),
    )  # fmt: skip
    for owner, method, part in parts:
        _timed(owner, method, totals, part)
    loop.run()
    for part, total_ns in sorted(totals.items(), key=lambda item: -item[1]):
        figures[f"{part}_us_per_tick"] = total_ns / loop.ticks / 1e3
    return figures
