"""Trainee names, a trainee's progress across sessions in a real store, and the expert ghost's pose at a time."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from twinscope.app.station.ghost import ExpertGhost, ghost_trial
from twinscope.app.station.page import _Replay
from twinscope.app.station.progress import learning_curves_image, progress_markdown, record_expert_trial, trainee_progress
from twinscope.app.station.runner import StationSettings
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.trainees import NAME_RULE, TraineeNameError, known_trainees, name_key, trainee_name, trainee_trials
from twinscope.app.trials.trial import SERIES_COLUMNS
from twinscope.twin.rdt import RobotTwin
from twinscope.twin.scene import load_scene
from twinscope.twin.spatial import rotation_from_quat_wxyz

# ------------------------------------------------------------------------------ the name rule


@pytest.mark.parametrize("name", ["Ada", "Zoë Müller", "José-María", "O'Brien", "Dr. K. Ng", "李小龙", "Дарья", "हिन्दी", "R2 D2", "a" * 40])
def test_names_of_letters_of_any_script_digits_spaces_and_name_punctuation_are_taken(name: str) -> None:
    assert trainee_name(name) == name


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        ("", "empty"),
        ("   ", "empty"),
        ("a" * 41, "41 characters"),
        ("<script>", "'<'"),
        ("ann/bob", "'/'"),
        ("tab\there", "U+0009"),
        ("new\nline", "U+000A"),
        ("semi;colon", "';'"),
        ("emoji 🙂", "'🙂'"),
        ("Expert", "got 'Expert'"),
    ],
)
def test_odd_names_are_refused_with_the_rule(name: str, problem: str) -> None:
    with pytest.raises(TraineeNameError) as refused:
        trainee_name(name)
    assert str(refused.value).startswith(NAME_RULE)
    assert problem in str(refused.value)


def test_a_name_is_trimmed_and_is_the_same_trainee_in_any_case() -> None:
    assert trainee_name("  Ada Lovelace ") == "Ada Lovelace"
    assert name_key("ADA") == name_key("ada") == name_key(" Ada ")
    assert trainee_name("ada", known=("Bob", "Ada")) == "Ada"  # spelt as the earlier trainee
    assert trainee_name("e\u0301") == "\u00e9"  # NFC: the same letter however it was typed


def test_the_station_takes_a_persons_name_by_the_rule() -> None:
    assert StationSettings(operator="person", trainee=" Zoë ").trainee == "Zoë"
    with pytest.raises(TraineeNameError, match="letters"):
        StationSettings(operator="person", trainee="a<b")


# ------------------------------------------------------------------------------ progress across sessions


def _skills(pick: float, follow: float, place: float) -> dict[str, dict[str, float]]:
    return {
        name: {"duration_s": d, "force_sum": 1.0, "torque_sum": 0.1}
        for name, d in (("pick", pick), ("follow_path", follow), ("place", place))
    }


def _person_trial(store: TrialStore, session: int, name: str, *, benchmark: int, outcome: str, duration: float, **summary: Any) -> int:
    subjects = {s.name: s.subject_id for s in store.subjects(session)}
    subject = subjects.get(name) or store.add_subject(session, name, "test", {"operator": "person"})
    handle = store.begin_trial(
        session,
        subject,
        benchmark=benchmark,
        assist=True,
        trainee=name,
        seed=0,
        scene="dlr",
        trial_index=None,
        synthetic=False,
        columns=SERIES_COLUMNS,
    )
    handle.finish(outcome, {"operator": "person", "outcome": outcome, "duration_s": duration, **summary}, {})  # type: ignore[arg-type]
    return handle.trial_id


def test_a_trainees_trials_of_two_sessions_their_bests_and_curves(tmp_path: Path) -> None:
    with TrialStore.open(tmp_path) as store:
        first, second = store.create_session("serve one", "browser"), store.create_session("serve two", "browser")
        t1 = _person_trial(
            store, first, "Ada", benchmark=2, outcome="placed", duration=60.0, skills=_skills(20, 30, 10), path_deviation_rms_mm=4.0
        )
        other = _person_trial(
            store, first, "Bob", benchmark=2, outcome="placed", duration=10.0, skills=_skills(3, 4, 3), path_deviation_rms_mm=0.5
        )
        t2 = _person_trial(
            store, second, "ada", benchmark=2, outcome="placed", duration=45.0, skills=_skills(15, 20, 10), path_deviation_rms_mm=5.0
        )
        t3 = _person_trial(
            store, second, "Ada", benchmark=2, outcome="timeout", duration=30.0, skills=_skills(30, 0, 0), path_deviation_rms_mm=1.0
        )
        t4 = _person_trial(
            store, second, "Ada", benchmark=1, outcome="placed", duration=25.0, skills=_skills(15, 0, 10), path_deviation_rms_mm=None
        )
        assert known_trainees(store) == ("Ada", "Bob")  # "ada" is Ada
        assert [r.trial_id for r in trainee_trials(store, "ADA")] == [t1, t2, t3, t4]
    assert other not in (t1, t2, t3, t4)
    progress = trainee_progress(tmp_path, "ada")
    assert [t.trial_id for t in progress.trials] == [t1, t2, t3, t4]
    assert progress.sessions == (first, second)
    bests = {b.benchmark: b for b in progress.bests}
    fastest, lowest = bests[2].fastest, bests[2].lowest_deviation
    assert fastest is not None and fastest.trial_id == t2  # 45 s; Bob's 10 s is not Ada's, the 30 s timeout placed nothing
    assert lowest is not None and lowest.trial_id == t1  # 4 mm of the placed trials (the timeout's 1 mm does not count)
    fastest_1 = bests[1].fastest
    assert fastest_1 is not None and fastest_1.trial_id == t4 and bests[1].lowest_deviation is None
    assert math.isnan(progress.trials[2].skill_s["follow_path"])  # never reached
    assert set(progress.trials[3].skill_s) == {"pick", "place"}  # benchmark one has no follow_path
    text = progress_markdown(progress)
    assert f"4 trials in 2 sessions ({first}, {second})" in text
    assert f"45.0 s (trial {t2})" in text and f"4.00 mm (trial {t1})" in text
    assert "No stored expert trial" in text  # none in this store
    image = learning_curves_image(progress)
    assert image.ndim == 3 and image.shape[2] == 3 and image.shape[0] > 300  # two panels


# ------------------------------------------------------------------------------ the expert: stored, compared, ghost


@pytest.fixture(scope="module")
def expert_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    store = tmp_path_factory.mktemp("expert")
    return store, record_expert_trial(store, "dlr", 1, True)


def test_a_recorded_expert_trial_is_stored_synthetic_and_compared_with_the_last_trial(expert_store: tuple[Path, int]) -> None:
    store_dir, expert = expert_store
    with TrialStore.open(store_dir) as store:
        record = store.trial(expert)
        assert record.trainee == "expert" and record.synthetic and record.outcome == "placed"
        session = store.create_session("serve", "browser")
        mine = _person_trial(
            store, session, "Ada", benchmark=1, outcome="placed", duration=99.0, skills=_skills(50, 0, 40), path_deviation_rms_mm=None
        )
    assert ghost_trial(store_dir, "dlr", 1, True) == expert
    assert ghost_trial(store_dir, "dlr", 2, True) is None
    progress = trainee_progress(store_dir, "Ada")
    assert progress.expert is not None and progress.expert.trial_id == expert
    summary = record.summary or {}
    text = progress_markdown(progress)
    assert f"| time [s] | 99.0 | {summary['duration_s']:.1f} |" in text
    assert f"| pick [s] | 50.0 | {summary['skills']['pick']['duration_s']:.1f} |" in text
    assert f"trial {mine}" in text and "synthetic" in text


def test_the_ghost_follows_the_stored_tcp_at_the_trial_time(expert_store: tuple[Path, int]) -> None:
    store_dir, expert = expert_store
    with TrialStore.open(store_dir) as store:
        series = store.series(expert, ("t", "tcp_pose"))
    t, tcp = np.asarray(series["t"], dtype=float), np.asarray(series["tcp_pose"], dtype=float)
    ghost = ExpertGhost(_Replay(store_dir, expert))
    scene = load_scene("dlr")
    model = RobotTwin(scene).model
    data = model.createData()
    tcp_frame = model.getFrameId(scene.robot.tcp_frame)
    for when in (0.0, 0.37 * t[-1], 0.81 * t[-1], t[-1] + 30.0):
        pose = ghost.pose_at(when)
        row = min(len(t) - 1, int(np.argmax(t >= min(when, t[-1]) - 1e-12)))  # the first stored row at or after the time
        assert np.allclose(pose.T_world_tcp[:3, 3], tcp[row, :3])
        assert np.allclose(pose.T_world_tcp[:3, :3], rotation_from_quat_wxyz(tuple(tcp[row, 3:7])), atol=1e-6)
        pin.framesForwardKinematics(model, data, pose.q)  # the joints drawn put the instrument's TCP there
        assert np.linalg.norm(data.oMf[tcp_frame].translation - tcp[row, :3]) < 1e-3
    assert ghost.pose_at(t[-1] + 30.0).t == pytest.approx(t[-1])  # after the expert's end: where it finished
