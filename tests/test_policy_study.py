"""The policies protocol: plans refused with one message, rounds on the executor, each policy's proposals stored, resume."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest

from tests.test_project import _twinscope
from twinscope.app.analysis.policy_report import build_policy_report
from twinscope.app.trials.policy_study import BO_PARAMETERS, PATH_STIFFNESS, plan_policy_study
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.study import StudyError
from twinscope.twin.errors import UnknownNameError


def test_bad_plans_are_refused_with_one_message() -> None:
    with pytest.raises(
        UnknownNameError,
        match="unknown assistance policy name 'faded'; valid assistance policy names are: none, fixed, fading, bo, learned",
    ):
        plan_policy_study(subjects=2, seed=0, policies=("fixed", "faded"))
    with pytest.raises(StudyError, match="at least 3"):
        plan_policy_study(subjects=2, seed=0, trials=2)
    with pytest.raises(StudyError, match="each policy once"):
        plan_policy_study(subjects=2, seed=0, policies=("fixed", "fixed"))


def test_a_small_policy_study_stores_every_policys_proposals_and_resumes(tmp_path: Path) -> None:
    store = tmp_path / "store"
    command = [*_twinscope(), "study", "--protocol", "policies", "--subjects", "2", "--trials", "3", "--time-limit", "25",
               "--policies", "none,fixed,fading,bo,learned", "--workers", "2", "--store", str(store)]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr
    assert re.search(r"study session \d+ in .*: 30 trials of 2 subjects x 5 policies", done.stdout), done.stdout
    with TrialStore.open(store) as opened:
        (session,) = opened.sessions()
        summaries = [record.summary for record in opened.trials(session_id=session.session_id)]
    assert len(summaries) == 30 and all(s is not None for s in summaries)
    by = {(s["policy_name"], s["subject"], s["trial_index"]): s for s in summaries if s is not None}
    for (policy, subject, index), summary in by.items():
        assert summary["assist"] is (policy != "none" and index == 2), (policy, subject, index)
        assert summary["seed"] == by[("none", subject, index)]["seed"]  # the same trial seeds under every policy
    for subject in ("S01", "S02"):  # before any practice the subject is the same under every policy
        assert len({json.dumps(by[(policy, subject, 1)]["trainee_overrides"]) for policy in ("none", "fixed", "bo")}) == 1
    for subject in ("S01", "S02"):
        fading, bo, learned = by[("fading", subject, 2)], by[("bo", subject, 2)], by[("learned", subject, 2)]
        assert fading["policy"]["reason"] == "start" and fading["assistance_level"] == 1.0
        assert fading["fixture_overrides"][PATH_STIFFNESS] == 3000.0
        proposal = bo["policy"]["proposal"]
        assert proposal["reason"] == "initial design" and bo["fixture_overrides"] == proposal["values"]
        for key, (low, high) in BO_PARAMETERS.items():
            assert low <= proposal["values"][key] <= high
        assert bo["assistance_level"] == pytest.approx(proposal["values"][PATH_STIFFNESS] / 3000.0)
        assert learned["sct"] == "dlr_learned"
        assert 0.3 < learned["assistance_level"] < 0.8  # the learned stiffness averaged along the path: soft where people differ
        # the guidance hypothesis: practice under assistance counts less (guidance_transfer < 0) in the probe's parameters
        assert by[("fixed", subject, 3)]["trainee_overrides"] != by[("none", subject, 3)]["trainee_overrides"]
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert "(none run, 30 stored before)" in again.stdout, again.stdout
    report = build_policy_report(store, tmp_path / "report", session_id=session.session_id)
    assert [row.policy for row in report.rows] == ["none", "fixed", "fading", "bo", "learned"]
    page = report.html.read_text()
    assert "Synthetic." in page and "guidance_transfer = -0.25" in page
