"""Replaying recorded human trials through the twin and SCOPE: one real trial, skipped folders, helpers."""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from twinscope.app.analysis.dlr_logs import read_stream
from twinscope.app.analysis.replay import TIMING_TOLERANCE_S, alignment, collapse, edit_distance, entries, replay_trial, skills_of
from twinscope.app.trials.store import TrialStore


def test_a_vp9_trial_replays_its_skills_in_order_and_ends_on_the_pin(dlr_dataset: Path, tmp_path: Path) -> None:
    with TrialStore.open(tmp_path / "store") as store:
        result = replay_trial(dlr_dataset / "VP9" / "VP9_with_2", store=store)
        stored = store.trial(result["trial_id"])
    assert result["skills"]["logged"] == ["pick", "follow_path", "place"]
    assert result["skills"]["equal"]
    assert result["ring_on_goal_pin"] and result["criteria"]["ring_on_pin"]
    transitions = result["transitions"]
    # SCOPE hands over as the jaws come down to the ring, as the real one did; the ODT's jaws hold it
    # when the person closed them.
    for state in ("ring_grasped", "goal_state", "placed", "grasp_physical"):
        assert abs(transitions[state]["delta_s"]) <= TIMING_TOLERANCE_S, state
    # the ring starts where this trial's jaws came down onto it, moved with the log into the scene
    estimate = result["estimate"]
    np.testing.assert_allclose(
        result["ring_start"]["position"][:2], np.add(estimate["ring_xy"], np.asarray(estimate["shift_xy_mm"]) * 1e-3), atol=1e-12
    )
    assert estimate["session_pin"]["source"] == "session" and "VP9_with_2" not in estimate["session_pin"]["trials"]
    # the logged pose is followed through the trocar: the orientation is reachable
    assert result["tracking"]["position_error_max_mm"] < 0.01
    assert result["tracking"]["orientation_error_max_deg"] < 0.01
    assert result["tracking"]["rcm_error_max_mm"] < 0.05
    assert result["force_correlation"]["files"] == "fixture_forces_info1"
    assert (stored.source, stored.synthetic, stored.trainee, stored.group, stored.trial_index) == ("human_log", False, "VP9", "control", 3)
    assert stored.outcome == "placed" and stored.summary is not None and "replay" in stored.summary


def _copy_trial(source: Path, target: Path) -> None:
    target.mkdir(parents=True)
    for path in source.glob("*.p"):
        shutil.copy(path, target / path.name)


def _rewrite(path: Path, keep: int | None = None, payload: object = None) -> None:
    """A log file rewritten whole: its first `keep` records, or every record with the payload replaced."""
    stream = read_stream(path)
    count = stream.times.size if keep is None else keep
    with path.open("wb") as out:
        for t, original in zip(stream.times[:count], stream.payloads[:count], strict=True):
            value = original if payload is None else payload
            out.write(pickle.dumps([float(t), value.tolist() if isinstance(value, np.ndarray) else value], protocol=0))


def test_replay_all_reports_each_unusable_trial_with_its_reason_and_skips_it(dlr_dataset: Path, tmp_path: Path) -> None:
    root = tmp_path / "logs"
    source = dlr_dataset / "VP9" / "VP9_with_1"
    cut = root / "VP9" / "VP9_with_1"
    _copy_trial(source, cut)
    data = (cut / "gripper_pos.p").read_bytes()
    (cut / "gripper_pos.p").write_bytes(data[: len(data) // 3])
    gap = root / "VP9" / "VP9_with_2"
    _copy_trial(source, gap)
    (gap / "gripper_angle.p").unlink()
    short = root / "VP9" / "VP9_with_3"  # whole files, one of them 100 records fewer
    _copy_trial(source, short)
    _rewrite(short / "gripper_angle.p", keep=read_stream(source / "gripper_angle.p").times.size - 100)
    never = root / "VP9" / "VP9_without_1"  # the jaws stay open throughout
    _copy_trial(source, never)
    _rewrite(never / "gripper_angle.p", payload=0.2)
    done = subprocess.run(
        [sys.executable, "-m", "twinscope.app.cli", "replay", "--all", str(root), "--json", "--no-store"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["trials"] == 0 and result["per_trial"] == []
    reasons = {s["trial"]: s["reason"] for s in result["skipped_trials"]}
    n = read_stream(source / "gripper_pos.p").times.size
    assert reasons == {
        "VP9_with_1": "truncated gripper_pos.p",
        "VP9_with_2": "missing gripper_angle.p",
        "VP9_with_3": f"record counts differ (sct_data.p {n}, gripper_pos.p {n}, gripper_angle.p {n - 100}, fixture_forces_info1.p {n}): "
        "the records cannot be paired by index",
        "VP9_without_1": "no grasp: the jaws never close (the opening never falls below 0.08 rad)",
    }
    assert result["skill_order_fraction"] is None and result["ring_on_pin_fraction"] is None


def test_a_trial_that_cannot_be_replayed_is_one_clear_error(tmp_path: Path) -> None:
    folder = tmp_path / "VP9" / "VP9_with_1"
    folder.mkdir(parents=True)
    done = subprocess.run(
        [sys.executable, "-m", "twinscope.app.cli", "replay", str(folder), "--no-store"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip().splitlines()[-1] == (
        "twinscope: error: VP9_with_1: cannot replay, missing sct_data.p, gripper_pos.p, gripper_angle.p"
    )


def test_sequences_collapse_align_and_map_to_skills() -> None:
    assert collapse(["a", "b", "b", "a"]) == ["a", "b", "a"]
    assert entries([0.0, 0.1, 0.2, 0.3], ["", "start_state", "start_state", "close_to_ring"]) == [
        ("start_state", 0.1),
        ("close_to_ring", 0.3),
    ]
    assert edit_distance("kitten", "sitting") == 3 and edit_distance([], ["a"]) == 1
    states = ["start_state", "valid_grasp_position", "ring_grasped", "transition_with_spline", "goal_state", "start_place", "placed"]
    assert skills_of(states) == ["pick", "follow_path", "place"]
    result = alignment(["pick", "follow_path", "place"], ["pick", "follow_path", "place", "pick"])
    assert not result["equal"] and result["edit_distance"] == 1
    assert result["opcodes"][-1] == ["insert", [], ["pick"]]
    assert 0.0 < result["ratio"] < 1.0


def test_resampling_hits_the_logged_samples_and_slerps_between(dlr_dataset: Path) -> None:
    from twinscope.app.analysis.dlr_logs import read_trial
    from twinscope.app.analysis.replay import ResampledCommand, logged_motion

    motion = logged_motion(read_trial(dlr_dataset / "VP9" / "VP9_with_1"))
    assert motion.state_t.size == motion.trial.streams["sct_data"].times.size  # every state record on the pose clock
    command = ResampledCommand(motion, 0.001)
    rng = np.random.default_rng(0)
    for i in rng.integers(0, motion.t.size - 1, 20):
        t = round(motion.t[i], 3)
        T, _ = command.command(t)
        j = command.index(t)
        assert abs(command.t[j] - motion.t[i]) <= 0.0005 + 1e-9
        # within half a tick of a logged sample the TCP is within the motion of half a tick of it
        assert np.linalg.norm(T[:3, 3] - motion.positions[i]) < 0.5e-3
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
    assert command.command(1e6)[1] == command.gripper[-1]  # held after the log's end
