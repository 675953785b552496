"""SCT files: the shipped ones load, broken ones give one clear error naming file and key."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from twinscope.fixtures import TableScale
from twinscope.scope.sct import SctError, load_benchmark, load_benchmarks, load_sct, parse_condition, sct_folder


def test_shipped_benchmarks_load_with_the_log_state_names() -> None:
    one = load_benchmark(1)
    two = load_benchmark(2)
    assert [s.name for s in one.sequence] == ["pick", "carry", "place"]
    assert [s.name for s in two.sequence] == ["pick", "follow_path", "place"]
    pick = two.sct("pick")
    assert list(pick.states) == [
        "init_state",
        "start_state",
        "close_to_ring",
        "x_y_perfectly_over_ring",
        "valid_grasp_position",
        "ring_grasped",
    ]
    # pick's ring_grasped (the jaws down at the ring, not yet closed) counts toward follow_path, as in the logs
    assert pick.state_skills["ring_grasped"] == "follow_path" and pick.state_skills["valid_grasp_position"] == "pick"
    assert list(two.sct("follow_path").states) == ["ring_grasped", "transition_with_spline", "goal_state"]
    place = two.sct("place")
    assert list(place.states) == ["enter_place", "start_place", "close_to_pin_place", "over_pin", "valid_release_position", "placed"]
    assert (pick.reference, pick.target) == ("tcp", "ring")
    assert (two.sct("follow_path").reference, two.sct("follow_path").target) == ("tcp", "goal_pin")
    assert (place.reference, place.target) == ("ring", "goal_pin")
    assert "path_guide" in two.sct("follow_path").states["transition_with_spline"]


def test_unknown_benchmark_lists_the_benchmarks() -> None:
    with pytest.raises(SctError, match="unknown benchmark 3; benchmarks are: 1, 2"):
        load_benchmark(3)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("d < 0.02", ("d", "<", 0.02)),
        ("gripper >= 0.1", ("gripper", ">=", 0.1)),
        ("dz > -0.004", ("dz", ">", -0.004)),
    ],
)
def test_quantity_conditions_parse(text: str, expected: tuple[str, str, float]) -> None:
    condition = parse_condition(text, "here")
    assert (condition.quantity, condition.operator, condition.value) == expected


def test_semantic_conditions_parse() -> None:
    negated = parse_condition("not ring_grasped", "here")
    assert negated.state == "ring_grasped" and negated.negated and negated.pin_role is None
    on_pin = parse_condition("ring_on_pin == goal_pin", "here")
    assert on_pin.state == "ring_on_pin" and on_pin.pin_role == "goal_pin" and not on_pin.negated
    with pytest.raises(SctError, match="here: 'ring_on_pin == goal' names 'goal'; ring_on_pin takes a pin's role, one of: goal_pin"):
        parse_condition("ring_on_pin == goal", "here")


# Each broken variant: (text in pick.toml, what replaces it, what the error message must say).
BROKEN_VARIANTS = [
    (
        'to = "start_state"\nwhen = ["force < 0.05"',
        'to = "start_stat"\nwhen = ["force < 0.05"',
        "\\[transitions\\[0\\]\\.to\\] is 'start_stat'; valid choices are: init_state",
    ),
    (
        'fixtures = ["pad_guard", "ring_attractor", "grip_wall"]',
        'fixtures = ["pad_guard", "ring_attractor", "grip_wal"]',
        "unknown fixture 'grip_wal'; fixtures are: pad_guard",
    ),
    ("dwell = 0.3", 'dwell = "long"', "\\[transitions\\[0\\]\\.dwell\\] must be a finite number in \\[0.0, 10.0\\] s, got 'long'"),
    ('"d < 0.03"', '"d < 30"', "'d < 30': 30 m is outside the plausible range \\[0, 0.5\\] m"),
    ('"d > 0.04"', '"distance > 0.04"', "unknown quantity 'distance'.*quantities are: d, dxy"),
    ('"not ring_grasped"', '"not ring_flying"', "unknown condition 'not ring_flying'; semantic states are: ring_grasped"),
    ("dwell = 0.05\n", "dwel = 0.05\n", "\\[transitions\\[1\\]\\.dwel\\] is not a known key; valid keys are: from, to, when, dwell"),
    (
        "stiffness = 2400.0",
        "stiffness = 5000.0",
        "\\[fixtures.ring_attractor.stiffness\\] must be a finite number in \\[0.0, 4000.0\\] N/m, got 5000.0 "
        "\\(4000.0 N/m is the limit of the device in sigma7.toml \\[rendering.max_linear_stiffness\\]\\)",
    ),
    (
        "rotational_stiffness = 1.0",
        "rotational_stiffness = 3.0",
        "\\[fixtures.ring_attractor.rotational_stiffness\\] must be a finite number in \\[0.0, 1.0\\] N m/rad, got 3.0",
    ),
    (
        'anchor = "target_tube"',
        'anchor = "ring_tube"',
        "\\[fixtures.ring_attractor.anchor\\] is 'ring_tube'; valid choices are: target, target_via_reference, target_tube",
    ),
    (
        "s_f_scales = [1.0, 0.85,",
        "s_f_scales = [0.85,",
        "\\[fixtures.ring_attractor.s_f_scales\\] needs one scale per distance .*11 scales for 12 distances",
    ),
    (
        "s_f_distances = [0.0, 0.0025,",
        "s_f_distances = [0.0, 0.0,",
        "\\[fixtures.ring_attractor.s_f_distances\\] must be strictly increasing, got \\[0.0, 0.0, 0.005",
    ),
    (
        "s_f_distances = [0.0,",
        "s_f_distances = [-0.001,",
        "\\[fixtures.ring_attractor.s_f_distances\\] must be a non-empty list of finite numbers in \\[0.0, 0.5\\] m, got \\[-0.001,",
    ),
    (
        "0.025, 0.0275]",
        "0.025, 27.5]",
        "\\[fixtures.ring_attractor.s_f_distances\\] must be a non-empty list of finite numbers in \\[0.0, 0.5\\] m, got .*, 27.5\\]",
    ),
    (
        "s_f_scales = [1.0,",
        "s_f_scales = [1.5,",
        "\\[fixtures.ring_attractor.s_f_scales\\] must be a list of finite numbers in \\[0.0, 1.0\\], got \\[1.5,",
    ),
    (
        "s_f_scales = [1.0,",
        's_f_scales = ["full",',
        "\\[fixtures.ring_attractor.s_f_scales\\] must be a list of finite numbers in \\[0.0, 1.0\\], got \\['full',",
    ),
    (
        "s_f_scales = [1.0, 0.85, 0.68, 0.52, 0.37, 0.24, 0.155, 0.095, 0.052, 0.023, 0.006, 0.0]\n",
        "",
        "\\[fixtures.ring_attractor.s_f_scales\\] is missing: s_f_distances needs it",
    ),
    ("pd_rf = 0.004\n", "pd_rf = 0.004\ns_f_scales = [1.0]\n", "\\[fixtures.pad_guard.s_f_scales\\] is not a known key"),
    (
        'kind = "attractive"',
        'kind = "magnetic"',
        "\\[fixtures.ring_attractor.kind\\] is 'magnetic'; valid choices are: attractive, repulsive, path, gripper_wall",
    ),
    ('start = "init_state"', 'start = "begin"', "\\[sct.start\\] is 'begin'; valid choices are: init_state, start_state"),
    (
        'pois = ["tcp", "wrist", "shaft_tip"]',
        'pois = ["tcp", "elbow"]',
        "\\[fixtures.pad_guard.pois\\] has 'elbow'; valid choices are: tcp, wrist, shaft_tip, shaft_mid",
    ),
    (
        'to_sct = "next"',
        'to_sct = "transport"',
        "\\[exits\\[0\\]\\.to_sct\\] is 'transport'; valid choices are: next, pick, carry, place",  # benchmark 1 loads first
    ),
    ('"dxy > 0.012"]', '"dxy"]', "'dxy' needs a comparison"),
    ('when = ["d > 0.04"]', "when = [0.04]", '\\[transitions\\[2\\].when\\] must be a non-empty list of conditions like "d < 0.02"'),
    ('when = ["d > 0.04"]', "when = []", '\\[transitions\\[2\\].when\\] must be a non-empty list of conditions like "d < 0.02"'),
    ("td_af = 0.001\n", "", "\\[fixtures.ring_attractor.td_af\\] is missing; it must be a finite number in \\[0.0, 0.05\\] m"),
    (
        "[states.init_state]",
        "[state.init_state]",
        "\\[state\\] is not a known key; valid keys are: sct, fixtures, states, transitions, exits",
    ),
    (
        'skill = "pick"\nreference',
        'skill = "picking"\nreference',
        "\\[sct.skill\\] is 'picking'; valid choices are: pick, follow_path, place",
    ),
    ("[sct]", "[sct", "pick.toml is not valid TOML"),
    ('goal = "valid_grasp_position"', 'goal = "placed_ring"', "\\[sct.goal\\] is 'placed_ring'; valid choices are: init_state"),
]


@pytest.mark.parametrize(("original", "replacement", "message"), BROKEN_VARIANTS)
def test_a_broken_sct_file_gives_one_clear_error(tmp_path: Path, original: str, replacement: str, message: str) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    pick = folder / "pick.toml"
    text = pick.read_text()
    assert original in text, f"test table out of date: {original!r} not in pick.toml"
    pick.write_text(text.replace(original, replacement, 1))
    with pytest.raises(SctError, match=message) as caught:
        load_benchmark(2, folder)
    assert "pick.toml" in str(caught.value)


def test_the_shipped_scale_tables_are_read() -> None:
    two = load_benchmark(2)
    ring = two.sct("pick").fixtures["ring_attractor"]
    assert ring.anchor == "target_tube" and ring.parameters["height"] == 0.020
    assert ring.s_f == TableScale(
        distances=(0.0, 0.0025, 0.005, 0.0075, 0.01, 0.0125, 0.015, 0.0175, 0.02, 0.0225, 0.025, 0.0275),
        scales=(1.0, 0.85, 0.68, 0.52, 0.37, 0.24, 0.155, 0.095, 0.052, 0.023, 0.006, 0.0),
    )
    assert two.sct("place").fixtures["pin_attractor"].s_f == ring.s_f
    assert two.sct("place").states["placed"] == ("pad_guard", "pin_attractor")  # on after the release, as logged
    assert two.sct("follow_path").fixtures["path_guide"].s_f == TableScale(distances=(0.0,), scales=(1.0,))
    assert two.sct("pick").fixtures["pad_guard"].s_f is None


def test_target_tube_needs_a_ring_target(tmp_path: Path) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    place = folder / "place.toml"
    place.write_text(place.read_text().replace('anchor = "target_via_reference"', 'anchor = "target_tube"'))
    with pytest.raises(
        SctError,
        match=r"place.toml: \[fixtures.pin_attractor.anchor\] is 'target_tube', which needs \[sct.target\] = 'ring', not 'goal_pin'",
    ):
        load_sct(place)


def test_a_goal_without_a_path_to_it_is_rejected(tmp_path: Path) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    place = folder / "place.toml"
    text = place.read_text().replace('to = "placed"', 'to = "over_pin"')
    place.write_text(text)
    with pytest.raises(SctError, match=r"place.toml: goal state 'placed' cannot be reached from start state 'enter_place'"):
        load_sct(place)


def test_a_missing_sct_file_is_named(tmp_path: Path) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    (folder / "carry.toml").unlink()
    with pytest.raises(SctError, match=r"carry.toml does not exist"):
        load_benchmark(1, folder)


def test_the_path_fixture_s_axial_scale_is_read_and_checked_against_its_one_declaration(tmp_path: Path) -> None:
    guide = load_benchmark(2).sct("follow_path").fixtures["path_guide"]
    assert guide.parameters == {"td_af": 0.002, "stiffness": 3000.0, "damping": 2.0, "axial_scale": 0.5}
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    follow = folder / "follow_path.toml"
    follow.write_text(follow.read_text().replace("axial_scale = 0.5", "axial_scale = 1.5"))
    with pytest.raises(
        SctError, match=r"follow_path.toml: \[fixtures.path_guide.axial_scale\] must be a finite number in \[0.0, 1.0\], got 1.5"
    ):
        load_benchmark(2, folder)


def test_a_kept_fixture_must_be_active_in_every_state_the_hand_over_fires_from(tmp_path: Path) -> None:
    folder = tmp_path / "sct"
    shutil.copytree(sct_folder(), folder)
    pick = folder / "pick.toml"
    text = pick.read_text()
    assert 'keep = ["ring_attractor"]' in text
    pick.write_text(text.replace('keep = ["ring_attractor"]', 'keep = ["grip_wall"]'))  # not on in x_y_perfectly_over_ring
    with pytest.raises(SctError, match=r"\[exits\[0\].keep\] 'grip_wall' is not active in x_y_perfectly_over_ring"):
        load_benchmarks(folder)
