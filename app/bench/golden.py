"""Golden trials: a few seeded trials whose summaries are stored and compared within tolerances.

A seed gives the same trial on one machine with one set of libraries; across CPUs, library versions
or a rewritten kernel the results move in the last bits and, through contact physics, a little
more. The golden trials hold the code to its behaviour within tolerances measured for that: each
trial (and an evidence trial beside it) is rerun under perturbations of last-bit size (`perturbed`:
the ring's start or the start TCP moved, or every tick's command), and each field's tolerance covers
the spread seen, times a margin (`tests/golden/README.md` has the derivation and the figures).

`twinscope bench golden` reruns the stored trials and compares (run it from the repository's root).
As a program (by path also in an older checkout's environment, whose trial loop is the flat
`twinscope.app.trial`, to get the "before" figures of a before/after table):

    python -m twinscope.app.bench.golden write [--out FILE] [--workers N]   # the golden file, with tolerances
    python -m twinscope.app.bench.golden write --no-perturbations --out before/golden_trials.json
    python -m twinscope.app.bench.golden check [--golden FILE] [--workers N]
    python -m twinscope.app.bench.golden table BEFORE.json AFTER.json
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import inspect
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal

import numpy as np

from twinscope.twin.errors import TwinscopeError

try:
    from twinscope.app.trials.trial import TrialLoop, TrialSpec
except ImportError:  # an older checkout, with the flat app/ layout, for a before/after table
    from twinscope.app.trial import TrialLoop, TrialSpec  # type: ignore[import-not-found,no-redef]

GOLDEN_FILE = Path("tests/golden/golden_trials.json")  # relative to the repository's root

# (trainee, benchmark, assistance, seed): both benchmarks, assistance on and off, both presets of the
# trial matrix; seeds whose outcome and counts stay the same under every perturbation below.
TRIALS: tuple[tuple[str, int, bool, int], ...] = (
    ("intermediate", 1, True, 0),
    ("intermediate", 2, True, 0),
    ("intermediate", 2, False, 0),
    ("novice", 1, False, 0),
    ("novice", 2, True, 0),
    ("novice", 2, False, 0),
)
# Trials run only to measure spreads (the next seed of each golden trial): more evidence for the tolerances.
EVIDENCE_TRIALS = tuple((trainee, benchmark, assist, seed + 1) for trainee, benchmark, assist, seed in TRIALS)

# Perturbations of last-bit size (see `perturbed`): the start moved, or every tick's command.
PERTURBATIONS: tuple[dict[str, Any], ...] = (
    {"ring_shift_m": (1e-12, 0.0, 0.0)},
    {"ring_shift_m": (0.0, -1e-12, 0.0)},
    {"ring_shift_m": (1e-9, 0.0, 0.0)},
    {"ring_shift_m": (-1e-9, 0.0, 0.0)},
    {"ring_shift_m": (0.0, 1e-9, 0.0)},
    {"ring_shift_m": (0.0, -1e-9, 0.0)},
    {"tcp_shift_m": (1e-12, 0.0, 0.0)},
    {"tcp_shift_m": (0.0, 0.0, -1e-12)},
    {"command_noise_m": 1e-12, "noise_seed": 1},
    {"command_noise_m": 1e-12, "noise_seed": 2},
    {"command_noise_m": 1e-12, "noise_seed": 3},
)

SKILL_FIELDS = ("duration_s", "force_sum", "torque_sum", "force_integral_Ns")
FAILURE_FIELDS = ("grasp_failure", "drop_en_route", "dropoff_failure", "pad_collisions")
SCALAR_FIELDS = ("duration_s", "max_rendered_force_N", "rcm_error_max_mm", "tcp_error_max_mm")
COUNT_FIELDS = ("clutch_count",)
MARGIN = 3.0  # each tolerance: this many times the largest spread measured for its field
DURATION_STEP_S = 0.01  # durations move in steps of the loop's checks (outcome every 10 ms, SCOPE's state every 4 ms)


def fields(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The compared fields of a trial summary, flat: ``skills.pick.duration_s``, ``failures.grasp_failure``, ..."""
    flat: dict[str, Any] = {"outcome": summary["outcome"]}
    flat |= {name: float(summary[name]) for name in SCALAR_FIELDS}
    for skill, figures in summary["skills"].items():
        flat |= {f"skills.{skill}.{name}": float(figures[name]) for name in SKILL_FIELDS}
    flat |= {f"failures.{name}": int(summary["failures"][name]) for name in FAILURE_FIELDS}
    flat |= {name: int(summary[name]) for name in COUNT_FIELDS}
    return flat


FieldKind = Literal["exact", "count", "value"]


def field_kind(name: str) -> FieldKind:
    """How a field's tolerance is stated: ``exact`` (the outcome), ``count`` (an integer), ``value`` (a float)."""
    if name == "outcome":
        return "exact"
    if name.startswith("failures.") or name in COUNT_FIELDS:
        return "count"
    return "value"


def spec_of(trainee: str, benchmark: int, assist: bool, seed: int) -> dict[str, Any]:
    """A golden trial's TrialSpec fields (the rest at their defaults: the shipped scene, device, time limit)."""
    return {"trainee": trainee, "benchmark": benchmark, "assist": assist, "seed": seed}


def trial_name(spec: Mapping[str, Any]) -> str:
    """``novice_b2_assist_on_seed0``: how trials are named in the golden file and in messages."""
    return f"{spec['trainee']}_b{spec['benchmark']}_assist_{'on' if spec['assist'] else 'off'}_seed{spec['seed']}"


# --- running ---------------------------------------------------------------------------------


@contextlib.contextmanager
def perturbed(perturbation: Mapping[str, Any]) -> Iterator[None]:
    """Trials made in this process while open start (or run) perturbed as `perturbation` says.

    ``ring_shift_m``: the seeded ring start position moved by this [m], world; ``tcp_shift_m``: the
    start TCP position moved by this [m], world; ``command_noise_m``: every tick's TCP command
    position moved by a uniform random amount in [-this, this] [m] per axis (seeded by ``noise_seed``).
    """
    from twinscope.twin.digital_twin import DigitalTwin

    ring_start, reset, step = TrialLoop._ring_start, DigitalTwin.reset, DigitalTwin.step
    ring_shift = np.asarray(perturbation.get("ring_shift_m", (0.0, 0.0, 0.0)), dtype=float)
    tcp_shift = np.asarray(perturbation.get("tcp_shift_m", (0.0, 0.0, 0.0)), dtype=float)
    noise = float(perturbation.get("command_noise_m", 0.0))
    rng = np.random.default_rng(perturbation.get("noise_seed", 0))

    def shifted_ring_start(loop: Any, *args: Any) -> np.ndarray:
        T_world_ring = np.array(ring_start(loop, *args), dtype=float)
        T_world_ring[:3, 3] += ring_shift
        return T_world_ring

    def shifted_reset(twin: Any, T_world_tcp: np.ndarray | None = None, *args: Any, **kwargs: Any) -> Any:
        T = np.array(twin.scene.start.T_world_tcp if T_world_tcp is None else T_world_tcp, dtype=float)
        T[:3, 3] += tcp_shift
        return reset(twin, T, *args, **kwargs)

    def noisy_step(twin: Any, T_world_tcp_command: np.ndarray, *args: Any, **kwargs: Any) -> Any:
        T = np.array(T_world_tcp_command, dtype=float)
        T[:3, 3] += rng.uniform(-noise, noise, 3)
        return step(twin, T, *args, **kwargs)

    patches: tuple[tuple[type, str, Any, Any, str], ...] = (
        (TrialLoop, "_ring_start", ring_start, shifted_ring_start, "ring_shift_m"),
        (DigitalTwin, "reset", reset, shifted_reset, "tcp_shift_m"),
        (DigitalTwin, "step", step, noisy_step, "command_noise_m"),
    )
    for owner, method, _, replacement, key in patches:
        if key in perturbation:
            setattr(owner, method, replacement)
    try:
        yield
    finally:
        for owner, method, original, _, _ in patches:
            setattr(owner, method, original)


def run_trial(job: tuple[Mapping[str, Any], Mapping[str, Any]]) -> dict[str, Any]:
    """One golden trial, perturbed as the job says; its compared fields and wall time [s]."""
    spec, perturbation = job
    with perturbed(perturbation):
        summary = TrialLoop(TrialSpec(**spec)).run()
    return {"fields": fields(summary), "wall_time_s": summary["wall_time_s"]}


def run_trials(jobs: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]], workers: int | None) -> list[dict[str, Any]]:
    """The jobs in worker processes (each trial alone in its process; results do not depend on the count)."""
    with ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        return list(pool.map(run_trial, jobs))


# --- tolerances ------------------------------------------------------------------------------


def spreads(nominal: Mapping[str, Any], runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Largest deviation of each field of the perturbed runs from the unperturbed trial (the outcome: every outcome seen)."""
    spread: dict[str, Any] = {"outcome": sorted({nominal["outcome"], *(run["outcome"] for run in runs)})}
    for name, value in nominal.items():
        if name != "outcome":
            spread[name] = max((abs(run[name] - value) for run in runs), default=0.0)
    return spread


def _widest(spread: Mapping[str, float]) -> str | None:
    """The trial with the largest spread (None when nothing moved)."""
    widest = max(spread, key=spread.__getitem__, default=None)
    return widest if widest is not None and spread[widest] > 0.0 else None


def tolerances(trials: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each field's tolerance from the spreads measured on `trials` (golden and evidence trials).

    Counts: MARGIN times the largest spread, rounded up (0 when no perturbation changed the count).
    Values: ``abs`` + ``rel`` x |golden|. ``rel`` is MARGIN times the largest spread relative to the
    field's value in any trial (a trial whose contacts did not branch under the perturbations may branch
    under a code change: the most sensitive trial sets the tolerance for all). ``abs`` is MARGIN times
    the largest spread where the field is zero; for durations at least one step, DURATION_STEP_S.
    """
    result: dict[str, dict[str, Any]] = {"outcome": {"kind": "exact"}}
    for name in (name for name in trials[0]["golden"] if name != "outcome"):
        spread = {t["name"]: t["spread"][name] for t in trials}
        if field_kind(name) == "count":
            widest = max(spread.values())
            result[name] = {"kind": "count", "abs": math.ceil(MARGIN * widest), "spread_max": widest, "spread_max_trial": _widest(spread)}
            continue
        relative = {t["name"]: spread[t["name"]] / abs(t["golden"][name]) for t in trials if t["golden"][name] != 0.0}
        at_zero = [spread[t["name"]] for t in trials if t["golden"][name] == 0.0]
        floor = DURATION_STEP_S if name.endswith("duration_s") else 0.0
        result[name] = {
            "kind": "value",
            "rel": MARGIN * max(relative.values(), default=0.0),
            "abs": max(MARGIN * max(at_zero, default=0.0), floor),
            "relative_spread_max": max(relative.values(), default=0.0),
            "relative_spread_max_trial": _widest(relative),
            "spread_at_zero_max": max(at_zero, default=0.0),
        }
    return result


def allowed(tolerance: Mapping[str, Any], golden: Any) -> float:
    """The largest deviation from the golden value that the tolerance allows."""
    if tolerance["kind"] == "exact":
        return 0.0
    if tolerance["kind"] == "count":
        return float(tolerance["abs"])
    return float(tolerance["abs"] + tolerance["rel"] * abs(golden))


def violations(golden: Mapping[str, Any], measured: Mapping[str, Any], tolerance: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Every field of a rerun trial outside its tolerance, one line each (empty: the trial holds)."""
    found = []
    for name, value in golden.items():
        if name not in measured:
            found.append(f"{name}: missing from the rerun trial")
        elif tolerance[name]["kind"] == "exact":
            if measured[name] != value:
                found.append(f"{name}: {measured[name]!r}, golden {value!r}")
        elif not abs(measured[name] - value) <= allowed(tolerance[name], value):
            change, limit = measured[name] - value, allowed(tolerance[name], value)
            found.append(f"{name}: {measured[name]:.9g}, golden {value:.9g}: moved {change:+.3g}, tolerance {limit:.3g}")
    return found


# --- the golden file -------------------------------------------------------------------------


def code_version() -> dict[str, Any]:
    """Which code ran the trials: twinscope's version, where it lives and its git commit (if a checkout), the libraries."""
    source = Path(inspect.getfile(TrialLoop)).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "describe", "--always", "--dirty", "--abbrev=12"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    libraries = ("numpy", "pin", "pybullet", "numba")
    return {
        "twinscope": importlib.metadata.version("twinscope"),
        "source": str(source),
        "git": commit,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "libraries": {name: importlib.metadata.version(name) for name in libraries},
    }


def write(out: Path, workers: int | None, perturb: bool = True) -> dict[str, Any]:
    """Run the golden trials and write the golden file; with perturb also their spreads and tolerances.

    With perturb, every golden and evidence trial also runs under every perturbation; those runs' fields
    go to ``perturbed_runs.json`` beside `out` (the raw evidence), their spreads and the tolerances into `out`.
    """
    golden_specs = [spec_of(*trial) for trial in TRIALS]
    specs = golden_specs + ([spec_of(*trial) for trial in EVIDENCE_TRIALS] if perturb else [])
    perturbations = PERTURBATIONS if perturb else ()
    jobs = [(spec, perturbation) for spec in specs for perturbation in ({}, *perturbations)]
    start = time.perf_counter()
    results = iter(run_trials(jobs, workers))
    trials, runs = [], {}
    for spec in specs:
        nominal = next(results)
        under_perturbations = [next(results)["fields"] for _ in perturbations]
        trial = {"name": trial_name(spec), "spec": spec, "golden": nominal["fields"], "wall_time_s": nominal["wall_time_s"]}
        if perturb:
            trial["spread"] = spreads(nominal["fields"], under_perturbations)
            runs[trial["name"]] = [list(run.values()) for run in under_perturbations]
        trials.append(trial)
    document: dict[str, Any] = {
        "written_by": code_version(),
        "written_unix_s": time.time(),
        "wall_time_s": time.perf_counter() - start,
        "trials": trials[: len(golden_specs)],
    }
    if perturb:
        document |= {
            "margin": MARGIN,
            "duration_step_s": DURATION_STEP_S,
            "perturbations": list(perturbations),
            "evidence_trials": trials[len(golden_specs) :],
            "tolerances": tolerances(trials),
        }
    out.parent.mkdir(parents=True, exist_ok=True)
    if perturb:
        raw = {"perturbations": list(perturbations), "fields": list(trials[0]["golden"]), "runs": runs}
        (out.parent / "perturbed_runs.json").write_text(json.dumps(raw) + "\n")
    out.write_text(json.dumps(document, indent=1) + "\n")
    return document


def load(path: Path) -> dict[str, Any]:
    """A golden file, checked for the parts a comparison needs."""
    try:
        document: dict[str, Any] = json.loads(path.read_text())
    except FileNotFoundError:
        raise TwinscopeError(
            f"golden trials file {path} not found in {Path.cwd()}; run from the repository's root, "
            "or name the file: python -m twinscope.app.bench.golden check --golden FILE"
        ) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise TwinscopeError(f"golden trials file {path} cannot be read: {exc}") from None
    for key in ("written_by", "trials"):
        if key not in document:
            raise TwinscopeError(f"golden trials file {path} has no {key!r}")
    return document


def check(golden_file: Path = GOLDEN_FILE, workers: int | None = None) -> dict[str, Any]:
    """Rerun the stored golden trials and compare each field with its tolerance."""
    document = load(golden_file)
    if "tolerances" not in document:
        raise TwinscopeError(f"golden trials file {golden_file} has no tolerances (it was written with --no-perturbations)")
    start = time.perf_counter()
    reruns = run_trials([(trial["spec"], {}) for trial in document["trials"]], workers)
    figures: dict[str, Any] = {"golden_file": str(golden_file), "golden_written_by": document["written_by"]["git"]}
    failing = []
    for trial, rerun in zip(document["trials"], reruns, strict=True):
        found = violations(trial["golden"], rerun["fields"], document["tolerances"])
        figures[trial["name"]] = {"outcome": rerun["fields"]["outcome"], "duration_s": rerun["fields"]["duration_s"], "violations": found}
        failing += [f"{trial['name']}: {line}" for line in found]
    figures["holds"] = not failing
    figures["violations"] = failing
    figures["wall_time_s"] = time.perf_counter() - start
    return figures


def run(workers: int | None = None) -> dict[str, Any]:
    """`twinscope bench golden`: the stored golden trials rerun and compared."""
    return check(GOLDEN_FILE, workers)


def table(before: Mapping[str, Any], after: Mapping[str, Any]) -> str:
    """Each field of each trial in two golden files, the change and the tolerance (from `after`, else `before`)."""
    tolerance = after.get("tolerances") or before.get("tolerances") or {}
    lines = [f"before: {_written_by(before)}", f"after:  {_written_by(after)}"]
    lines.append(f"{'trial / field':<44} {'before':>12} {'after':>12} {'change':>11} {'allowed':>10}  within")
    after_trials = {trial["name"]: trial for trial in after["trials"]}
    for trial in before["trials"]:
        other = after_trials.get(trial["name"])
        lines.append(trial["name"] + ("" if other else "  (not in after)"))
        if other is None:
            continue
        for name, value in trial["golden"].items():
            new = other["golden"].get(name)
            if name == "outcome" or new is None:
                lines.append(f"  {name:<42} {value!s:>12} {new!s:>12} {'':>11} {'':>10}  {'yes' if new == value else 'NO'}")
                continue
            limit = allowed(tolerance[name], value) if name in tolerance else math.nan
            within = "" if math.isnan(limit) else ("yes" if abs(new - value) <= limit else "NO")
            lines.append(f"  {name:<42} {value:>12.6g} {new:>12.6g} {new - value:>+11.3g} {limit:>10.3g}  {within}")
    outside = sum(line.endswith("  NO") for line in lines)
    lines.append(f"{outside} field(s) outside their tolerance")
    return "\n".join(lines)


def _written_by(document: Mapping[str, Any]) -> str:
    written_by = document["written_by"]
    return written_by["git"] or f"twinscope {written_by['twinscope']} at {written_by['source']}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m twinscope.app.bench.golden", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    write_command = commands.add_parser("write", help="run the golden trials and their perturbations, write the golden file")
    write_command.add_argument("--out", type=Path, default=GOLDEN_FILE)
    write_command.add_argument("--workers", type=int, default=None)
    write_command.add_argument("--no-perturbations", action="store_true", help="the trials only, no tolerances (a 'before' file)")
    check_command = commands.add_parser("check", help="rerun the golden trials and compare them with the golden file")
    check_command.add_argument("--golden", type=Path, default=GOLDEN_FILE)
    check_command.add_argument("--workers", type=int, default=None)
    table_command = commands.add_parser("table", help="a before/after table of two golden files")
    table_command.add_argument("before", type=Path)
    table_command.add_argument("after", type=Path)
    args = parser.parse_args(argv)
    try:
        return _command(args)
    except TwinscopeError as exc:
        print(f"golden: error: {exc}", file=sys.stderr)
        return 2


def _command(args: argparse.Namespace) -> int:
    if args.command == "write":
        document = write(args.out, args.workers, perturb=not args.no_perturbations)
        print(f"wrote {args.out}: {len(document['trials'])} trials in {document['wall_time_s']:.0f} s")
        for trial in document["trials"]:
            under = f", outcomes under perturbation {trial['spread']['outcome']}" if "spread" in trial else ""
            print(f"  {trial['name']}: {trial['golden']['outcome']}{under}")
        return 0
    if args.command == "check":
        figures = check(args.golden, args.workers)
        print(json.dumps(figures, indent=1))
        return 0 if figures["holds"] else 1
    print(table(load(args.before), load(args.after)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
