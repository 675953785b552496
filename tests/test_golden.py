"""Golden trials: seeded trials rerun and compared with their stored summaries within measured tolerances.

The stored summaries, spreads and tolerances are in tests/golden/ (README.md there says how they were
derived; `python -m twinscope.app.bench.golden write` regenerates them).
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from twinscope.app.bench import golden
from twinscope.app.trials.trial import TrialLoop, TrialSpec

GOLDEN_FOLDER = Path(__file__).parent / "golden"
STORED = json.loads((GOLDEN_FOLDER / "golden_trials.json").read_text())
RAW = json.loads((GOLDEN_FOLDER / "perturbed_runs.json").read_text())


@pytest.mark.parametrize("trial", STORED["trials"], ids=[trial["name"] for trial in STORED["trials"]])
def test_a_golden_trial_reruns_within_its_tolerances(trial: dict[str, Any]) -> None:
    rerun = golden.run_trial((trial["spec"], {}))
    assert golden.violations(trial["golden"], rerun["fields"], STORED["tolerances"]) == []


def _allowed_by_hand(tolerance: dict[str, Any], value: float) -> float:
    return {"exact": 0.0, "count": tolerance.get("abs", 0), "value": tolerance.get("abs", 0.0) + tolerance.get("rel", 0.0) * abs(value)}[
        tolerance["kind"]
    ]


def test_a_field_just_beyond_its_tolerance_is_the_one_violation_and_just_within_is_none() -> None:
    trial = STORED["trials"][0]
    tolerances = STORED["tolerances"]
    assert golden.violations(trial["golden"], trial["golden"], tolerances) == []
    for name, value in trial["golden"].items():
        moved = copy.deepcopy(trial["golden"])
        if name == "outcome":
            moved[name] = "timeout" if value != "timeout" else "placed"
            assert [line.split(":")[0] for line in golden.violations(trial["golden"], moved, tolerances)] == [name]
            continue
        limit = _allowed_by_hand(tolerances[name], value)
        if golden.field_kind(name) == "count":
            moved[name] = value + limit + 1
            assert [line.split(":")[0] for line in golden.violations(trial["golden"], moved, tolerances)] == [name]
            moved[name] = value + limit
        else:
            moved[name] = value - 1.01 * limit - (1e-9 if limit == 0.0 else 0.0)
            assert [line.split(":")[0] for line in golden.violations(trial["golden"], moved, tolerances)] == [name]
            moved[name] = value + 0.99 * limit
        assert golden.violations(trial["golden"], moved, tolerances) == [], name
    assert golden.violations(trial["golden"], {"outcome": trial["golden"]["outcome"]}, tolerances)  # fields missing


def test_every_tolerance_covers_its_measured_spreads_with_the_margin() -> None:
    """The spreads recomputed from the raw perturbed runs; each tolerance at least MARGIN times every one."""
    margin = STORED["margin"]
    assert margin >= 2.0
    trials = STORED["trials"] + STORED["evidence_trials"]
    assert len(RAW["runs"]) == len(trials) >= 10 and all(len(runs) == len(RAW["perturbations"]) >= 8 for runs in RAW["runs"].values())
    for trial in trials:
        runs = [dict(zip(RAW["fields"], values, strict=True)) for values in RAW["runs"][trial["name"]]]
        for name, value in trial["golden"].items():
            if name == "outcome":
                continue
            spread = max(abs(run[name] - value) for run in runs)
            limit = _allowed_by_hand(STORED["tolerances"][name], value)
            assert limit >= margin * spread * (1 - 1e-12), (trial["name"], name, spread, limit)


def test_every_perturbed_run_keeps_its_trials_outcome_and_counts() -> None:
    """The seeds are not chaotic at this size: outcome, failures and clutches as in the unperturbed trial."""
    for trial in STORED["trials"] + STORED["evidence_trials"]:
        counts = [name for name in trial["golden"] if golden.field_kind(name) != "value"]
        for values in RAW["runs"][trial["name"]]:
            run = dict(zip(RAW["fields"], values, strict=True))
            assert {name: run[name] for name in counts} == {name: trial["golden"][name] for name in counts}, trial["name"]


def test_the_golden_trials_cover_both_benchmarks_assistance_and_presets() -> None:
    specs = [trial["spec"] for trial in STORED["trials"]]
    assert {s["benchmark"] for s in specs} == {1, 2}
    assert {s["assist"] for s in specs} == {True, False}
    assert {s["trainee"] for s in specs} == {"novice", "intermediate"}
    assert specs == [golden.spec_of(*trial) for trial in golden.TRIALS]  # the file is the code's list


def test_the_perturbations_move_the_ring_and_the_start_tcp_and_are_undone() -> None:
    spec = TrialSpec(benchmark=1, assist=True, trainee="intermediate", seed=0)
    plain = TrialLoop(spec)
    with golden.perturbed({"ring_shift_m": (1e-3, -2e-3, 0.0), "tcp_shift_m": (0.0, 1e-3, -1e-3)}):
        shifted = TrialLoop(spec)
    np.testing.assert_allclose(shifted.ring_starts["ring"][:3, 3] - plain.ring_starts["ring"][:3, 3], [1e-3, -2e-3, 0.0], atol=1e-15)
    tcp_moved = shifted.twin.state.T_world_tcp[:3, 3] - plain.twin.state.T_world_tcp[:3, 3]
    np.testing.assert_allclose(tcp_moved, [0.0, 1e-3, -1e-3], atol=1e-6)  # the reset's IK tolerance
    again = TrialLoop(spec)
    np.testing.assert_array_equal(again.ring_starts["ring"], plain.ring_starts["ring"])
    np.testing.assert_array_equal(again.twin.state.T_world_tcp, plain.twin.state.T_world_tcp)


def test_command_noise_moves_every_ticks_command_within_its_amplitude_and_is_undone() -> None:
    from twinscope.twin.digital_twin import DigitalTwin

    def recorder(inner: Any, into: list[np.ndarray]) -> Any:
        def step(twin: Any, T_world_tcp_command: np.ndarray, *args: Any) -> Any:
            into.append(np.array(T_world_tcp_command))
            return inner(twin, T_world_tcp_command, *args)

        return step

    asked: list[np.ndarray] = []  # the command before the noise
    stepped: list[np.ndarray] = []  # the command the twin steps to
    step = DigitalTwin.step
    DigitalTwin.step = recording = recorder(step, stepped)  # type: ignore[method-assign]
    try:
        with golden.perturbed({"command_noise_m": 1e-6, "noise_seed": 5}):
            DigitalTwin.step = recorder(DigitalTwin.step, asked)  # type: ignore[method-assign]
            loop = TrialLoop(TrialSpec(benchmark=1, assist=True, trainee="intermediate", seed=0))
            for _ in range(20):
                loop.tick()
        assert DigitalTwin.step is recording
    finally:
        DigitalTwin.step = step  # type: ignore[method-assign]
    offsets = np.array(stepped) - np.array(asked)
    assert offsets.shape == (20, 4, 4)
    np.testing.assert_array_equal(offsets[:, :, :3], 0.0)  # the orientation is left alone
    np.testing.assert_array_equal(offsets[:, 3, 3], 0.0)
    position = offsets[:, :3, 3]
    assert np.all(np.abs(position) <= 1e-6) and np.all(position != 0.0)
    assert len({tuple(row) for row in position}) == 20  # a new draw every tick


def test_the_before_after_table_marks_a_field_outside_its_tolerance() -> None:
    after = copy.deepcopy(STORED)
    trial = after["trials"][0]
    name = "skills.pick.force_sum"
    limit = _allowed_by_hand(STORED["tolerances"][name], trial["golden"][name])
    trial["golden"][name] += 2.0 * limit + 1e-9
    lines = golden.table(STORED, after).splitlines()
    row = next(line for line in lines if line.split()[0] == name)
    assert row.endswith("NO") and math.isclose(float(row.split()[3]), 2.0 * limit + 1e-9, rel_tol=1e-2)
    assert sum(line.endswith("NO") for line in lines) == 1
