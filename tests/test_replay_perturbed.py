"""Replays of perturbed copies of real logs: what other people did differently must not break the replay.

Each copy (in tmp_path, built from the logs in ../shared/dlr-dataset; skipped without them) changes
one thing the way a participant the project never had might have done it: the real SCOPE never
logged valid_grasp_position, the jaws approached closed, the pad (so the pin) stood 7 mm elsewhere
that day, the ring was released 7 mm lower. Each still replays to placed with the ring on the pin,
and the estimators find the moved pin and the lowered release.
"""

from __future__ import annotations

import pickle
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from twinscope.app.analysis.dlr_logs import find_trial_folders, read_stream, read_trial
from twinscope.app.analysis.physical_events import LIFT_MIN, TrialEvents, trial_events
from twinscope.app.analysis.replay import replay_trial, session_events
from twinscope.app.analysis.session_estimate import TrialEstimate, estimate_trial
from twinscope.twin.scene import load_scene

COPIED = ("sct_data", "gripper_pos", "gripper_angle")
SHIFT = 0.007  # [m] the pin's and the release's perturbation
CLOSED_APPROACH = 0.03  # [rad] jaws almost closed, as others approached (0.015-0.04 rad)

Streams = dict[str, list]  # stream -> payloads (times unchanged); gripper_pos payloads as (12,) arrays
Edit = Callable[[TrialEvents, Streams], None]


def _write(path: Path, times: np.ndarray, payloads: list) -> None:
    """A log file as the logger writes it: protocol-0 pickles of [time, payload], numbers as plain lists."""
    with path.open("wb") as out:
        for t, payload in zip(times, payloads, strict=True):
            value = [float(v) for v in np.ravel(payload)] if isinstance(payload, np.ndarray) else payload
            out.write(pickle.dumps([float(t), value], protocol=0))


def perturbed_session(dataset: Path, participant: str, root: Path, edit: Edit, only: str | None = None) -> Path:
    """Copies of the participant's trials with a TCP and a gripper file under root/participant, edited.

    edit(events, streams) changes a trial's streams in place, given its unperturbed events; only: edit
    that trial alone (the others are copied unchanged). Returns the participant's copied folder.
    """
    for folder in find_trial_folders(dataset / participant):
        trial = read_trial(folder)
        if not trial.has(*COPIED) or trial.truncated:
            continue
        target = root / participant / folder.name
        target.mkdir(parents=True)
        streams = {name: list(trial.streams[name].payloads) for name in COPIED}
        if only in (None, folder.name):
            edit(trial_events(trial), streams)
        for name in COPIED:
            _write(target / f"{name}.p", read_stream(folder / f"{name}.p").times, streams[name])
    return root / participant


def _lift_index(events: TrialEvents) -> int:
    """The first record after the grasp with the TCP 10 mm above its height at the close."""
    assert events.i_grasp is not None
    z = events.poses[:, 2, 3]
    return events.i_grasp + int(np.flatnonzero(z[events.i_grasp :] >= z[events.i_grasp] + LIFT_MIN)[0])


def _ramp(events: TrialEvents, start: int, end: int) -> np.ndarray:
    """0 up to record start, 1 from record end on, linear between."""
    return np.clip((np.arange(events.t.size) - start) / (end - start), 0.0, 1.0)


def drop_valid_grasp_position(events: TrialEvents, streams: Streams) -> None:
    """The real SCOPE went from x_y_perfectly_over_ring straight to ring_grasped (as some people's did)."""
    for i, state in enumerate(streams["sct_data"]):
        if str(state).strip() == "valid_grasp_position":
            streams["sct_data"][i] = str(state).replace("valid_grasp_position", "x_y_perfectly_over_ring")


def closed_jaw_approach(events: TrialEvents, streams: Streams) -> None:
    """The jaws held at 0.03 rad until the TCP last stood 10 mm above the height it grasps at."""
    assert events.i_grasp is not None
    z = events.poses[:, 2, 3]
    above = np.flatnonzero(z[: events.i_grasp] >= z[events.i_grasp] + LIFT_MIN)
    for i in range(int(above[-1]) + 1):
        streams["gripper_angle"][i] = min(float(streams["gripper_angle"][i]), CLOSED_APPROACH)


def _moved(streams: Streams, offset: np.ndarray) -> None:
    """TCP positions moved by offset (N, 3) [m]; a pose payload is row-major 3x4."""
    for i, shift in enumerate(offset):
        pose = np.array(streams["gripper_pos"][i], dtype=float).reshape(3, 4)
        pose[:, 3] += shift
        streams["gripper_pos"][i] = pose.ravel()


def pin_moved(events: TrialEvents, streams: Streams) -> None:
    """The pad stood 7 mm further in +y: after the lift the TCP goes 7 mm further, blended in until 1 s before the release."""
    assert events.i_release is not None
    end = int(np.searchsorted(events.t, events.t[events.i_release] - 1.0))
    offset = np.zeros((events.t.size, 3))
    offset[:, 1] = SHIFT * _ramp(events, _lift_index(events), end)
    _moved(streams, offset)


def release_lowered(events: TrialEvents, streams: Streams) -> None:
    """Released 7 mm lower: after the lift the TCP comes down 7 mm further, fully once within 20 mm of the release."""
    assert events.i_release is not None
    lift = _lift_index(events)
    xy = events.poses[:, :2, 3]
    near = lift + int(np.flatnonzero(np.linalg.norm(xy[lift:] - xy[events.i_release], axis=1) <= 0.02)[0])
    offset = np.zeros((events.t.size, 3))
    offset[:, 2] = -SHIFT * _ramp(events, lift, near)
    _moved(streams, offset)


def _estimate(session_folder: Path, name: str) -> TrialEstimate:
    folder = session_folder / name
    events = trial_events(read_trial(folder))
    return estimate_trial(events, session_events(folder, folder.parent.name), load_scene("dlr"))


def _placed_on_the_pin(folder: Path) -> None:
    """Replayed to placed, the ring carried onto the pin (not dropped on the way and pushed on)."""
    result = replay_trial(folder)
    assert result["outcome"] == "placed", result["estimate"]
    assert result["ring_on_goal_pin"], result["ring_final"]
    assert result["failures"]["drop_en_route"] == 0, result["failures"]


def test_without_valid_grasp_position_the_grasp_and_the_ring_come_from_the_jaws(dlr_dataset: Path, tmp_path: Path) -> None:
    session = perturbed_session(dlr_dataset, "VP3", tmp_path, drop_valid_grasp_position)
    name = "VP3_with_2"
    _, states = read_trial(session / name).states()
    assert "valid_grasp_position" not in states and "x_y_perfectly_over_ring" in states
    original = trial_events(read_trial(dlr_dataset / "VP3" / name))
    copy = _estimate(session, name)
    assert (copy.events.i_grasp, copy.events.i_release) == (original.i_grasp, original.i_release)
    _placed_on_the_pin(session / name)


def test_a_closed_jaw_approach_still_grasps_where_the_jaws_closed_on_the_ring(dlr_dataset: Path, tmp_path: Path) -> None:
    name = "VP9_with_1"
    session = perturbed_session(dlr_dataset, "VP9", tmp_path, closed_jaw_approach, only=name)
    copy = trial_events(read_trial(session / name))
    original = trial_events(read_trial(dlr_dataset / "VP9" / name))
    assert original.gripper[0] > 0.15 and copy.gripper[0] <= CLOSED_APPROACH  # the approach comes with closed jaws
    assert (copy.i_grasp, copy.i_release) == (original.i_grasp, original.i_release)
    _placed_on_the_pin(session / name)


def test_a_session_whose_pin_stood_7_mm_away_has_its_pin_found_and_the_ring_placed_on_it(dlr_dataset: Path, tmp_path: Path) -> None:
    session = perturbed_session(dlr_dataset, "VP3", tmp_path, pin_moved)
    name = "VP3_with_2"
    before = _estimate(dlr_dataset / "VP3", name)
    after = _estimate(session, name)
    assert before.pin.source == after.pin.source == "session"
    np.testing.assert_allclose(np.subtract(after.pin.xy, before.pin.xy), (0.0, SHIFT), atol=2e-4)  # the 0.1 mm grid
    assert after.flags == before.flags
    _placed_on_the_pin(session / name)


def test_a_release_7_mm_lower_is_raised_by_7_mm_and_placed(dlr_dataset: Path, tmp_path: Path) -> None:
    name = "VP3_without_2"
    session = perturbed_session(dlr_dataset, "VP3", tmp_path, release_lowered, only=name)
    before = _estimate(dlr_dataset / "VP3", name).height
    after = _estimate(session, name).height
    assert after.grasp_shift == pytest.approx(before.grasp_shift, abs=1e-9)
    assert after.release_shift - after.grasp_shift == pytest.approx(before.release_shift - before.grasp_shift + SHIFT, abs=3e-4)
    _placed_on_the_pin(session / name)
