"""The human-log reader: real files, truncation, refusal of foreign classes, missing files."""

from __future__ import annotations

import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.dlr_logs import LogFormatError, find_trial_folders, read_stream, read_trial


def test_reads_a_whole_benchmark_one_trial(dlr_dataset: Path) -> None:
    trial = read_trial(dlr_dataset / "VP9" / "VP9_with_2")
    assert (trial.participant, trial.group, trial.benchmark, trial.trial_index, trial.assist) == ("VP9", "control", 1, 3, False)
    times, states = trial.states()
    assert states[0] == "" and "ring_grasped" in states and states[-1] == "placed"
    assert "start_state" in states and "start_state_here" not in states  # aliases resolved
    t_pose, poses = trial.tcp_poses()
    assert poses.shape == (t_pose.size, 4, 4)
    np.testing.assert_allclose(
        poses[:, :3, :3] @ poses[:, :3, :3].transpose(0, 2, 1), np.broadcast_to(np.eye(3), (t_pose.size, 3, 3)), atol=1e-4
    )
    assert 0.30 < np.median(poses[:, 0, 3]) < 0.42  # inside the scene's working volume
    _, angle = trial.gripper_angles()
    assert 0.0 < angle.min() < 0.02 and 0.19 < angle.max() < 0.26
    rate = (times.size - 1) / (times[-1] - times[0])
    assert 100 < rate < 200  # the logs run at 120-160 Hz
    assert "point_on_spline_data1" in trial.missing


def test_a_truncated_file_keeps_its_whole_records(dlr_dataset: Path) -> None:
    trial = read_trial(dlr_dataset / "VP9" / "VP9_with_3")
    assert "sct_data" in trial.truncated
    _, states = trial.states()
    assert len(states) > 1000 and all(isinstance(s, str) for s in states)


def test_truncation_is_detected_on_a_cut_copy(dlr_dataset: Path, tmp_path: Path) -> None:
    source = dlr_dataset / "VP9" / "VP9_with_1" / "gripper_angle.p"
    whole = read_stream(source)
    assert not whole.truncated
    data = source.read_bytes()
    cut = tmp_path / "gripper_angle.p"
    cut.write_bytes(data[: len(data) // 2])
    part = read_stream(cut)
    assert part.truncated
    assert 0 < part.times.size < whole.times.size
    np.testing.assert_array_equal(part.times, whole.times[: part.times.size])


class _Evil:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (print, ("this must never run",))


def test_a_file_naming_other_classes_is_refused_and_not_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "sct_data.p"
    path.write_bytes(pickle.dumps([1.0, "start_state"], protocol=0) + pickle.dumps([2.0, _Evil()], protocol=0))
    with pytest.raises(LogFormatError, match=r"refuses to load (__builtin__|builtins).print; only numpy.core.multiarray._reconstruct"):
        read_stream(path)
    assert "must never run" not in capsys.readouterr().out


def test_absent_files_are_missing_data(dlr_dataset: Path, tmp_path: Path) -> None:
    folder = tmp_path / "VP3" / "VP3_spline_with_2"
    folder.mkdir(parents=True)
    shutil.copy(dlr_dataset / "VP3" / "VP3_spline_with_2" / "sct_data.p", folder)
    trial = read_trial(folder)
    assert trial.has("sct_data") and not trial.has("gripper_pos")
    assert "gripper_pos" in trial.missing and "fixture_forces_info2" in trial.missing
    assert trial.benchmark == 2 and trial.group == "test" and trial.trial_index == 3 and trial.assist


def test_finds_every_trial_folder(dlr_dataset: Path) -> None:
    folders = find_trial_folders(dlr_dataset)
    assert len(folders) == 20
    assert {f.parent.name for f in folders} == {"VP3", "VP9"}


def test_a_folder_without_trials_is_named(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no trial folders"):
        find_trial_folders(tmp_path)


def test_records_pair_by_index_over_what_every_file_kept(dlr_dataset: Path, tmp_path: Path) -> None:
    whole = read_trial(dlr_dataset / "VP9" / "VP9_with_2")
    n = whole.streams["gripper_pos"].times.size
    assert whole.paired_records("sct_data", "gripper_pos", "gripper_angle") == n
    cut = read_trial(dlr_dataset / "VP9" / "VP9_with_3")  # every file cut short at its own length
    counts = {name: cut.streams[name].times.size for name in ("sct_data", "gripper_pos", "gripper_angle")}
    assert cut.paired_records(*counts) == min(counts.values()) and len(set(counts.values())) == 3
    folder = tmp_path / "VP9" / "VP9_with_2"
    folder.mkdir(parents=True)
    for name in ("sct_data", "gripper_pos"):
        shutil.copy(dlr_dataset / "VP9" / "VP9_with_2" / f"{name}.p", folder)
    angles = read_stream(dlr_dataset / "VP9" / "VP9_with_2" / "gripper_angle.p")
    (folder / "gripper_angle.p").write_bytes(
        b"".join(pickle.dumps([float(t), float(a)], protocol=0) for t, a in zip(angles.times[:-5], angles.payloads[:-5], strict=True))
    )
    short = read_trial(folder)
    assert not short.truncated
    with pytest.raises(LogFormatError, match=rf"record counts differ \(gripper_pos.p {n}, gripper_angle.p {n - 5}\)"):
        short.paired_records("gripper_pos", "gripper_angle")
