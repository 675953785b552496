"""Fixture overrides: a trial sets a fixture's numbers other than its SCT file does (issue 22's sweeps)."""

from __future__ import annotations

import math
import pickle
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trial import TrialLoop, TrialSpec, TrialSpecError, run_and_store
from twinscope.scope.parametrize import FixtureFactory
from twinscope.scope.sct import (
    check_fixture_overrides,
    fixture_parameters,
    load_benchmark,
    load_benchmarks,
    sct_folder,
    with_fixture_overrides,
)
from twinscope.twin import assets
from twinscope.twin.errors import ParameterError, UnknownNameError
from twinscope.twin.scene import load_scene

STIFFNESS = "follow_path.path_guide.stiffness"
DAMPING = "follow_path.path_guide.damping"
SPLINE_STATE = "transition_with_spline"  # follow_path's state with the path fixture on (follow_path.toml)


def _file(name: str, kind: str = "sct") -> dict:
    """A shipped file read as plain TOML: the expectations come from the files, not from the code under test."""
    if kind == "sct":
        return tomllib.loads((sct_folder("dlr") / f"{name}.toml").read_text())
    return tomllib.loads(assets.locate(kind, name).read_text())


def _spec(**overrides: float) -> TrialSpec:
    return TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, fixture_overrides=overrides)


# ------------------------------------------------------------------ bad input: one message each
@pytest.mark.parametrize(
    ("key", "value", "error", "message"),
    [
        ("follow_path.stiffness", 0.0, ParameterError, r"key 'follow_path.stiffness' is not '<sct>.<fixture>.<parameter>'"),
        ("follow_path.path_guide.stiffness.x", 0.0, ParameterError, r"is not '<sct>.<fixture>.<parameter>'"),
        ("follow_path..stiffness", 0.0, ParameterError, r"is not '<sct>.<fixture>.<parameter>'"),
        # carry is an SCT of the set, but not of benchmark 2's sequence
        (
            "carry.pad_guard.stiffness",
            0.0,
            UnknownNameError,
            r"unknown SCT 'carry'; valid SCTs are: pick, follow_path, place \(the sequence of benchmark 2",
        ),
        (
            "folow_path.path_guide.stiffness",
            0.0,
            UnknownNameError,
            r"valid SCTs are: pick, follow_path, place .*did you mean 'follow_path'\?",
        ),
        (
            "follow_path.ring_attractor.stiffness",
            0.0,
            UnknownNameError,
            r"unknown fixture 'ring_attractor'; valid fixtures are: pad_guard, path_guide \(of SCT follow_path",
        ),
        (
            "follow_path.path_guide.rd_af",  # an attractive fixture's; a path fixture has no rotational dead zone
            0.0,
            UnknownNameError,
            r"unknown parameter 'rd_af'; valid parameters are: td_af, stiffness, damping, axial_scale \(of path fixture path_guide in SCT follow_path",
        ),
        ("follow_path.path_guide.stifness", 0.0, UnknownNameError, r"did you mean 'stiffness'\?"),
        (
            "follow_path.pad_guard.s_f_scales",  # a table, not a number
            0.0,
            UnknownNameError,
            r"valid parameters are: margin, pd_rf, stiffness, damping \(of repulsive fixture pad_guard",
        ),
        (
            STIFFNESS,
            4000.5,
            ParameterError,
            r"'follow_path.path_guide.stiffness' must be a finite number in \[0.0, 4000.0\] N/m, got 4000.5",
        ),
        (STIFFNESS, -1.0, ParameterError, r"in \[0.0, 4000.0\] N/m, got -1.0 \(4000.0 N/m is the limit of the device in sigma7.toml"),
        (STIFFNESS, math.nan, ParameterError, r"must be a finite number in \[0.0, 4000.0\] N/m, got nan"),
        (STIFFNESS, math.inf, ParameterError, r"must be a finite number in \[0.0, 4000.0\] N/m, got inf"),
        (STIFFNESS, True, ParameterError, r"must be a finite number .* got True"),
        (STIFFNESS, "3000", ParameterError, r"must be a finite number .* got '3000'"),
        ("follow_path.path_guide.axial_scale", 1.5, ParameterError, r"must be a finite number in \[0.0, 1.0\], got 1.5"),
        (
            "follow_path.pad_guard.pd_rf",
            0.0,
            ParameterError,
            r"'follow_path.pad_guard.pd_rf' must be a finite number in \(0.0, 0.02\] m, got 0.0",
        ),
        # in its declared range, but deeper than half the dlr pad's 20 mm thickness: the scene refuses it, at the spec
        (
            "follow_path.pad_guard.pd_rf",
            0.015,
            TrialSpecError,
            r"follow_path.toml: \[fixtures.pad_guard.pd_rf\] must be at most half the smallest edge",
        ),
    ],
)
def test_a_bad_override_is_refused_when_the_spec_is_made_with_one_message(
    key: str, value: object, error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message) as caught:
        _spec(**{key: value})  # type: ignore[arg-type]
    assert str(caught.value).count("\n") == 0
    if error is not TrialSpecError:
        assert key in str(caught.value)


def test_the_range_in_the_message_is_the_device_s_limit_in_its_file() -> None:
    limit = _file("sigma7", "device")["rendering"]["max_linear_stiffness"]
    _spec(**{STIFFNESS: limit})  # the limit itself is in range
    with pytest.raises(ParameterError, match=re.escape(f"[0.0, {limit!r}] N/m")):
        _spec(**{STIFFNESS: limit * 1.001})


# ------------------------------------------------------------------ the spec keeps them plainly
def test_the_spec_keeps_a_sorted_dict_of_float_and_round_trips_through_pickle() -> None:
    spec = TrialSpec(
        benchmark=2, assist=False, trainee="novice", seed=4, fixture_overrides={STIFFNESS: 0, "follow_path.pad_guard.margin": 0.001}
    )
    assert list(spec.fixture_overrides) == ["follow_path.pad_guard.margin", STIFFNESS]
    assert type(spec.fixture_overrides) is dict and all(type(v) is float for v in spec.fixture_overrides.values())
    again = pickle.loads(pickle.dumps(spec))
    assert again == spec and again.fixture_overrides == {STIFFNESS: 0.0, "follow_path.pad_guard.margin": 0.001}
    reordered = TrialSpec(
        benchmark=2, assist=False, trainee="novice", seed=4, fixture_overrides={"follow_path.pad_guard.margin": 0.001, STIFFNESS: 0.0}
    )
    assert reordered == spec
    assert TrialSpec(benchmark=2, assist=False, trainee="novice", seed=4) != spec
    assert TrialSpec(benchmark=2, assist=False, trainee="novice", seed=4).fixture_overrides == {}


# ------------------------------------------------------------------ listing and applying
def test_fixture_parameters_lists_every_number_of_the_benchmark_s_fixtures_with_the_file_s_value_and_range() -> None:
    listed = fixture_parameters("dlr", 2)
    files = {name: _file(name) for name in ("pick", "follow_path", "place")}
    device = _file("sigma7", "device")["rendering"]
    for sct, data in files.items():
        for fixture, table in data["fixtures"].items():
            for name, value in table.items():
                if isinstance(value, float):  # every number the file sets is listed with it
                    assert listed[f"{sct}.{fixture}.{name}"].value == value
    stiffness = listed[STIFFNESS]
    assert (stiffness.value, stiffness.unit, stiffness.low, stiffness.high) == (3000.0, "N/m", 0.0, device["max_linear_stiffness"])
    damping = listed[DAMPING]
    assert (damping.unit, damping.low, damping.high) == ("N s/m", 0.0, device["max_linear_damping"])
    assert listed["follow_path.pad_guard.pd_rf"].low_open and not stiffness.low_open
    assert {key.split(".")[0] for key in listed} == {"pick", "follow_path", "place"}
    assert "follow_path.path_guide.height" not in listed  # on the scene's curve a path fixture has no height
    for key, parameter in listed.items():  # the listing and the check agree: each at its value is valid, past its high bound not
        assert check_fixture_overrides(load_benchmark(2), {key: parameter.value}) == {key: parameter.value}
        if parameter.high is not None:
            with pytest.raises(ParameterError, match=re.escape(key)):
                check_fixture_overrides(load_benchmark(2), {key: parameter.high + 1.0})


def test_a_number_the_file_leaves_out_is_listed_with_the_value_the_factory_builds(tmp_path: Path) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder("dlr"), folder)
    follow = folder / "follow_path.toml"
    text = follow.read_text()
    assert "damping = 2.0\n" in text
    follow.write_text(text.replace("damping = 2.0\n", ""))  # path_guide's damping: the fixture library's default
    listed = fixture_parameters(folder, 2)
    benchmark = load_benchmark(2, folder)
    assert "damping" not in benchmark.sct("follow_path").fixtures["path_guide"].parameters
    built = FixtureFactory(load_scene("dlr")).path(benchmark.sct("follow_path").fixtures["path_guide"])
    assert listed[DAMPING].value == built.damping
    overridden = with_fixture_overrides(benchmark, {DAMPING: 7.5})
    assert FixtureFactory(load_scene("dlr")).path(overridden.sct("follow_path").fixtures["path_guide"]).damping == 7.5


def test_overrides_make_new_objects_and_do_not_leak_into_a_later_spec_without_them() -> None:
    stiffness = _file("follow_path")["fixtures"]["path_guide"]["stiffness"]
    benchmark = load_benchmark(2)
    overridden = with_fixture_overrides(benchmark, {STIFFNESS: 0.0})
    assert overridden.sct("follow_path").fixtures["path_guide"].parameters["stiffness"] == 0.0
    assert benchmark.sct("follow_path").fixtures["path_guide"].parameters["stiffness"] == stiffness
    assert overridden.sct("pick") is benchmark.sct("pick")  # an SCT without overrides is shared, unchanged
    assert with_fixture_overrides(benchmark, {}) is benchmark

    with_them = TrialLoop(_spec(**{STIFFNESS: 0.0}))
    without = TrialLoop(_spec())
    assert with_them.factory.path(with_them.benchmark.sct("follow_path").fixtures["path_guide"]).stiffness == 0.0
    assert without.factory.path(without.benchmark.sct("follow_path").fixtures["path_guide"]).stiffness == stiffness
    assert load_benchmarks("dlr")[2].sct("follow_path").fixtures["path_guide"].parameters["stiffness"] == stiffness


# ------------------------------------------------------------------ a trial runs them
def test_a_path_fixture_without_stiffness_records_no_path_force_where_the_default_records_some(tmp_path: Path) -> None:
    """Benchmark 2 to 22 s (the ring is carried along the path from about 15 s), seed 0: the computed
    wrench in the state where only the pad guard and the path fixture act, with the TCP above the pad."""
    damping = _file("follow_path")["fixtures"]["path_guide"]["damping"]
    runs = {}
    with TrialStore.open(tmp_path) as store:
        session = store.create_session("overrides", "simulated")
        for name, overrides in {
            "default": {},
            "no_spring": {STIFFNESS: 0.0},
            "nothing": {STIFFNESS: 0.0, DAMPING: 0.0},
        }.items():
            spec = TrialSpec(benchmark=2, assist=True, trainee="intermediate", seed=0, time_limit_s=22.0, fixture_overrides=overrides)
            summary = run_and_store(store, session, None, spec)
            assert summary["fixture_overrides"] == overrides
            stored = store.trial(summary["trial_id"]).summary
            assert stored is not None and stored["fixture_overrides"] == overrides
            series = store.series(summary["trial_id"], ["t", "sct_state", "tcp_pose", "computed_wrench"])
            on = series["sct_state"] == SPLINE_STATE
            assert on.sum() > 250, f"{name}: the trial spent under a second on the path"
            speed = np.linalg.norm(np.diff(series["tcp_pose"][:, :3], axis=0), axis=1) / np.diff(series["t"])
            runs[name] = (np.linalg.norm(series["computed_wrench"][on, :3], axis=1), speed[on[1:]])
    force, _ = runs["default"]
    assert force.max() > 1.0  # the 3000 N/m spring pulls toward the curve
    force, speed = runs["no_spring"]
    assert 0.0 < force.max() <= 1.5 * damping * speed.max()  # only the damper is left: |F| <= D |v|
    force, _ = runs["nothing"]
    assert np.all(force == 0.0)
