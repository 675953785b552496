"""Assistance adapted to one trainee: the cost of a trial, fading gains, Bayesian optimisation of fixture parameters.

The policies see what an instructor could measure of each finished trial, never SCOPE's state, the
fixtures' internals or the trainee model: the fixture numbers the trial ran with and its summary
(:meth:`~twinscope.app.trials.trial.TrialLoop.summary`: ``duration_s``, ``workload``, ``success``,
``path_deviation_rms_mm``). Everything they decide is plain data to store with the trial.

- :func:`trial_cost` scores a trial: J = w_dev d / d_ref + w_time T / T_ref + w_workload W / 20, plus a
  penalty when it was not placed (:class:`CostWeights`, :data:`COST_MODEL`).
- :class:`FadingPolicy` gives the gain factor of the next trial from the trainee's history
  (:class:`FadingRule`, :data:`FADING_RULE`); the study multiplies the attractive fixtures' stiffness by it.
- :class:`BayesianTuner` tunes named fixture parameters (``"<sct>.<fixture>.<param>"``, as in
  :func:`~twinscope.scope.sct.fixture_parameters`) per trainee with a Gaussian process and expected
  improvement (paper 003): :meth:`~BayesianTuner.propose`, then :meth:`~BayesianTuner.observe` the
  trial's cost; :meth:`~BayesianTuner.as_table` is the model as JSON-able data.

Rules, defaults and what is stored: docs/guide.md#adaptation; evidence: docs/calibration.md#adaptation.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from scipy import optimize, stats
from scipy.stats import qmc
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
from threadpoolctl import threadpool_limits

from twinscope.scope.sct import FixtureParameter
from twinscope.twin.config import check_ranges, did_you_mean, parameter
from twinscope.twin.errors import ParameterError, UnknownNameError

__all__ = [
    "COST_MODEL",
    "FADING_RULE",
    "MAX_TUNED_PARAMETERS",
    "BayesianTuner",
    "CostWeights",
    "FadingPolicy",
    "FadingRule",
    "FadingStep",
    "FadingTrial",
    "Incumbent",
    "Proposal",
    "TunerSettings",
    "trial_cost",
]

WORKLOAD_MAX = 20.0  # the top of the workload rating's scale (the Overall Workload Scale, 0-20)
MAX_TUNED_PARAMETERS = 4  # BO on at most 4 parameters (references note, section 3)

COST_MODEL = (
    "J = w_dev * path_deviation_rms_mm / deviation_ref_mm + w_time * duration_s / time_ref_s + w_workload * workload / 20, "
    "+ unplaced_penalty when the trial was not placed; a trial without path samples (never in follow_path) adds no deviation term"
)
FADING_RULE = (
    "e_k = d_k / (1 - reliance * g_k) (d_k: path_deviation_rms_mm of trial k, g_k: its gain); r_k = e_k / EMA_{k-1}(e), "
    "EMA_k = (1 - smoothing) EMA_{k-1} + smoothing e_k, EMA_1 = e_1; next gain = g_k * (1 - step) if r_k < 1 - band, "
    "g_k * (1 + step) if r_k > 1 + band, else g_k; clipped to [gain_low, gain_high]; start_gain before any trial; "
    "a trial without path samples leaves gain and EMA as they were"
)


_DEVIATION = "path_deviation_rms_mm"  # the TCP's rms distance from the path fixture's curve while it acts [mm]; None: none
_SUMMARY_KEYS = (_DEVIATION, "duration_s", "workload", "success")  # what trial_cost reads of a summary


def _summary_number(summary: Mapping[str, Any], key: str) -> float:
    """summary[key] as a finite number >= 0, or one ParameterError naming the key."""
    if key not in summary:
        raise ParameterError(f"trial summary has no {key!r}; trial_cost reads {', '.join(_SUMMARY_KEYS)}")
    value = summary[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0.0:
        raise ParameterError(f"trial summary {key!r} must be a finite number >= 0{' or None' if key == _DEVIATION else ''}, got {value!r}")
    return float(value)


def _path_deviation(summary: Mapping[str, Any]) -> float | None:
    """The summary's path deviation [mm]; None: the trial had no follow_path samples."""
    if summary.get(_DEVIATION, 0.0) is None:
        return None
    return _summary_number(summary, _DEVIATION)


# --- the cost of a trial ---------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class CostWeights:
    """The weights and reference scales of :func:`trial_cost` (:data:`COST_MODEL`); stored with every proposal.

    The defaults are assumptions (docs/calibration.md#adaptation): equal weights; the references are the
    logged people's typical unassisted benchmark-two figures, so a typical trial's terms are about 1.
    """

    deviation: float = parameter("-", 0.0, default=1.0)  # w_dev
    time: float = parameter("-", 0.0, default=1.0)  # w_time
    workload: float = parameter("-", 0.0, default=1.0)  # w_workload
    deviation_ref_mm: float = parameter("mm", 0.0, low_open=True, default=4.0)  # d_ref [mm]
    time_ref_s: float = parameter("s", 0.0, low_open=True, default=40.0)  # T_ref [s]
    unplaced_penalty: float = parameter("-", 0.0, default=2.0)  # added when the ring was not placed

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.deviation + self.time + self.workload <= 0.0:
            raise ParameterError("deviation, time and workload weights are all 0: the cost would say nothing", owner="CostWeights")


def trial_cost(summary: Mapping[str, Any], weights: CostWeights | None = None) -> float:
    """The cost J of a finished trial from its summary (:data:`COST_MODEL`); lower is better.

    Reads ``path_deviation_rms_mm`` [mm] (None: the trial had no follow_path samples), ``duration_s`` [s],
    ``workload`` (0-20) and ``success``; a missing key or a bad value gives one ParameterError. A placed
    trial without path samples (a benchmark without a path) needs the deviation weight 0.
    """
    w = CostWeights() if weights is None else weights
    deviation = _path_deviation(summary)
    duration = _summary_number(summary, "duration_s")
    workload = _summary_number(summary, "workload")
    success = summary.get("success")
    if not isinstance(success, bool):
        raise ParameterError(f"trial summary 'success' must be true or false, got {success!r}; trial_cost reads {', '.join(_SUMMARY_KEYS)}")
    if deviation is None and success and w.deviation > 0.0:
        raise ParameterError(
            "a placed trial without path samples (path_deviation_rms_mm None: no follow_path state) has no deviation to weigh; "
            "use CostWeights(deviation=0.0) for a benchmark without a path"
        )
    cost = w.time * duration / w.time_ref_s + w.workload * workload / WORKLOAD_MAX
    if deviation is not None:
        cost += w.deviation * deviation / w.deviation_ref_mm
    return cost if success else cost + w.unplaced_penalty


# --- fading assistance -----------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FadingRule:
    """The parameters of :class:`FadingPolicy` (:data:`FADING_RULE`); the defaults are assumptions (docs/calibration.md#adaptation).

    Gains are factors on the file's attractive stiffness, so at most 1: every stiffness stays within its
    declared range, and ``reliance * gain`` <= 0.9 keeps the correction finite.
    """

    start_gain: float = parameter("-", 0.0, 1.0, low_open=True, default=1.0)  # 1.0: the paper's fixed fixtures
    gain_low: float = parameter("-", 0.0, 1.0, low_open=True, default=0.2)
    gain_high: float = parameter("-", 0.0, 1.0, low_open=True, default=1.0)
    step: float = parameter("-", 0.0, 0.5, low_open=True, default=0.15)  # relative change of the gain in one trial
    band: float = parameter("-", 0.0, 0.5, default=0.10)  # dead band on e_k / EMA for trial-to-trial noise
    smoothing: float = parameter("-", 0.0, 1.0, low_open=True, default=0.3)  # the EMA's weight of the newest error
    # rho: the fraction of the path deviation the full fixture removes: 0.37-0.63, median 0.61, over six paired
    # scripted trials of the twin (docs/calibration.md#adaptation); negative would mean it pulls off the path
    reliance: float = parameter("-", -1.0, 0.9, default=0.6)

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.gain_low < self.gain_high:
            raise ParameterError(f"gain_low {self.gain_low!r} must be below gain_high {self.gain_high!r}", owner="FadingRule")
        if not self.gain_low <= self.start_gain <= self.gain_high:
            raise ParameterError(
                f"start_gain {self.start_gain!r} must lie in [gain_low, gain_high] = [{self.gain_low!r}, {self.gain_high!r}]",
                owner="FadingRule",
            )


@dataclass(frozen=True, kw_only=True)
class FadingTrial:
    """What the fading policy knows of one finished trial: the gain it ran with and its path deviation."""

    gain: float  # the gain factor the trial had
    deviation_mm: float | None  # its path_deviation_rms_mm [mm]; None: no follow_path samples

    @classmethod
    def of(cls, gain: float, summary: Mapping[str, Any]) -> FadingTrial:
        """The trial of a summary (its ``path_deviation_rms_mm``) that ran with `gain`."""
        return cls(gain=gain, deviation_mm=_path_deviation(summary))


FadingReason = Literal["start", "improved", "worsened", "steady", "no path samples"]


@dataclass(frozen=True, kw_only=True)
class FadingStep:
    """The policy's decision after a history: the next trial's gain and why (stored with that trial)."""

    gain: float  # the gain factor of the next trial
    reason: FadingReason
    unassisted_error_mm: float | None  # e_k of the last trial [mm]
    reference_mm: float | None  # EMA of the e's before it [mm]
    rule: FadingRule

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "formula": FADING_RULE}


class FadingPolicy:
    """Assist-as-needed with a forgetting of reliance: the gain falls while the trainee's unassisted-equivalent
    error improves on its recent average, rises when it worsens, and stays inside the dead band (:data:`FADING_RULE`).

    Stateless: :meth:`next_gain` reads the whole history, so a resumed study gets the same gains from its store.
    """

    def __init__(self, rule: FadingRule | None = None) -> None:
        self.rule = FadingRule() if rule is None else rule

    def unassisted_error(self, trial: FadingTrial) -> float | None:
        """e = d / (1 - reliance * gain) [mm]: the deviation the trainee would have had without the fixture."""
        if trial.deviation_mm is None:
            return None
        return trial.deviation_mm / (1.0 - self.rule.reliance * trial.gain)

    def next_gain(self, history: Sequence[FadingTrial]) -> FadingStep:
        """The gain of the trial after `history` (the trainee's finished trials, oldest first)."""
        rule = self.rule
        for trial in history:
            if not (isinstance(trial.gain, (int, float)) and rule.gain_low - 1e-12 <= trial.gain <= rule.gain_high + 1e-12):
                raise ParameterError(
                    f"a trial's gain must lie in [{rule.gain_low!r}, {rule.gain_high!r}], got {trial.gain!r}", owner="FadingPolicy"
                )
        step = FadingStep(gain=rule.start_gain, reason="start", unassisted_error_mm=None, reference_mm=None, rule=rule)
        ema: float | None = None
        for trial in history:
            error = self.unassisted_error(trial)
            if error is None:
                step = FadingStep(gain=trial.gain, reason="no path samples", unassisted_error_mm=None, reference_mm=ema, rule=rule)
                continue
            reason: FadingReason
            if ema is None or ema <= 0.0:
                factor, reason = 1.0, "steady"
            elif error < (1.0 - rule.band) * ema:
                factor, reason = 1.0 - rule.step, "improved"
            elif error > (1.0 + rule.band) * ema:
                factor, reason = 1.0 + rule.step, "worsened"
            else:
                factor, reason = 1.0, "steady"
            gain = min(max(trial.gain * factor, rule.gain_low), rule.gain_high)
            step = FadingStep(gain=gain, reason=reason, unassisted_error_mm=error, reference_mm=ema, rule=rule)
            ema = error if ema is None else (1.0 - rule.smoothing) * ema + rule.smoothing * error
        return step


# --- Bayesian optimisation -------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class TunerSettings:
    """How :class:`BayesianTuner` searches; stored in its table."""

    n_initial: int | None = None  # >= 2 seeded scrambled-Halton points before EI; None: 2 d + 2 (6 for two parameters)
    n_candidates: int = 2000  # random points EI is evaluated at
    n_polish: int = 2  # the best candidates polished by L-BFGS-B
    n_restarts: int = 2  # restarts of the GP's hyperparameter fit
    xi: float = parameter("-", 0.0, default=0.01)  # EI's exploration margin [cost units]

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("n_initial", "n_candidates", "n_polish", "n_restarts"):
            value = getattr(self, name)
            least = {"n_initial": 2, "n_restarts": 0}.get(name, 1)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < least):
                raise ParameterError(f"must be an integer >= {least}, got {value!r}", owner="TunerSettings", field=name)


ProposalReason = Literal["initial design", "expected improvement"]


@dataclass(frozen=True, kw_only=True)
class Proposal:
    """The fixture numbers for a trainee's next trial (``values``: usable as the trial's fixture overrides)."""

    index: int  # observations before it: the proposal for the trainee's trial index + 1
    values: dict[str, float]  # "<sct>.<fixture>.<param>" -> value [its unit]
    reason: ProposalReason
    expected_improvement: float | None  # EI at the point [cost units]; None for the initial design
    weights: CostWeights  # the cost the tuner minimises

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "cost_model": COST_MODEL}


@dataclass(frozen=True, kw_only=True)
class Incumbent:
    """The best trial so far: the observed point with the lowest posterior mean (costs are noisy)."""

    values: dict[str, float]
    posterior_mean: float  # the GP's mean cost there (the observed cost before a GP is fitted)
    cost: float  # the cost observed there


@dataclass(frozen=True, kw_only=True)
class _Tuned:
    key: str
    low: float
    high: float
    unit: str


@dataclass(frozen=True)
class _Fit:
    gp: GaussianProcessRegressor
    incumbent: int  # index of the observation with the lowest posterior mean
    mean_at_observed: np.ndarray


class BayesianTuner:
    """GP + expected improvement over named fixture parameters, for one trainee (paper 003; references note section 3).

    `parameters` are the benchmark's fixture parameters (:func:`~twinscope.scope.sct.fixture_parameters`),
    `bounds` the ones to tune with their search range [unit], inside the declared range. Inputs are
    normalised to [0, 1]. The first ``n_initial`` proposals are a scrambled Halton design seeded from `rng`; then
    a GP (ConstantKernel * Matern(nu=2.5, one length scale per parameter) + WhiteKernel, normalize_y) on
    the observations, and the point of largest EI for minimisation, the incumbent being the best posterior
    mean at the observed points. Every proposal is a function of the seed drawn from `rng` at construction
    and the observations, so the same observations give the same next proposal (:meth:`from_observations`).
    """

    def __init__(
        self,
        parameters: Mapping[str, FixtureParameter],
        bounds: Mapping[str, tuple[float, float]],
        rng: np.random.Generator,
        *,
        weights: CostWeights | None = None,
        settings: TunerSettings | None = None,
    ) -> None:
        self.tuned = _check_bounds(parameters, bounds)
        self.weights = CostWeights() if weights is None else weights
        self.settings = TunerSettings() if settings is None else settings
        dims = len(self.tuned)
        self.n_initial = self.settings.n_initial if self.settings.n_initial is not None else 2 * dims + 2
        self.seed = int(rng.integers(0, 2**62))
        self._design = qmc.Halton(d=dims, scramble=True, rng=np.random.default_rng([self.seed, 0])).random(self.n_initial)
        self._observed: list[dict[str, float]] = []  # as given, so a stored table observes the same numbers again
        self._x: list[np.ndarray] = []  # the same points, normalised
        self._y: list[float] = []
        self._fit_cache: tuple[int, _Fit] | None = None

    @classmethod
    def from_observations(
        cls,
        parameters: Mapping[str, FixtureParameter],
        bounds: Mapping[str, tuple[float, float]],
        rng: np.random.Generator,
        observations: Iterable[Mapping[str, Any]],
        *,
        weights: CostWeights | None = None,
        settings: TunerSettings | None = None,
    ) -> BayesianTuner:
        """The tuner with stored observations (``as_table()["observations"]``: ``{"values": {...}, "cost": c}``) observed again.

        With `rng` seeded as the first time, it proposes what the original would have proposed next.
        """
        tuner = cls(parameters, bounds, rng, weights=weights, settings=settings)
        for observation in observations:
            tuner.observe(observation["values"], observation["cost"])
        return tuner

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(t.key for t in self.tuned)

    def _values(self, x: np.ndarray) -> dict[str, float]:
        return {t.key: float(np.clip(t.low + xi * (t.high - t.low), t.low, t.high)) for t, xi in zip(self.tuned, x, strict=True)}

    def observe(self, values: Mapping[str, float], cost: float) -> None:
        """Add a finished trial: the tuned values it ran with (in bounds) and its cost (:func:`trial_cost`)."""
        if set(values) != set(self.keys):
            raise ParameterError(
                f"observed values must give exactly the tuned parameters {', '.join(self.keys)}; got {', '.join(map(str, values)) or 'none'}",
                owner="BayesianTuner",
            )
        x = []
        for t in self.tuned:
            value = values[t.key]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not t.low <= value <= t.high:
                raise ParameterError(
                    f"observed {t.key!r} must be a number in the bounds [{t.low!r}, {t.high!r}] {t.unit}, got {value!r}",
                    owner="BayesianTuner",
                )
            x.append((value - t.low) / (t.high - t.low))
        if isinstance(cost, bool) or not isinstance(cost, (int, float)) or not math.isfinite(cost):
            raise ParameterError(f"observed cost must be a finite number, got {cost!r}", owner="BayesianTuner")
        self._observed.append({key: float(values[key]) for key in self.keys})
        self._x.append(np.asarray(x, dtype=float))
        self._y.append(float(cost))

    def _fit(self) -> _Fit | None:
        """The GP on the observations so far (None before two), cached per observation count."""
        count = len(self._y)
        if count < 2:
            return None
        if self._fit_cache is not None and self._fit_cache[0] == count:
            return self._fit_cache[1]
        dims = len(self.tuned)
        kernel = ConstantKernel(1.0, (1e-2, 1e2)) * Matern(
            length_scale=np.full(dims, 0.5), length_scale_bounds=(0.05, 5.0), nu=2.5
        ) + WhiteKernel(noise_level=0.05, noise_level_bounds=(1e-4, 1.0))
        random_state = int(np.random.default_rng([self.seed, 1, count]).integers(0, 2**31))
        gp = GaussianProcessRegressor(
            kernel=kernel, normalize_y=True, n_restarts_optimizer=self.settings.n_restarts, random_state=random_state
        )
        x = np.vstack(self._x)
        with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
            # A length scale at its bound (a flat direction) is a valid fit; as_table records the hyperparameters.
            warnings.simplefilter("ignore", ConvergenceWarning)
            gp.fit(x, np.asarray(self._y))
            mean = np.asarray(gp.predict(x))
        fit = _Fit(gp=gp, incumbent=int(np.argmin(mean)), mean_at_observed=mean)
        self._fit_cache = (count, fit)
        return fit

    def _expected_improvement(self, fit: _Fit, x: np.ndarray) -> np.ndarray:
        """EI for minimisation at normalised points x (n, d), on the latent cost (the fitted noise taken out of the spread)."""
        mean, std = fit.gp.predict(np.atleast_2d(x), return_std=True)
        noise = fit.gp.kernel_.k2.noise_level * float(fit.gp._y_train_std) ** 2
        sigma = np.sqrt(np.maximum(np.asarray(std) ** 2 - noise, 1e-18))
        improvement = float(fit.mean_at_observed[fit.incumbent]) - np.asarray(mean) - self.settings.xi
        z = improvement / sigma
        return np.asarray(improvement * stats.norm.cdf(z) + sigma * stats.norm.pdf(z))

    def propose(self) -> Proposal:
        """The next trial's values: the initial design's next point, then the point of largest EI (clipped into the bounds)."""
        count = len(self._y)
        fit = self._fit() if count >= self.n_initial else None
        if fit is None:
            point = self._design[count]
            return Proposal(
                index=count, values=self._values(point), reason="initial design", expected_improvement=None, weights=self.weights
            )
        # Matrices of a few dozen rows: one BLAS thread is fastest, and studies run trials in parallel beside it.
        with threadpool_limits(limits=1, user_api="blas"):
            best_x, best_ei = self._maximise_ei(fit, np.random.default_rng([self.seed, 2, count]))
        return Proposal(
            index=count, values=self._values(best_x), reason="expected improvement", expected_improvement=best_ei, weights=self.weights
        )

    def _maximise_ei(self, fit: _Fit, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """The point of largest EI among random candidates, the best few polished by L-BFGS-B, and its EI."""
        dims = len(self.tuned)
        candidates = rng.random((self.settings.n_candidates, dims))
        ei = self._expected_improvement(fit, candidates)
        best_x, best_ei = candidates[int(np.argmax(ei))], float(np.max(ei))
        for start in candidates[np.argsort(ei)[::-1][: self.settings.n_polish]]:
            result = optimize.minimize(
                lambda x: -float(self._expected_improvement(fit, x)[0]), start, method="L-BFGS-B", bounds=[(0.0, 1.0)] * dims
            )
            x = np.clip(result.x, 0.0, 1.0)
            value = float(self._expected_improvement(fit, x)[0])
            if value > best_ei:
                best_x, best_ei = x, value
        return best_x, best_ei

    def best(self) -> Incumbent | None:
        """The incumbent: the observed point of lowest posterior mean (lowest cost before a GP); None before any observation."""
        if not self._y:
            return None
        fit = self._fit()
        if fit is None:
            return Incumbent(values=dict(self._observed[0]), posterior_mean=self._y[0], cost=self._y[0])
        i = fit.incumbent
        return Incumbent(values=dict(self._observed[i]), posterior_mean=float(fit.mean_at_observed[i]), cost=self._y[i])

    def as_table(self) -> dict[str, Any]:
        """The model as plain JSON-able data, to store with the trials: search space, observations, fitted kernel, incumbent."""
        fit = self._fit()
        kernel: dict[str, Any] | None = None
        if fit is not None:
            fitted = fit.gp.kernel_
            kernel = {
                "text": str(fitted),
                "constant": float(fitted.k1.k1.constant_value),
                "length_scales": dict(zip(self.keys, map(float, np.atleast_1d(fitted.k1.k2.length_scale)), strict=True)),
                "noise_level": float(fitted.k2.noise_level),
                "units": "length scales in normalised inputs [0, 1]; constant and noise level in units of the standardised costs",
                "log_marginal_likelihood": float(fit.gp.log_marginal_likelihood_value_),
            }
        incumbent = self.best()
        return {
            "method": "GP (ConstantKernel * Matern(nu=2.5, per-parameter length scales) + WhiteKernel, normalize_y) and expected "
            "improvement for minimisation; incumbent: the best posterior mean at the observed points",
            "seed": self.seed,
            "parameters": [asdict(t) for t in self.tuned],
            "n_initial": self.n_initial,
            "settings": asdict(self.settings),
            "weights": asdict(self.weights),
            "cost_model": COST_MODEL,
            "observations": [{"values": dict(values), "cost": y} for values, y in zip(self._observed, self._y, strict=True)],
            "kernel": kernel,
            "incumbent": None if incumbent is None else asdict(incumbent),
        }


def _check_bounds(parameters: Mapping[str, FixtureParameter], bounds: Mapping[str, tuple[float, float]]) -> tuple[_Tuned, ...]:
    """The tuned parameters in the order given, or one error naming the bad one, its declared range and the valid names."""
    if not 1 <= len(bounds) <= MAX_TUNED_PARAMETERS:
        raise ParameterError(
            f"tune 1 to {MAX_TUNED_PARAMETERS} fixture parameters, got {len(bounds)}", owner="BayesianTuner", field="bounds"
        )
    tuned = []
    for key, bound in bounds.items():
        if key not in parameters:
            raise UnknownNameError(
                "fixture parameter", key, list(parameters), hint=f" (BayesianTuner bounds){did_you_mean(key, parameters)}"
            )
        declared = parameters[key]
        interval = declared.declaration.interval().removeprefix("in ") or "unbounded"
        ok = isinstance(bound, (tuple, list)) and len(bound) == 2
        ok = ok and all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in bound)
        if not ok:
            raise ParameterError(
                f"must be (low, high), two finite numbers in the declared range {interval}, got {bound!r}",
                owner="BayesianTuner",
                field=f"bounds[{key!r}]",
            )
        low, high = float(bound[0]), float(bound[1])
        if not low < high:
            raise ParameterError(
                f"low {low!r} must be below high {high!r} (declared range {interval})", owner="BayesianTuner", field=f"bounds[{key!r}]"
            )
        for value in (low, high):
            try:
                declared.check(value)
            except ParameterError:
                raise ParameterError(
                    f"({low!r}, {high!r}) must lie in the declared range {interval}{declared.declaration.notes()}",
                    owner="BayesianTuner",
                    field=f"bounds[{key!r}]",
                ) from None
        tuned.append(_Tuned(key=key, low=low, high=high, unit=declared.unit))
    return tuple(tuned)
