"""Paper 001's per-skill metrics: accumulated fixture force/torque deviation and skill durations.

The published evaluation method (the logs' README): per sample, the Euclidean norms of the fixture
force and torque; a skill's accumulated deviation is the plain sum of those norms over the samples
whose SCT state belongs to the skill (so it depends on the sampling rate, about 122 Hz in the
logs); a skill's duration is the time spent in its states, each visit counted from its first to its
last sample. Which skill a state belongs to is read from the SCT files, so the recorded and the
simulated trials use one mapping.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from twinscope.app.analysis.dlr_logs import LoggedTrial
from twinscope.scope.sct import load_sct, sct_folder
from twinscope.twin.errors import AssetError

SKILLS = ("pick", "follow_path", "place")


@dataclass(frozen=True, kw_only=True)
class SkillMetrics:
    duration_s: float
    force_sum: float  # sum of per-sample |f| [N]
    torque_sum: float  # sum of per-sample |m| [N m]
    samples: int


@cache
def skill_of_state() -> dict[str, str]:
    """State name -> skill, from every SCT file shipped in assets/sct."""
    mapping: dict[str, str] = {}
    for path in sorted(sct_folder().glob("*.toml")):
        if path.name == "benchmarks.toml":
            continue
        sct = load_sct(path)
        for state, skill in sct.state_skills.items():
            if mapping.setdefault(state, skill) != skill:
                raise AssetError(f"{path.name}: state {state!r} belongs to two skills, {mapping[state]} and {skill}")
    return mapping


def accumulate(times: np.ndarray, states: list[str], force_norm: np.ndarray, torque_norm: np.ndarray) -> dict[str, SkillMetrics]:
    """Per-skill sums and durations over aligned samples (times [s], state names, norms)."""
    skills = skill_of_state()
    labels = np.array([skills.get(s, "") for s in states])
    out = {}
    for skill in SKILLS:
        in_skill = labels == skill
        duration = 0.0
        # Each visit of a state: from its first to its last sample.
        run_start = None
        for i, state in enumerate(states):
            if run_start is None or state != states[run_start]:
                if run_start is not None and labels[run_start] == skill:
                    duration += times[i - 1] - times[run_start]
                run_start = i
        if run_start is not None and labels[run_start] == skill:
            duration += times[len(states) - 1] - times[run_start]
        out[skill] = SkillMetrics(
            duration_s=float(duration),
            force_sum=float(force_norm[in_skill].sum()),
            torque_sum=float(torque_norm[in_skill].sum()),
            samples=int(in_skill.sum()),
        )
    return out


@dataclass(frozen=True, kw_only=True)
class HumanTrialMetrics:
    skills: dict[str, SkillMetrics]
    problems: tuple[str, ...]  # what was missing or cut, in words


def human_trial_metrics(trial: LoggedTrial) -> HumanTrialMetrics:
    """The published method on one logged trial; samples are aligned by index, as the method does."""
    problems = [f"{name}.p is truncated (whole records kept)" for name in trial.truncated]
    if not trial.has("sct_data"):
        return HumanTrialMetrics(skills={}, problems=(*problems, "no sct_data.p: no states, nothing to report"))
    times, states = trial.states()
    path_file = "fixture_forces_info2"
    if trial.benchmark == 2 and trial.folder_key.startswith("without") and trial.has("calculated_spline_forces_for_gripper_pos"):
        path_file = "calculated_spline_forces_for_gripper_pos"
    needed = ["fixture_forces_info1"] + ([path_file] if trial.benchmark == 2 else [])
    absent = [name for name in needed if not trial.has(name)]
    if absent:
        problems.append(f"missing {', '.join(n + '.p' for n in absent)}: deviations not computed (durations are)")
        skills = accumulate(times, states, np.zeros(len(states)), np.zeros(len(states)))
        skills = {
            k: SkillMetrics(duration_s=v.duration_s, force_sum=np.nan, torque_sum=np.nan, samples=v.samples) for k, v in skills.items()
        }
        return HumanTrialMetrics(skills=skills, problems=tuple(problems))

    wrench_main = trial.wrenches("fixture_forces_info1")[1]
    wrench_path = trial.wrenches(path_file)[1] if trial.benchmark == 2 else wrench_main
    n = min(len(states), len(wrench_main), len(wrench_path))
    if n < len(states) or n < len(wrench_main):
        problems.append(f"streams differ in length (aligned on the first {n} samples)")
    states = states[:n]
    times = times[:n]
    uses_path = np.array([("transition" in s or "grasped" in s) for s in states]) if trial.benchmark == 2 else np.zeros(n, bool)
    wrench = np.where(uses_path[:, None], wrench_path[:n], wrench_main[:n])
    force = np.linalg.norm(wrench[:, :3], axis=1)
    torque = np.linalg.norm(wrench[:, 3:6], axis=1)
    return HumanTrialMetrics(skills=accumulate(times, states, force, torque), problems=tuple(problems))
