"""Assistance policies compared on one synthetic cohort: `twinscope study --protocol policies`.

Every subject of the cohort (:func:`~twinscope.app.trials.study.draw_subject`) does the same
benchmark-two trials, with the same trial seeds, under each policy (:data:`POLICIES`): trial 1
unassisted (the baseline), trials 2 to T-1 under the policy, trial T unassisted (the probe the
policies are compared by: :data:`COMPARED_BY`). The policies:

- ``none``: never assisted;
- ``fixed``: the paper's fixtures, as the SCT set gives them;
- ``fading``: the attractive and path fixtures' stiffness times a gain that falls as the trainee's
  unassisted-equivalent deviation improves and rises when it worsens
  (:class:`~twinscope.app.trials.adaptation.FadingPolicy`);
- ``bo``: the fixture parameters of :data:`BO_PARAMETERS` proposed per trainee by Bayesian
  optimisation of :func:`~twinscope.app.trials.adaptation.trial_cost`
  (:class:`~twinscope.app.trials.adaptation.BayesianTuner`);
- ``learned``: the path fixture learned from demonstrations (the SCT set ``learned_sct``); its assistance
  level is its stiffness averaged along the path over the paper's (softer where the demonstrations differ).

A policy sees what an instructor could measure of the trials before (their summaries), never the
trainee model. The subjects learn after the cohort model, whose guidance hypothesis makes practice
under assistance of level a count 1 + guidance_transfer * a (an assumption: every report says so).

Adaptive policies need each trial's result before the next, so the study runs in rounds: trial k of
every subject under every policy at once, on the executor; each round is read back from the store.
A resumed study so rebuilds every policy's state from the stored trials, and nothing depends on the
number of workers.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from twinscope.app.trials.adaptation import BayesianTuner, FadingPolicy, FadingTrial, TunerSettings, trial_cost
from twinscope.app.trials.executor import Executor, RunResult, TrialJob, job_key
from twinscope.app.trials.store import TrialStore
from twinscope.app.trials.study import CohortModel, StudyError, SyntheticSubject, draw_subject, load_cohort, trial_seed
from twinscope.app.trials.trial import TrialSpec
from twinscope.fixtures.paths import SplineCurve
from twinscope.scope.sct import fixture_parameters, load_benchmark
from twinscope.twin.errors import UnknownNameError
from twinscope.twin.scene import load_scene

__all__ = ["BO_PARAMETERS", "COMPARED_BY", "POLICIES", "PolicyStudyPlan", "plan_policy_study", "run_policy_study"]

POLICIES = ("none", "fixed", "fading", "bo", "learned")
BENCHMARK = 2  # the path benchmark: every policy acts on its follow_path
COMPARED_BY = "path_deviation_rms_mm"  # of the last, unassisted trial
PATH_STIFFNESS = "follow_path.path_guide.stiffness"
# What BO tunes per trainee (paper 003 tunes a few user-specific parameters): the path's stiffness and the ring
# attractor's dead zone, in bounds inside their declared ranges.
BO_PARAMETERS = {PATH_STIFFNESS: (300.0, 4000.0), "pick.ring_attractor.td_af": (0.0, 0.01)}
BO_INITIAL = 3  # seeded design points before EI: a trainee has few trials (the tuner's own default, 2 d + 2, suits longer series)


@dataclass(frozen=True, kw_only=True)
class PolicyStudyPlan:
    seed: int
    trials: int  # per subject and policy
    policies: tuple[str, ...]
    subjects: tuple[SyntheticSubject, ...]
    cohort: CohortModel
    time_limit_s: float | None
    scene: str
    sct: str  # the SCT set of every policy but `learned`
    learned_sct: str
    gains: tuple[str, ...]  # the fixture parameters fading scales: the attractive and path fixtures' stiffness
    reference: dict[str, float]  # those parameters' values in the SCT set (gain 1)
    learned_assistance: (
        float  # the learned path fixture's mean stiffness along s over the SCT set's path stiffness (nan: no learned policy)
    )

    def head(self) -> dict[str, Any]:
        """What identifies the study (its run key)."""
        return {
            "protocol": "policies",
            "seed": self.seed,
            "trials": self.trials,
            "policies": list(self.policies),
            "subjects": len(self.subjects),
            "cohort": self.cohort.as_table(),
            "time_limit_s": self.time_limit_s,
            "scene": self.scene,
            "sct": self.sct,
            "learned_sct": self.learned_sct,
        }


def plan_policy_study(
    *,
    subjects: int,
    seed: int,
    trials: int = 6,
    policies: Sequence[str] = POLICIES,
    time_limit_s: float | None = None,
    scene: str = "dlr",
    sct: str | None = None,
    learned_sct: str = "dlr_learned",
    cohort: CohortModel | None = None,
) -> PolicyStudyPlan:
    """The study's subjects and set-up, every name and number checked; its trials are made round by round when it runs."""
    for policy in policies:
        if policy not in POLICIES:
            raise UnknownNameError("assistance policy name", policy, POLICIES)
    if len(set(policies)) != len(policies) or not policies:
        raise StudyError(f"--policies must name each policy once, at least one; got {', '.join(policies) or 'none'}")
    if isinstance(subjects, bool) or not isinstance(subjects, int) or subjects < 1:
        raise StudyError(f"--subjects must be a positive integer, got {subjects!r}")
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 3:
        raise StudyError(f"--trials must be at least 3 (a baseline, one under the policy, the probe), got {trials!r}")
    cohort = cohort or load_cohort()
    sct_set = str(sct if sct is not None else load_scene(scene).info.sct)
    parameters = fixture_parameters(sct_set, BENCHMARK)
    BayesianTuner(parameters, BO_PARAMETERS, np.random.default_rng(0))  # the bounds checked against the SCT set's parameters
    learned_assistance = _learned_assistance(learned_sct, parameters[PATH_STIFFNESS].value) if "learned" in policies else math.nan
    benchmark = load_benchmark(BENCHMARK, sct_set)
    gains = tuple(
        f"{one.name}.{name}.stiffness"
        for one in benchmark.sequence
        for name, spec in one.fixtures.items()
        if spec.kind in ("attractive", "path")
    )
    return PolicyStudyPlan(
        seed=seed,
        trials=trials,
        policies=tuple(policies),
        subjects=tuple(draw_subject(i, seed, cohort) for i in range(subjects)),
        cohort=cohort,
        time_limit_s=time_limit_s,
        scene=scene,
        sct=sct_set,
        learned_sct=learned_sct,
        gains=gains,
        reference={key: parameters[key].value for key in gains},
        learned_assistance=learned_assistance,
    )


def _learned_assistance(learned_sct: str, reference_stiffness: float) -> float:
    """The assistance level of the learned policy: its path fixture's stiffness averaged along s, over the paper's."""
    (spec,) = [spec for spec in load_benchmark(BENCHMARK, learned_sct).sct("follow_path").fixtures.values() if spec.kind == "path"]
    if spec.learned is None:
        raise StudyError(f"the learned policy's SCT set {learned_sct} has no path fixture on a learned path (anchor learned_path)")
    stiffness = np.asarray(spec.learned.stiffness)
    breaks = np.asarray(SplineCurve(waypoints=spec.learned.points).breaks)
    peak = float(spec.parameters.get("stiffness", stiffness.max()))
    return float(np.trapezoid(stiffness / stiffness.max(), breaks)) * peak / reference_stiffness


# --- one trial of a chain (a subject under a policy), from the chain's trials before -----------------------


@dataclass(frozen=True, kw_only=True)
class _NextTrial:
    spec: TrialSpec
    assistance: float  # its assistance level (LEARNING_MODEL's a)
    policy_state: dict[str, Any]  # what the policy proposed and why, stored with the trial


def _next_trial(
    plan: PolicyStudyPlan, policy: str, subject: SyntheticSubject, index: int, before: Sequence[Mapping[str, Any]]
) -> _NextTrial:
    """Trial `index` (1-based) of `subject` under `policy`, given the summaries of its trials 1..index-1."""
    practice = sum(plan.cohort.practice_of(float(summary["assistance_level"])) for summary in before)
    spec = TrialSpec(
        benchmark=BENCHMARK,
        assist=False,
        trainee=subject.preset,
        seed=trial_seed(plan.seed, subject.index, BENCHMARK, index),
        time_limit_s=plan.time_limit_s,
        trainee_overrides=plan.cohort.trainee_overrides(subject, practice),
        scene=plan.scene,
        sct=plan.sct,
    )
    if policy == "none" or index in (1, plan.trials):
        return _NextTrial(spec=spec, assistance=0.0, policy_state={"phase": "unassisted"})
    assisted = [summary for summary in before if summary["assist"]]
    if policy == "fixed":
        return _NextTrial(spec=replace(spec, assist=True), assistance=1.0, policy_state={"phase": "fixed"})
    if policy == "learned":
        return _NextTrial(
            spec=replace(spec, assist=True, sct=plan.learned_sct), assistance=plan.learned_assistance, policy_state={"phase": "learned"}
        )
    if policy == "fading":
        step = FadingPolicy().next_gain([FadingTrial.of(float(summary["policy"]["gain"]), summary) for summary in assisted])
        overrides = {key: step.gain * plan.reference[key] for key in plan.gains}
        return _NextTrial(
            spec=replace(spec, assist=True, fixture_overrides=overrides),
            assistance=step.gain,
            policy_state={"phase": "fading", **step.as_dict()},
        )
    tuner = _tuner(plan, subject)
    for summary in assisted:
        tuner.observe({key: summary["fixture_overrides"][key] for key in BO_PARAMETERS}, trial_cost(summary))
    proposal = tuner.propose()
    return _NextTrial(
        spec=replace(spec, assist=True, fixture_overrides=proposal.values),
        assistance=proposal.values[PATH_STIFFNESS] / plan.reference[PATH_STIFFNESS],
        policy_state={"phase": "bo", "proposal": proposal.as_dict(), "model": tuner.as_table()},
    )


def _tuner(plan: PolicyStudyPlan, subject: SyntheticSubject) -> BayesianTuner:
    """The subject's tuner, before any observation (its seed from the study's and the subject's)."""
    rng = np.random.default_rng(np.random.SeedSequence([plan.seed, 2, subject.index]))
    return BayesianTuner(fixture_parameters(plan.sct, BENCHMARK), BO_PARAMETERS, rng, settings=TunerSettings(n_initial=BO_INITIAL))


# --- running ------------------------------------------------------------------------------------------


def _chain_name(subject: SyntheticSubject, policy: str) -> str:
    return f"{subject.name} {policy}"


def run_policy_study(plan: PolicyStudyPlan, store_folder: Path, executor: Executor, *, progress: TextIO | None = None) -> RunResult:
    """Run the study round by round into its session of the store (found by the plan's key, else new); the same call resumes it."""
    run_key = "policies-" + hashlib.sha256(json.dumps(plan.head(), sort_keys=True, default=str).encode()).hexdigest()[:40]
    chains = [(subject, policy) for policy in plan.policies for subject in plan.subjects]
    with TrialStore.open(store_folder) as store:
        session_id = store.session_of_run(run_key)
        if session_id is None:
            session_id = store.create_session(
                f"study policies: {len(plan.subjects)} subjects x {len(plan.policies)} policies, seed {plan.seed}", "simulated",
                run_key=run_key, spec=plan.head(),
            )  # fmt: skip
        subject_ids = {}
        for subject, policy in chains:
            name = _chain_name(subject, policy)
            known = store.subject_id(session_id, name)
            table = {
                "protocol": "policies",
                "policy": policy,
                "study_seed": plan.seed,
                **subject.as_table(),
                "cohort_model": plan.cohort.as_table(),
            }
            subject_ids[name] = known if known is not None else store.add_subject(session_id, name, None, table)
        rounds: list[RunResult] = []
        broken: list[str] = []
        for index in range(1, plan.trials + 1):
            done = _final_summaries(store, session_id)
            jobs = []
            for subject, policy in chains:
                name = _chain_name(subject, policy)
                before = [done.get((name, i)) for i in range(1, index)]
                if any(summary is None for summary in before):  # an earlier trial failed: the policy has no history to go on
                    broken.append(name)
                    continue
                nxt = _next_trial(plan, policy, subject, index, before)  # type: ignore[arg-type]
                jobs.append(
                    TrialJob(
                        key=job_key(run_key, nxt.spec, subject=name, trial_index=index),
                        spec=nxt.spec,
                        subject=name,
                        trial_index=index,
                        extra={
                            "subject": subject.name,
                            "policy_name": policy,
                            "trial_index": index,
                            "assistance_level": nxt.assistance,
                            "policy": nxt.policy_state,
                            "trainee_overrides": dict(nxt.spec.trainee_overrides),
                        },
                    )
                )
            if progress is not None:
                print(f"round {index} of {plan.trials}: {len(jobs)} trials", file=progress, flush=True)
            result = executor.run(jobs, store, session_id, subject_ids=subject_ids, progress=progress)
            rounds.append(result)
            if result.stopped is not None:
                later = len(chains) * (plan.trials - index)
                rounds.append(
                    replace(result, trials=later, skipped=0, outcomes={}, failed=(), not_started=later, aborted_by_stop=0, results=())
                )
                break
        return _merged(session_id, rounds, broken)


def _final_summaries(store: TrialStore, session_id: int) -> dict[tuple[str, int], dict[str, Any]]:
    """(chain name, trial index) -> the summary of its final trial."""
    final: dict[tuple[str, int], dict[str, Any]] = {}
    for record in store.trials(session_id=session_id):
        if (
            record.summary is not None
            and record.outcome != "aborted"
            and record.subject_name is not None
            and record.trial_index is not None
        ):
            final[(record.subject_name, record.trial_index)] = record.summary
    return final


def _merged(session_id: int, rounds: Sequence[RunResult], broken: Sequence[str]) -> RunResult:
    outcomes: dict[str, int] = {}
    for result in rounds:
        for outcome, count in result.outcomes.items():
            outcomes[outcome] = outcomes.get(outcome, 0) + count
    stopped = next((result.stopped for result in rounds if result.stopped is not None), None)
    failed = tuple(f for result in rounds for f in result.failed) + tuple(
        f"{name}: not run, an earlier trial of its policy failed" for name in sorted(set(broken))
    )
    return RunResult(
        session_id=session_id,
        trials=sum(result.trials for result in rounds),
        skipped=sum(result.skipped for result in rounds),
        outcomes=outcomes,
        failed=failed,
        duplicates=sum(result.duplicates for result in rounds),
        wall_time_s=sum(result.wall_time_s for result in rounds),
        stopped=stopped,
        aborted_by_stop=sum(result.aborted_by_stop for result in rounds),
        not_started=sum(result.not_started for result in rounds),
        results=tuple(r for result in rounds for r in result.results),
    )
