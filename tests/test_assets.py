"""Every asset kind: found by shipped name or by path, and every malformed file refused when it loads.

Per file kind, an unknown key, a misspelt table, a wrong type, an out-of-range value and a missing
file each give one TwinscopeError whose message names the file, the key path and what is valid.
The expected messages are written out by hand from the files' documented ranges.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import pytest

from twinscope.app.analysis.dlr_logs import study_file
from twinscope.app.operator.device import load_device
from twinscope.app.operator.teleop import load_teleop
from twinscope.app.operator.trainee import TraineeParameters, trainee_presets
from twinscope.app.trials.study import load_cohort
from twinscope.app.trials.workload import workload_model
from twinscope.scope.parametrize import FixtureFactory
from twinscope.scope.sct import SctError, load_benchmark, sct_folder, sct_set_names
from twinscope.twin import assets
from twinscope.twin.errors import AssetError, TwinscopeError, UnknownNameError
from twinscope.twin.scene import load_scene, scene_names

ASSETS = Path(str(resources.files("twinscope.assets")))


def _copy(tmp_path: Path, relative: str) -> Path:
    """A copy of a shipped file (or folder) in tmp_path; returns the copy."""
    source = ASSETS / relative
    target = tmp_path / source.name
    if source.is_dir():
        shutil.copytree(source, target)
    else:
        shutil.copy(source, target)
    return target


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, f"test table out of date: {old!r} not in {path.name}"
    path.write_text(text.replace(old, new, 1))


# (kind, the shipped file, the file edited in the copy, how to load the copy) -----------------------
def _sct_set(file: str) -> tuple[str, str, Callable[[Path], object]]:
    return "sct/dlr", file, lambda folder: load_benchmark(1, folder)


KINDS: dict[str, tuple[str, str, Callable[[Path], object]]] = {
    "scene": ("scenes/dlr.toml", "", load_scene),
    "sct": _sct_set("pick.toml"),
    "benchmarks": _sct_set("benchmarks.toml"),
    "device": ("devices/sigma7.toml", "", load_device),
    "teleop": ("teleop/dlr.toml", "", load_teleop),
    "trainees": ("trainees/dlr.toml", "", lambda path: trainee_presets(path)),
    "cohort": ("cohorts/dlr.toml", "", load_cohort),
    "workload": ("workload/dlr.toml", "", workload_model),
    "study": ("studies/dlr.toml", "", study_file),
}

# (kind, what is wrong, old text, new text, the message; "FILE" stands for the edited file's name)
BAD_FILES = [
    # scene
    ("scene", "unknown key", "jaw_friction = 1.0", "jaw_friction = 1.0\njaw_frction = 1.0",
     "FILE: [instrument.jaw_frction] is not a known key; valid keys are: jaw_friction"),
    ("scene", "misspelt table", "[table]", "[tabel]",
     "FILE: [tabel] is not a known key; valid keys are: scene, robot, trocar, start, instrument, pad, table, pins, rings, path, path_fixture, roles, logs"),
    ("scene", "wrong type", "radius = 0.003", 'radius = "3 mm"', "FILE: [pins[0].radius] must be a finite number > 0.0 m, got '3 mm'"),
    ("scene", "out of range", "contact_stiffness = 3000.0", "contact_stiffness = -3000.0",
     "FILE: [pad.contact_stiffness] must be a finite number > 0.0 N/m, got -3000.0"),
    ("scene", "unknown role", 'goal_pin = "goal"', 'goal_pin = "gaol"', "FILE: [roles.steps[0].goal_pin] is 'gaol'; valid choices are: goal, left, right"),
    ("scene", "unknown robot", 'urdf = "mirosurge"', 'urdf = "mirosurg"',
     "FILE: [robot.urdf] is 'mirosurg', which is no shipped robot (mirosurge); a path relative to FILE works too"),
    # an SCT file
    ("sct", "unknown key", 'skill = "pick"\n', 'skill = "pick"\nskil = "pick"\n',
     "FILE: [sct.skil] is not a known key; valid keys are: name, skill, reference, target, start, goal"),
    ("sct", "misspelt table", "[states.init_state]", "[state.init_state]",
     "FILE: [state] is not a known key; valid keys are: sct, fixtures, states, transitions, exits"),
    ("sct", "wrong type", "td_af = 0.001", 'td_af = "1 mm"', "FILE: [fixtures.ring_attractor.td_af] must be a finite number in [0.0, 0.05] m, got '1 mm'"),
    ("sct", "out of range", "rotational_stiffness = 1.0", "rotational_stiffness = 3.0",
     "FILE: [fixtures.ring_attractor.rotational_stiffness] must be a finite number in [0.0, 1.0] N m/rad, got 3.0 "
     "(1.0 N m/rad is the limit of the device in sigma7.toml [rendering.max_angular_stiffness])"),
    # benchmarks.toml
    ("benchmarks", "unknown key", 'sequence = ["pick", "carry", "place"]', 'sequence = ["pick", "carry", "place"]\nsequense = ["pick"]',
     "FILE: [benchmark.1.sequense] is not a known key; valid keys are: description, sequence"),
    ("benchmarks", "misspelt table", "[benchmark.2]", "[benchmarks.2]", "FILE: [benchmarks] is not a known key; valid keys are: base, benchmark"),
    ("benchmarks", "wrong type", 'sequence = ["pick", "carry", "place"]', 'sequence = "pick, carry, place"',
     "FILE: [benchmark.1.sequence] must be a non-empty list of strings, got 'pick, carry, place'"),
    ("benchmarks", "out of range", "[benchmark.2]", "[benchmark.0]",
     "FILE: [benchmark.0] is not a benchmark number; benchmarks are numbered [benchmark.1], [benchmark.2], ..."),
    # device
    ("device", "unknown key", "max_gripper_damping = 0.5", "max_gripper_damping = 0.5\nmax_grip_damping = 0.5",
     "FILE: [rendering.max_grip_damping] is not a known key; valid keys are: max_linear_stiffness, max_angular_stiffness"),
    ("device", "misspelt table", "\n[rendering]", "\n[rendring]", "FILE: [rendring] is not a known key; valid keys are: device, translation, rotation, grip, rendering"),
    ("device", "wrong type", "limits = [1.22, 1.75, 2.05]", "limits = [1.22, 1.75]",
     "FILE: [rotation.limits] must be a list of 3 finite numbers in (0.0, 3.141592653589793] rad, got [1.22, 1.75]"),
    ("device", "out of range", "angle_max = 0.5", "angle_max = 2.0", "FILE: [grip.angle_max] must be a finite number in (0.0, 1.5] rad, got 2.0"),
    # teleoperation preset
    ("teleop", "unknown key", "motion_scaling = 0.5", "motion_scaling = 0.5\nmotion_scale = 0.5",
     "FILE: [motion_scale] is not a known key; valid keys are: motion_scaling, hand_eye_rpy, device_grip_closed"),
    ("teleop", "misspelt table", "motion_scaling = 0.5", "[dlr]\nmotion_scaling = 0.5", "FILE: [dlr] is not a known key; valid keys are: motion_scaling"),
    ("teleop", "wrong type", "hand_eye_rpy = [0.0, 0.0, 3.14159265358979]", "hand_eye_rpy = 3.14",
     "FILE: [hand_eye_rpy] must be a list of 3 finite numbers in [-6.283185307179586, 6.283185307179586] rad, got 3.14"),
    ("teleop", "out of range", "motion_scaling = 0.5", "motion_scaling = 50", "FILE: [motion_scaling] must be a finite number in (0.0, 10.0], got 50"),
    # trainee presets
    ("trainees", "unknown key", "reaction_time = 0.7 ", "reaction_tim = 0.7\nreaction_time = 0.7 ",
     "FILE: [novice.reaction_tim] is not a known key; valid keys are: start_delay, reaction_time, visual_delay"),
    ("trainees", "misspelt table", "tremor_frequency = 10.0 ", "[novice.tremor]\nfrequency = 10.0 ",
     "FILE: [novice.tremor] is not a known key; valid keys are: start_delay"),
    ("trainees", "wrong type", "tremor_frequency = 10.0 ", 'tremor_frequency = "10 Hz" ',
     "FILE: [novice.tremor_frequency] must be a finite number in [1.0, 30.0] Hz, got '10 Hz'"),
    ("trainees", "out of range", "tremor_frequency = 10.0 ", "tremor_frequency = 45.0 ",
     "FILE: [novice.tremor_frequency] must be a finite number in [1.0, 30.0] Hz, got 45.0"),
    # cohort model
    ("cohort", "unknown key", "tau_trials = 3.0", "tau_trials = 3.0\ntau = 3.0",
     "FILE: [learning.tau] is not a known key; valid keys are: tau_trials, guidance_transfer, gain"),
    ("cohort", "misspelt table", "\n[learning.gain]", "\n[learning.gains]",
     "FILE: [learning.gains] is not a known key; valid keys are: tau_trials, guidance_transfer, gain"),
    ("cohort", "wrong type", "weights = [0.5, 0.5]", "weights = 0.5", "FILE: [subjects.weights] must be a list of finite numbers >= 0.0, got 0.5"),
    ("cohort", "out of range", "start_delay = 0.25", "start_delay = 2.5", "FILE: [jitter.start_delay] must be a finite number in [0.0, 1.0], got 2.5"),
    ("cohort", "unknown parameter", "peak_speed = 0.10", "peak_sped = 0.10",
     "FILE: [jitter.peak_sped] is not a trainee parameter; trainee parameters are: start_delay, reaction_time"),
    ("cohort", "unknown preset", 'presets = ["novice", "intermediate"]', 'presets = ["novice", "master"]',
     "FILE: [subjects.presets] has 'master'; valid choices are: expert, intermediate, novice"),
    # workload model
    ("workload", "unknown key", "per_clutch = 0.3", "per_clutch = 0.3\nper_clutches = 0.3",
     "FILE: [per_clutches] is not a known key; valid keys are: base, per_minute, per_failure, per_clutch"),
    ("workload", "misspelt table", "base = 2.0", "[weights]\nbase = 2.0", "FILE: [weights] is not a known key; valid keys are: base, per_minute"),
    ("workload", "wrong type", "base = 2.0", 'base = "low"', "FILE: [base] must be a finite number in [0.0, 20.0], got 'low'"),
    ("workload", "out of range", "per_minute = 3.0", "per_minute = -3.0", "FILE: [per_minute] must be a finite number in [0.0, 20.0] 1/min, got -3.0"),
    # study facts
    ("study", "unknown key", 'test = ["VP1", "VP3", "VP5"]', 'test = ["VP1", "VP3", "VP5"]\ntests = ["VP1"]',
     "FILE: [groups.tests] is not a known key; valid keys are: test, control"),
    ("study", "misspelt table", "[trial_order]", "[trial_ordre]",
     "FILE: [trial_ordre] is not a known key; valid keys are: groups, trial_order, state_aliases, evaluation, published_ttest"),
    ("study", "wrong type", "with_1 = 2", 'with_1 = "two"', "FILE: [trial_order.with_1] must be an integer >= 1, got 'two'"),
    ("study", "out of range", "translational = 0.082", "translational = 1.5",
     "FILE: [published_ttest[0].translational] must be a finite number in [0.0, 1.0] or nan, got 1.5"),
    ("study", "unknown skill", 'skill = "pick"', 'skill = "grasp"', "FILE: [published_ttest[0].skill] is 'grasp'; valid choices are: pick, follow_path, place"),
]  # fmt: skip


@pytest.mark.parametrize(("kind", "what", "old", "new", "message"), BAD_FILES, ids=[f"{k}-{w}" for k, w, *_ in BAD_FILES])
def test_a_malformed_file_is_one_error_naming_file_key_and_what_is_valid(
    tmp_path: Path, kind: str, what: str, old: str, new: str, message: str
) -> None:
    shipped, edited, load = KINDS[kind]
    copy = _copy(tmp_path, shipped)
    target = copy / edited if edited else copy
    _edit(target, old, new)
    with pytest.raises(TwinscopeError) as caught:
        load(copy)
    assert isinstance(caught.value, AssetError)
    assert str(caught.value).startswith(message.replace("FILE", target.name)), str(caught.value)


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "sct" and k != "benchmarks"])
def test_a_missing_file_is_named(tmp_path: Path, kind: str) -> None:
    shipped, _, load = KINDS[kind]
    missing = tmp_path / f"absent{Path(shipped).suffix}"
    with pytest.raises(AssetError, match=f"file {re.escape(str(missing))} does not exist"):
        load(missing)


@pytest.mark.parametrize("file", ["pick.toml", "benchmarks.toml"])
def test_a_missing_file_of_an_sct_set_is_named(tmp_path: Path, file: str) -> None:
    folder = _copy(tmp_path, "sct/dlr")
    (folder / file).unlink()
    with pytest.raises(SctError, match=f"file {re.escape(str(folder / file))} does not exist"):
        load_benchmark(1, folder)


def test_a_misspelt_trainee_preset_is_an_unknown_preset_naming_the_presets_and_the_file(tmp_path: Path) -> None:
    copy = _copy(tmp_path, "trainees/dlr.toml")
    _edit(copy, "[novice]", "[novise]")
    listing = (
        f"unknown trainee preset 'novice'; valid trainee presets are: expert, intermediate, novise in the trainee preset file '{copy}'"
    )
    with pytest.raises(UnknownNameError, match=re.escape(listing)):
        TraineeParameters.from_preset("novice", presets=copy)


# ------------------------------------------------------------------------------ by name or by path
def test_the_shipped_names_are_the_files_in_the_asset_folders() -> None:
    def stems(folder: str, suffix: str) -> list[str]:
        return sorted(name.removesuffix(suffix) for name in os.listdir(ASSETS / folder) if name.endswith(suffix))

    assert scene_names() == stems("scenes", ".toml") == ["dlr", "peg_transfer"]
    assert assets.names("robot") == stems("robots", ".urdf") == ["mirosurge"]
    assert assets.names("device") == ["sigma7"] and assets.names("teleop") == ["dlr"] and assets.names("trainees") == ["dlr"]
    assert assets.names("cohort") == assets.names("workload") == assets.names("study") == ["dlr"]
    assert sct_set_names() == ["dlr", "dlr_learned", "peg_transfer"] and (sct_folder() / "benchmarks.toml").is_file()
    assert assets.names("path") == stems("paths", ".toml") == ["dlr_benchmark_2"]


@pytest.mark.parametrize(
    ("load", "label", "shipped"),
    [
        (load_scene, "scene", "dlr, peg_transfer"),
        (load_device, "device", "sigma7"),
        (load_teleop, "teleoperation preset", "dlr"),
        (load_cohort, "cohort model", "dlr"),
        (workload_model, "workload model", "dlr"),
        (study_file, "study facts file", "dlr"),
        (lambda name: load_benchmark(1, name), "SCT set", "dlr, dlr_learned, peg_transfer"),
        (trainee_presets, "trainee preset file", "dlr"),
    ],
)
def test_an_unknown_name_lists_the_shipped_ones_and_says_a_path_works(load: Callable[[str], object], label: str, shipped: str) -> None:
    with pytest.raises(UnknownNameError, match=rf"unknown {label} 'nonesuch'; valid {label}s are: {shipped} \(or give the path of a "):
        load("nonesuch")


def test_a_file_and_its_shipped_name_load_the_same(tmp_path: Path) -> None:
    assert load_teleop(_copy(tmp_path, "teleop/dlr.toml")) == load_teleop("dlr")
    assert workload_model(_copy(tmp_path, "workload/dlr.toml")) == workload_model("dlr")
    device = load_device(_copy(tmp_path, "devices/sigma7.toml"))
    assert device.translation == load_device("sigma7").translation and device.rendering == load_device("sigma7").rendering
    assert TraineeParameters.from_preset("expert", presets=_copy(tmp_path, "trainees/dlr.toml")) == TraineeParameters.from_preset("expert")
    folder = _copy(tmp_path, "sct/dlr")
    assert [s.name for s in load_benchmark(2, folder).sequence] == [s.name for s in load_benchmark(2, "dlr").sequence]


def test_a_scene_names_the_shipped_robot_from_anywhere_and_its_own_files_beside_itself(tmp_path: Path) -> None:
    elsewhere = tmp_path / "deep" / "folder"
    elsewhere.mkdir(parents=True)
    scene = load_scene(shutil.copy(ASSETS / "scenes" / "dlr.toml", elsewhere / "dlr.toml"))
    assert scene.robot.urdf_path.resolve() == (ASSETS / "robots" / "mirosurge.urdf").resolve()
    shutil.copy(ASSETS / "robots" / "mirosurge.urdf", elsewhere / "my_robot.urdf")
    _edit(elsewhere / "dlr.toml", 'urdf = "mirosurge"', 'urdf = "my_robot.urdf"')
    assert load_scene(elsewhere / "dlr.toml").robot.urdf_path == elsewhere / "my_robot.urdf"
    _edit(elsewhere / "dlr.toml", 'urdf = "my_robot.urdf"', 'urdf = "../robots/mirosurge.urdf"')
    missing = (elsewhere / ".." / "robots" / "mirosurge.urdf").resolve()
    with pytest.raises(
        AssetError, match=re.escape(f"dlr.toml: [robot.urdf] names '../robots/mirosurge.urdf', but {missing} does not exist")
    ):
        load_scene(elsewhere / "dlr.toml")


# ------------------------------------------------------------------------------ validation at load
def test_a_penetration_depth_the_pad_cannot_take_is_refused_when_the_trial_is_set_up(tmp_path: Path) -> None:
    folder = _copy(tmp_path, "sct/dlr")
    _edit(folder / "carry.toml", "pd_rf = 0.004", "pd_rf = 0.015")  # within pd_rf's range, deeper than half the 20 mm pad
    benchmark = load_benchmark(1, folder)
    with pytest.raises(SctError, match=re.escape("carry.toml: [fixtures.pad_guard.pd_rf] must be at most half the smallest edge, 0.01 m")):
        FixtureFactory(load_scene("dlr"), benchmark)


def test_a_folder_given_as_a_scene_and_a_file_given_as_an_sct_set_are_named_as_such(tmp_path: Path) -> None:
    with pytest.raises(AssetError, match=re.escape(f"scene file {tmp_path} is a folder, not a .toml file")):
        load_scene(tmp_path)
    pick = _copy(tmp_path, "sct/dlr") / "pick.toml"
    with pytest.raises(AssetError, match=re.escape(f"SCT set folder {pick} is a file, not a folder holding benchmarks.toml")):
        load_benchmark(1, pick)
