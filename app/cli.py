"""The `twinscope` command line."""

from __future__ import annotations

import argparse
import importlib
import inspect
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NoReturn

from twinscope.app import stops
from twinscope.app.station.access import MIN_TOKEN_CHARS
from twinscope.app.trials import TIME_LIMIT_MAX_S
from twinscope.twin.errors import ParameterError, TwinscopeError

if TYPE_CHECKING:
    from twinscope.app.devices.choice import DeviceChoice
    from twinscope.app.trials.trial import TrialSpec

# Benchmark name -> module with `run() -> dict` (figures) and a module docstring (what it measures).
BENCHMARKS = {
    "rdt": "twinscope.app.bench.rdt",
    "odt": "twinscope.app.bench.odt",
    "fixtures": "twinscope.app.bench.fixtures",
    "scope": "twinscope.app.bench.scope",
    "trial": "twinscope.app.bench.trial",
    "trials": "twinscope.app.bench.trials",
    "golden": "twinscope.app.bench.golden",
    "realtime": "twinscope.app.bench.realtime",
    "workspace": "twinscope.app.bench.workspace",
    "device": "twinscope.app.bench.device",
    "soak": "twinscope.app.bench.soak",
    "sweep": "twinscope.app.bench.sweep",
}

# Commands that end on SIGINT / SIGTERM within 2 s with one line, the running trial stored as aborted,
# exit code 130 / 143 (twinscope.app.stops).
STOPPABLE = frozenset({"trial", "study", "sweep", "serve", "replay", "device-sim"})


def _scene_options(parser: argparse.ArgumentParser) -> None:
    """--scene and --sct: a shipped name or a path, as everywhere a scene or an SCT set is used."""
    parser.add_argument("--scene", default="dlr", help="a shipped scene's name (dlr, peg_transfer) or a scene file's path (default dlr)")
    parser.add_argument("--sct", default=None, help="an SCT set's name or folder (default: the one the scene names in [scene] sct)")


def _number(option: str, kind: type[int] | type[float], low: float, high: float, *, unit: str = "", low_open: bool = False) -> Any:
    """An argparse type: `kind` from the text, within [low, high] ((low, high] with `low_open`), else a
    ParameterError naming the option, the value and the range (one line, exit 2: :func:`main`)."""
    low_shown, high_shown = (f"{int(low)}", f"{int(high)}") if kind is int else (f"{low:g}", f"{high:g}")
    shown = f"{'(' if low_open else '['}{low_shown}, {high_shown}]" + (f" {unit}" if unit else "")
    what = "an integer" if kind is int else "a number"

    def parse(text: str) -> int | float:
        try:
            value = kind(text)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and low <= value <= high) or (low_open and value == low):
            raise ParameterError(f"must be {what} in {shown}, got {text!r}", field=option)
        return value

    parse.__name__ = kind.__name__
    return parse


SEED_MAX = 2**32 - 1  # seeds are 32-bit, as a study's trial seeds (trial_seed)
WORKERS_MAX = 256


def _time_limit(parser: argparse.ArgumentParser, default_help: str) -> None:
    check = _number("--time-limit", float, 0.0, TIME_LIMIT_MAX_S, unit="s", low_open=True)
    parser.add_argument("--time-limit", type=check, default=None, help=f"[s], at most {TIME_LIMIT_MAX_S:g} ({default_help})")


def _cluster_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers", type=_number("--workers", int, 1, WORKERS_MAX), default=None,
        help="worker processes of the embedded local cluster (default: the number of cores)",
    )  # fmt: skip
    parser.add_argument(
        "--scheduler", default=None, metavar="tcp://HOST:PORT", help="run on the Dask cluster of this scheduler (README: clusters)"
    )


def _seed_range(text: str) -> range:
    first, _, last = text.partition("-")
    try:
        seeds = range(int(first), int(last or first) + 1)
    except ValueError:
        seeds = range(0)
    if not seeds or seeds.start < 0 or seeds.stop - 1 > SEED_MAX:
        raise ParameterError(f"must be FIRST-LAST with 0 <= FIRST <= LAST <= {SEED_MAX}, e.g. 0-19, got {text!r}", field="--seeds")
    return seeds


def _bench(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHMARKS[args.name])
    options = {
        "seeds": args.seeds,
        "workers": args.workers,
        "logs": args.logs,
        "scene": args.scene,
        "sct": args.sct,
        "minutes": args.minutes,
    }
    accepted = inspect.signature(module.run).parameters
    for name, value in options.items():
        if value is not None and name not in accepted:
            raise TwinscopeError(f"bench {args.name} takes no --{name}; it takes: {', '.join('--' + n for n in accepted) or 'no options'}")
    figures: dict[str, Any] = module.run(**{name: value for name, value in options.items() if value is not None})
    if args.json:
        print(json.dumps(figures))
    else:
        print((module.__doc__ or args.name).strip().splitlines()[0])
        width = max(len(k) for k in figures)
        for key, value in figures.items():
            shown = f"{value:.4g}" if isinstance(value, float) else json.dumps(value)
            print(f"  {key:<{width}}  {shown}")
    return 0


def _trial_spec(args: argparse.Namespace, operator: Literal["scripted", "person"]) -> TrialSpec:
    """The trial spec of ``trial``'s options (a person: --trainee is the name)."""
    from twinscope.app.trials.trial import TrialSpec

    return TrialSpec(
        benchmark=args.benchmark,
        assist=args.assist == "on",
        trainee=args.trainee,
        seed=args.seed,
        operator=operator,
        scene=args.scene,
        sct=args.sct,
        time_limit_s=args.time_limit,
    )


def _stopped_trial(summary: dict[str, Any]) -> int | None:
    """After a stop signal: the one line saying how the trial was stored, and the exit code (None: no signal came)."""
    stop = stops.received()
    if stop is None:
        return None
    print(
        f"twinscope trial: stopped ({stop.name}); trial {summary['trial_id']} stored as {summary['outcome']} "
        f"at {summary['duration_s']:.1f} s",
        file=sys.stderr,
    )
    return stop.exit_code


def _say_if_compiling(command: str) -> None:
    """One line on stderr when the simulation's kernels are not in numba's cache (the first run waits for them)."""
    from twinscope.app.station.firstrun import compile_notice, kernels_cached

    notice = compile_notice(command, kernels_cached())
    if notice is not None:
        print(notice, file=sys.stderr, flush=True)


def _trial(args: argparse.Namespace) -> int:
    from twinscope.app.trials.store import TrialStore
    from twinscope.app.trials.trial import run_and_store

    if args.device != "scripted":
        return _live_trial(args)
    spec = _trial_spec(args, "scripted")
    _say_if_compiling("trial")
    with TrialStore.open(Path(args.store)) as store:
        summary = run_and_store(store, store.create_session("twinscope trial", "simulated"), None, spec, stop=stops.reason)
    stopped = _stopped_trial(summary)
    if stopped is not None:
        return stopped
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"trial {summary['trial_id']}: {summary['outcome']} after {summary['duration_s']:.1f} s "
            f"({summary['wall_time_s']:.1f} s wall), failures {summary['failures']}, workload {summary['workload']} (synthetic)"
        )
    return 0


def _device_choice(args: argparse.Namespace, token: str | None = None) -> DeviceChoice:
    """The ``--device``, ``--device-listen`` and ``--device-serial`` options as a device choice."""
    from twinscope.app.devices.choice import DeviceChoice
    from twinscope.app.devices.network import parse_address

    host, port = parse_address(args.device_listen)
    return DeviceChoice(backend=args.device, host=host, port=port, token=token, serial=args.device_serial)


def _device_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--device-listen", default="127.0.0.1:47110", help="network device: UDP HOST:PORT to listen on (default 127.0.0.1:47110)"
    )
    parser.add_argument(
        "--device-serial",
        type=_number("--device-serial", int, 0, 2**31 - 1),
        default=None,
        help="sigma7: the Force Dimension device's serial number (default: the first)",
    )


def _live_trial(args: argparse.Namespace) -> int:
    """``trial --device network|sigma7``: one trial in real time with a device a hand holds."""
    from twinscope.app.trials.live import TrialStopped, run_live_trial
    from twinscope.app.trials.pacing import raise_priority
    from twinscope.app.trials.store import TrialStore
    from twinscope.app.trials.trial import warm_up
    from twinscope.twin.device import load_device

    spec = _trial_spec(args, "person")
    choice = _device_choice(args, args.token)
    with TrialStore.open(Path(args.store)) as store:
        device = choice.open(load_device(spec.device), connect_timeout_s=args.connect_timeout, stop=lambda: stops.received() is not None)
        try:
            scheduling = raise_priority(not args.normal_priority)
            print(f"twinscope trial: {choice.describe(device)} ({scheduling}); preparing the twins", flush=True)
            _say_if_compiling("trial")
            warm_up()  # no tick of the trial stalls on a kernel compiled or loaded in its first ticks
            print("twinscope trial: ready; the trial starts when the device is there", flush=True)
            session = store.create_session(f"twinscope trial --device {args.device}", "simulated")
            with stops.polled():
                summary = run_live_trial(store, session, spec, device, stop=stops.reason)
        except TrialStopped as exc:
            stop = stops.received()
            print(f"twinscope trial: {exc}", file=sys.stderr, flush=True)
            return stop.exit_code if stop is not None else 1
        finally:
            device.close()
    stopped = _stopped_trial(summary)
    if stopped is not None:
        return stopped
    if args.json:
        print(json.dumps(summary))
    else:
        reason = f" ({summary['abort_reason']})" if summary["outcome"] == "aborted" else ""
        print(
            f"trial {summary['trial_id']}: {summary['outcome']}{reason} after {summary['duration_s']:.1f} s, "
            f"device {summary['device_backend']} ({'synthetic' if summary['synthetic'] else 'a person'}), "
            f"loop period p99 {summary['station']['period_us_p99']:.0f} us"
        )
    return 0


def _device_sim(args: argparse.Namespace) -> int:
    from twinscope.app.devices.device_sim import DeviceSim, DeviceSimSettings, write_report
    from twinscope.app.devices.network import parse_address
    from twinscope.app.trials.pacing import raise_priority

    trajectory = None
    if args.trajectory is not None:
        folder, _, trial = args.trajectory.rpartition(":")
        if not folder or not trial.isdigit():
            raise TwinscopeError(f"--trajectory must be STORE_FOLDER:TRIAL_ID, got {args.trajectory!r}")
        trajectory = (Path(folder), int(trial))
    settings = DeviceSimSettings(
        station=parse_address(args.station),
        token=args.token,
        scene=args.scene,
        sct=args.sct,
        benchmark=args.benchmark,
        trainee=args.trainee,
        seed=args.seed,
        trajectory=trajectory,
        seconds=args.seconds,
        trials=args.trials,
        connect_timeout_s=args.connect_timeout,
        silence_at_s=args.silence_at,
        silence_for_s=args.silence_for,
        estop_at_s=args.estop_at,
    )
    sim = DeviceSim(settings)
    scheduling = raise_priority(not args.normal_priority)
    print(f"twinscope device-sim: sending to UDP {settings.station[0]}:{settings.station[1]} ({scheduling})", flush=True)
    with stops.polled():
        report = sim.run(stop=stops.reason)
    write_report(report, args.report)
    stop = stops.received()
    print(
        f"twinscope device-sim: stopped ({stop.name if stop is not None else report.stopped_by}): {report.sent} datagrams sent, "
        f"{report.replies} replies, round trip p50 {report.rtt_ms_p50:.2f} ms p99 {report.rtt_ms_p99:.2f} ms, {report.trials} trial(s)",
        file=sys.stderr if stop is not None else sys.stdout,
        flush=True,
    )
    return stop.exit_code if stop is not None else 0


def _executor(args: argparse.Namespace) -> Any:
    from twinscope.app.trials.executor import Executor

    return Executor(scheduler=args.scheduler, workers=args.workers)


def _ran(command: str, result: Any, store: str, what: str) -> int:
    """The end of a study or sweep in words; its exit code (1 when a trial failed)."""
    if result.stopped is not None:
        stored = sum(result.outcomes.values()) + len(result.failed)
        print(
            f"twinscope {command}: stopped ({result.stopped.name}); session {result.session_id} in {store}: "
            f"{result.aborted_by_stop} running trials stored as aborted, {stored - result.aborted_by_stop} stored before the stop, "
            f"{result.not_started} left: the same command resumes",
            file=sys.stderr,
        )
        return int(result.stopped.exit_code)
    outcomes = ", ".join(f"{count} {outcome}" for outcome, count in sorted(result.outcomes.items())) or "none run"
    resumed = f", {result.skipped} stored before" if result.skipped else ""
    print(
        f"{command} session {result.session_id} in {store}: {result.trials} trials of {what} ({outcomes}{resumed}) in {result.wall_time_s:.0f} s wall"
    )
    for failure in result.failed:
        print(f"twinscope: trial failed, stored as failed: {failure}", file=sys.stderr)
    print(f"report: twinscope report {store} --session {result.session_id} --out DIR")
    return 1 if result.failed else 0


def _study(args: argparse.Namespace) -> int:
    from twinscope.app.trials.study import StudyError, load_cohort, plan_study, run_study

    if args.protocol == "policies":
        if args.workload != "ows":
            raise StudyError(f"--workload {args.workload} is an option of --protocol paper; the policies protocol's cost reads OWS ratings")
        return _policy_study(args)
    for option in ("trials", "policies", "learned_sct"):
        if getattr(args, option) is not None:
            raise StudyError(f"--{option.replace('_', '-')} is an option of --protocol policies, not of {args.protocol}")
    plan = plan_study(
        args.protocol, subjects=args.subjects, seed=args.seed, time_limit_s=args.time_limit, scene=args.scene, sct=args.sct,
        cohort=load_cohort(args.cohort), workload=args.workload,
    )  # fmt: skip
    with _executor(args) as executor:
        print(f"twinscope study: {len(plan.trials)} trials on {executor.describe()}", file=sys.stderr, flush=True)
        result = run_study(plan, Path(args.store), executor, progress=sys.stderr)
    return _ran("study", result, args.store, f"{len(plan.subjects)} subjects")


def _guidance_evidence(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict

    from twinscope.app.analysis.guidance import guidance_evidence
    from twinscope.app.trials.study import load_cohort

    evidence = guidance_evidence(Path(args.logs))
    if args.json:
        print(json.dumps(asdict(evidence), indent=2))
        return 0
    print(
        f"participants: test {', '.join(evidence.participants['test']) or 'none'}; control {', '.join(evidence.participants['control']) or 'none'}"
    )
    for cell in evidence.cells:
        bound = " (at the model's bound)" if cell.at_bound else ""
        print(
            f"benchmark {cell.benchmark} {cell.skill}: trial-5 deviation test / control {cell.ratio:.3f} "
            f"({len(cell.test)} vs {len(cell.control)} participants): guidance_transfer {cell.transfer:+.2f}{bound}"
        )
    shipped = load_cohort().learning.guidance_transfer
    print(
        f"median guidance_transfer {evidence.median_transfer:+.2f}; the shipped cohort model's is {shipped:+.2f} (docs/calibration.md#guidance)"
    )
    return 0


def _policy_study(args: argparse.Namespace) -> int:
    from twinscope.app.trials.policy_study import POLICIES, plan_policy_study, run_policy_study
    from twinscope.app.trials.study import load_cohort

    plan = plan_policy_study(
        subjects=args.subjects,
        seed=args.seed,
        trials=args.trials if args.trials is not None else 6,
        policies=tuple(args.policies.split(",")) if args.policies is not None else POLICIES,
        time_limit_s=args.time_limit,
        scene=args.scene,
        sct=args.sct,
        learned_sct=args.learned_sct if args.learned_sct is not None else "dlr_learned",
        cohort=load_cohort(args.cohort),
    )
    count = len(plan.subjects) * len(plan.policies) * plan.trials
    with _executor(args) as executor:
        print(f"twinscope study: {count} trials in {plan.trials} rounds on {executor.describe()}", file=sys.stderr, flush=True)
        result = run_policy_study(plan, Path(args.store), executor, progress=sys.stderr)
    return _ran("study", result, args.store, f"{len(plan.subjects)} subjects x {len(plan.policies)} policies")


def _sweep(args: argparse.Namespace) -> int:
    from twinscope.app.trials.sweep import load_sweep, run_sweep

    plan = load_sweep(args.spec)
    with _executor(args) as executor:
        print(f"twinscope sweep {plan.name}: {len(plan.jobs)} trials on {executor.describe()}", file=sys.stderr, flush=True)
        result = run_sweep(plan, Path(args.store), executor, progress=sys.stderr)
    return _ran("sweep", result, args.store, f"{len(plan.cells)} cells")


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from twinscope.app.analysis.policy_report import PolicyReportFiles
    from twinscope.app.analysis.report import build_report
    from twinscope.app.analysis.sweep_report import SweepReportFiles

    written = build_report(Path(args.source), Path(args.out), session_id=args.session)
    for problem in written.problems:
        print(f"twinscope: report: {problem}", file=sys.stderr)
    if isinstance(written, SweepReportFiles):
        print(
            f"sweep report written to {written.html} ({len(written.figures)} figures, {written.cell_rows} cell x preset rows, "
            f"{written.trial_rows} trials, {len(written.problems)} trials left out)"
        )
        return 0
    if isinstance(written, PolicyReportFiles):
        print(
            f"policy comparison report written to {written.html} ({len(written.figures)} figures, {len(written.rows)} policies, "
            f"{written.trial_rows} trials, {len(written.problems)} trials left out)"
        )
        return 0
    if written.holdings:
        print(f"session {args.session}: no study trials, so no figures or statistics; it holds:")
        for line in written.holdings:
            print(f"  {line}")
        print(f"report written to {written.html} (motion and failures per trial; {len(written.problems)} problems named)")
        return 0
    print(
        f"report written to {written.html} ({len(written.figures)} figures, {written.trial_rows} trial x skill rows, "
        f"{len(written.problems)} problems named)"
    )
    return 0


def _serve(args: argparse.Namespace) -> int:
    from twinscope.app.station.page import serve

    device = _device_choice(args) if args.device != "gizmo" else None
    return serve(
        args.host,
        args.port,
        Path(args.store),
        realtime=not args.normal_priority,
        scene=args.scene,
        sct=args.sct,
        device=device,
        token=args.token,
    )


def _replay(args: argparse.Namespace) -> int:
    from twinscope.app.analysis.replay import run_command

    return run_command(args)


def _estimate_scene(args: argparse.Namespace) -> int:
    from twinscope.app.analysis.scene_estimate import run_command

    return run_command(args)


def _add_replay_commands(commands: Any) -> None:
    """`replay` and `estimate-scene`: the recorded human trials through the twin (issue 9)."""
    replay = commands.add_parser("replay", help="replay recorded human trials through the twin and SCOPE and compare with the log")
    replay.add_argument("log", metavar="LOG", help="a logged trial folder (with --all: a folder holding trial folders)")
    replay.add_argument("--all", action="store_true", help="replay every trial folder under LOG and print a summary table")
    replay.add_argument(
        "--leave-one-participant-out",
        action="store_true",
        help="with --all: each participant's trials with the scene estimated from the other participants' logs only",
    )
    replay.add_argument("--scene", default="dlr")
    replay.add_argument("--store", default="twinscope-data", help="trial store folder (default ./twinscope-data)")
    replay.add_argument("--no-store", action="store_true", help="compare only, store nothing")
    replay.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    replay.set_defaults(handler=_replay)

    estimate = commands.add_parser("estimate-scene", help="estimate the benchmark scene (ring, pin, pad, path, start) from recorded trials")
    estimate.add_argument("log_root", metavar="LOG_ROOT", help="a folder of logged trials (dlr-dataset layout)")
    estimate.add_argument("--out", help="write the scene TOML to this file (default: print it)")
    estimate.add_argument("--template", default="dlr", help="scene giving what the logs cannot (default dlr)")
    estimate.add_argument("--participants", help="only these participants' trials, comma-separated (e.g. VP3,VP9; default all)")
    estimate.add_argument("--keep-tcp-yaw", action="store_true", help="keep the template's [logs] tcp_yaw instead of fitting it")
    estimate.add_argument("--json", action="store_true", help="print the estimate as one JSON object")
    estimate.set_defaults(handler=_estimate_scene)


def _learn_path(args: argparse.Namespace) -> int:
    from twinscope.app.analysis.learn_path import run_command

    return run_command(args)


def _add_learn_path_command(commands: Any) -> None:
    """`learn-path`: a path fixture learned from demonstrations (issue 23)."""
    from twinscope.fixtures.kernel import MAX_WAYPOINTS
    from twinscope.fixtures.params import SIGMA7

    k_ceiling = SIGMA7.bound("max_linear_stiffness").value
    learn = commands.add_parser("learn-path", help="learn a path fixture (mean path, stiffness per waypoint) from demonstrations")
    learn.add_argument(
        "sources",
        nargs="+",
        metavar="SOURCE",
        help="a trial store folder or a folder of the DLR logs' layout (whole, a participant's or a trial's)",
    )
    learn.add_argument("--out", required=True, help="the learned path file to write (TOML; assets/paths/NAME.toml ships it as NAME)")
    learn.add_argument("--scene", default="dlr", help="the scene whose frame and path the demonstrations are in (default dlr)")
    learn.add_argument("--session", type=_number("--session", int, 1, 2**62), default=None, help="from a store: only this session's trials")
    learn.add_argument("--trainee", default=None, help="from a store: only this trainee's trials (a preset or a person's name)")
    learn.add_argument("--k-max", type=_number("--k-max", float, 0.0, k_ceiling, unit="N/m", low_open=True), default=None,
                       help="stiffness where the demonstrations agree [N/m] (default: the scene's shipped path fixture's)")  # fmt: skip
    learn.add_argument("--k-min", type=_number("--k-min", float, 0.0, k_ceiling, unit="N/m"), default=300.0,
                       help="the softest stiffness, where they differ most [N/m] (default 300: a tenth of the shipped 3000)")  # fmt: skip
    learn.add_argument("--spread-floor", type=_number("--spread-floor", float, 0.0, 0.1, unit="m", low_open=True), default=0.002,
                       help="spreads at or below it get k-max [m] (default 0.002, the path fixture's dead zone)")  # fmt: skip
    learn.add_argument("--waypoints", type=_number("--waypoints", int, 2, MAX_WAYPOINTS), default=48,
                       help=f"waypoints of the learned path, at most {MAX_WAYPOINTS} (default 48)")  # fmt: skip
    learn.add_argument("--seed", type=_number("--seed", int, 0, 2**32 - 1), default=0, help="seed of the GMM's initialisation (default 0)")
    learn.add_argument("--json", action="store_true", help="print the result as one JSON object")
    learn.set_defaults(handler=_learn_path)


def _demo(args: argparse.Namespace) -> int:
    from twinscope.app.demo import run_demo

    return run_demo(seconds=args.seconds)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="twinscope", description=__doc__)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = commands.add_parser("demo", help="headless demo: drive the robot twin along a path and print what it reports")
    demo.add_argument("--seconds", type=_number("--seconds", float, 0.0, 3600.0, unit="s", low_open=True), default=5.0,
                      help="simulated time [s], at most 3600 (default 5)")  # fmt: skip
    demo.set_defaults(handler=_demo)

    trial = commands.add_parser("trial", help="run one scripted benchmark trial headless and store it")
    trial.add_argument("--benchmark", type=int, required=True, help="a benchmark (task) of the SCT set: dlr has 1 and 2")
    trial.add_argument("--assist", choices=("on", "off"), required=True)
    trial.add_argument("--trainee", required=True, help="trainee preset (novice, intermediate, expert)")
    trial.add_argument("--seed", type=_number("--seed", int, 0, SEED_MAX), required=True, help=f"0 to {SEED_MAX}")
    _scene_options(trial)
    trial.add_argument("--store", default="twinscope-data", help="trial store folder (default ./twinscope-data)")
    _time_limit(trial, "default 180 per ring the task moves")
    trial.add_argument("--json", action="store_true", help="print the result as one JSON object")
    trial.add_argument(
        "--device",
        choices=("scripted", "network", "sigma7"),
        default="scripted",
        help="who holds the handle: the scripted trainee on the virtual device (default), or in real time a network device "
        "or a Force Dimension device (then --trainee is the person's name)",
    )
    _device_options(trial)
    trial.add_argument("--token", default=None, help="network device: a token every datagram must carry")
    trial.add_argument(
        "--connect-timeout",
        type=_number("--connect-timeout", float, 0.0, 3600.0, unit="s", low_open=True),
        default=30.0,
        help="network device: wait this long for it [s] (default 30)",
    )
    trial.add_argument("--normal-priority", action="store_true", help="network, sigma7: no real-time scheduling for the loop")
    trial.set_defaults(handler=_trial)

    seconds = _number("--seconds", float, 0.0, 86400.0, unit="s", low_open=True)
    into = _number("a time into the trial", float, 0.0, 3600.0, unit="s")
    sim = commands.add_parser("device-sim", help="a reference network haptic device: a scripted trainee or a recorded handle, over UDP")
    sim.add_argument("--station", default="127.0.0.1:47110", help="the station's UDP HOST:PORT (default 127.0.0.1:47110)")
    sim.add_argument("--token", default=None, help="the station's access token, if it requires one")
    _scene_options(sim)
    sim.add_argument("--benchmark", type=int, default=2, help="the task the station runs (default 2)")
    sim.add_argument("--trainee", default="intermediate", help="the scripted trainee's preset (default intermediate)")
    sim.add_argument("--seed", type=_number("--seed", int, 0, SEED_MAX), default=0, help=f"the trainee's seed, 0 to {SEED_MAX} (default 0)")
    sim.add_argument("--trajectory", default=None, help="STORE_FOLDER:TRIAL_ID: follow that stored trial's handle instead of a trainee")
    sim.add_argument("--seconds", type=seconds, default=None, help="stop after this long [s] (default: when the station goes silent)")
    sim.add_argument("--trials", type=_number("--trials", int, 1, 10**6), default=None, help="stop after this many trials have ended")
    sim.add_argument(
        "--connect-timeout",
        type=_number("--connect-timeout", float, 0.0, 3600.0, unit="s", low_open=True),
        default=60.0,
        help="give up without a reply after this long [s] (default 60)",
    )
    sim.add_argument("--silence-at", type=into, default=None, help="fault: stop sending this long into each trial [s]")
    sim.add_argument(
        "--silence-for", type=_number("--silence-for", float, 0.0, 60.0, unit="s", low_open=True), default=0.05,
        help="fault: for this long [s] (default 0.05)",
    )  # fmt: skip
    sim.add_argument("--estop-at", type=into, default=None, help="fault: press the e-stop button this long into each trial [s]")
    sim.add_argument("--report", type=Path, default=None, help="write what it measured as JSON to this file")
    sim.add_argument("--normal-priority", action="store_true", help="no real-time scheduling for the device's loop")
    sim.set_defaults(handler=_device_sim)

    study = commands.add_parser("study", help="run a study protocol with synthetic subjects in parallel and store every trial")
    study.add_argument(
        "--protocol", required=True, help="study protocol (paper: paper 001's pilot study; policies: assistance policies compared)"
    )
    study.add_argument(
        "--trials", type=_number("--trials", int, 3, 100), default=None, help="policies: trials per subject and policy (default 6)"
    )
    study.add_argument(
        "--policies", default=None, help="policies: a comma-separated list of none, fixed, fading, bo, learned (default all)"
    )
    study.add_argument("--learned-sct", default=None, help="policies: the SCT set of the learned policy (default dlr_learned)")
    study.add_argument("--cohort", default="dlr", help="the cohort model: a shipped one's name (dlr) or a file's path (default dlr)")
    study.add_argument(
        "--workload",
        choices=("ows", "nasa-tlx"),
        default="ows",
        help="paper: the scale of the trials' modelled (synthetic) workload ratings, OWS 0-20 or NASA-TLX (default ows, the paper's)",
    )
    study.add_argument(
        "--subjects", type=_number("--subjects", int, 2, 1000), default=6, help="synthetic subjects, an even number, 2 to 1000 (default 6)"
    )
    study.add_argument("--seed", type=_number("--seed", int, 0, SEED_MAX), default=0, help=f"study seed, 0 to {SEED_MAX} (default 0)")
    study.add_argument("--store", default="twinscope-data", help="trial store folder (default ./twinscope-data)")
    _cluster_options(study)
    _time_limit(study, "per trial; default 180 per ring the task moves")
    _scene_options(study)
    study.set_defaults(handler=_study)

    guidance = commands.add_parser(
        "guidance-evidence", help="what logs in the DLR layout say about the cohort model's guidance hypothesis (trial 5, test vs control)"
    )
    guidance.add_argument("logs", help="a folder of the original study's logs (the DLR layout)")
    guidance.add_argument("--json", action="store_true", help="print the cells as JSON")
    guidance.set_defaults(handler=_guidance_evidence)

    sweep = commands.add_parser(
        "sweep", help="run a parameter sweep (a TOML spec: fixture parameters x trainees x seeds) and store every trial"
    )
    sweep.add_argument(
        "spec", type=Path, metavar="SPEC.toml", help="the sweep spec (docs/guide.md#sweeps, examples/path_stiffness_sweep.toml)"
    )
    sweep.add_argument("--store", default="twinscope-data", help="trial store folder (default ./twinscope-data)")
    _cluster_options(sweep)
    sweep.set_defaults(handler=_sweep)

    report = commands.add_parser(
        "report", help="figures, CSV tables and t-tests of a study (trial store or human logs), or a sweep's metrics with intervals"
    )
    report.add_argument("source", help="a trial store folder, or a folder of the original study's logs")
    report.add_argument(
        "--out",
        required=True,
        help="output folder (report.html, figures, trials.csv, ttests.csv; a sweep's sweep_cells.csv, sweep_trials.csv)",
    )
    report.add_argument(
        "--session",
        type=_number("--session", int, 1, 2**63 - 1),
        default=None,
        help="store session to report, a study or a sweep (default: the latest session holding a study's or a sweep's trials)",
    )
    report.set_defaults(handler=_report)

    serve = commands.add_parser(
        "serve",
        help="the browser training station: run trials in real time, drive, watch, rate, replay",
        description="The browser training station. On 127.0.0.1 (the default) it needs no token; on any other --host "
        "every page and websocket request must carry the access token, which is printed in the address to open "
        "(http://HOST:PORT/?token=...). While a trial runs, the red E-STOP button at the top of the panel, or the Escape "
        "key, in any tab stops it at once (stored as aborted, reason 'e-stop (...)').",
    )
    serve.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1, this machine only; any other address requires the access token)",
    )
    serve.add_argument(
        "--token",
        default=None,
        help=f"the access token to require (at least {MIN_TOKEN_CHARS} letters, digits, - _ . ~; "
        "default: a new random one on any host but 127.0.0.1, localhost, ::1)",
    )
    serve.add_argument("--port", type=int, default=8080, help="port (default 8080; 0: any free port)")
    serve.add_argument("--store", default="twinscope-data", help="trial store folder (default ./twinscope-data)")
    serve.add_argument(
        "--normal-priority",
        action="store_true",
        help="run the simulation at normal scheduling priority (default: real-time SCHED_FIFO where permitted)",
    )
    _scene_options(serve)
    serve.add_argument(
        "--device",
        choices=("gizmo", "network", "sigma7"),
        default="gizmo",
        help="what a person's trials are driven by: the page's gizmo (default), a network haptic device, a Force Dimension device",
    )
    _device_options(serve)
    serve.set_defaults(handler=_serve)

    bench = commands.add_parser("bench", help="run a benchmark and print its figures")
    bench.add_argument("name", choices=sorted(BENCHMARKS), help="what to benchmark")
    bench.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    bench.add_argument("--seeds", type=_seed_range, default=None, help="trials: seeds FIRST-LAST (default 0-19)")
    bench.add_argument(
        "--workers",
        type=_number("--workers", int, 1, WORKERS_MAX),
        default=None,
        help="trials, workspace: worker processes (default: the number of cores)",
    )
    bench.add_argument("--logs", type=Path, default=None, help="trials, workspace: the human logs, for the TCP volume people used")
    bench.add_argument("--scene", default=None, help="rdt, trial, trials: a shipped scene's name or a scene file's path (default dlr)")
    bench.add_argument("--sct", default=None, help="trial, trials: an SCT set's name or folder (default: the scene's)")
    bench.add_argument(
        "--minutes", type=_number("--minutes", float, 0.0, 1440.0, unit="min", low_open=True), default=None,
        help="soak: how long to run [min] (default 1)",
    )  # fmt: skip
    bench.set_defaults(handler=_bench)
    _add_replay_commands(commands)
    _add_learn_path_command(commands)
    return parser


def _check_scene(args: argparse.Namespace) -> None:
    """Load the scene and SCT set a command names (``--scene``, ``--template``, ``--sct``, else the scene's), so a bad one
    is one error before anything runs or is imported."""
    from twinscope.scope.sct import load_benchmarks
    from twinscope.twin.scene import load_scene
    from twinscope.twin.workspace import check_task_reach

    for option in ("scene", "template"):
        value = getattr(args, option, None)
        if value is not None:
            scene = load_scene(value)
            load_benchmarks(getattr(args, "sct", None) or scene.info.sct)
            if option == "scene":
                check_task_reach(scene)


def main(argv: Sequence[str] | None = None) -> int:
    """Run a command; its exit code. After a stop signal the process ends here (:func:`_end_stopped`)."""
    try:
        args = build_parser().parse_args(argv)  # an option out of its range raises ParameterError through argparse
    except TwinscopeError as exc:
        print(f"twinscope: error: {exc}", file=sys.stderr)
        return 2
    handler: Callable[[argparse.Namespace], int] = args.handler
    if args.command in STOPPABLE:
        stops.install()
    try:
        _check_scene(args)
        code = handler(args)
    except TwinscopeError as exc:
        print(f"twinscope: error: {exc}", file=sys.stderr)
        return 2
    except stops.Stopped as stopped:  # before the command's work began
        print(f"twinscope {args.command}: stopped ({stopped.stop.name}) while starting; no trial stored", file=sys.stderr)
        _end_stopped(stopped.stop.exit_code)
    if stops.received() is not None:
        _end_stopped(code)
    return code


def _end_stopped(code: int) -> NoReturn:
    """End a stopped command now: what it wrote is flushed and its store closed; the interpreter's own teardown of the
    numeric libraries (Pinocchio, numba, PyBullet, viser) takes one to three seconds, more than a stop may."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
