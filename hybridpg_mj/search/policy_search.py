"""Algorithm 1 of the paper, vectorised over runs: ``K_{m+1} = K_m − step(ĝ(K_m))``.

``policy_search`` is a pure function: it takes the problem, the initial gains of every
run, a frozen config, one ``numpy.random.Generator`` per run and an optional callback,
and returns a :class:`SearchResult`.  It never prints, plots or writes files.

All runs advance together: at every iteration the rollouts of every active run's
perturbed gains form one batch for the engine.  Run ``i`` draws all its randomness from
``rngs[i]`` alone, so its result does not depend on which other runs share the batch.

Sample accounting: a sample is one state transition received from the plant.  Every
rollout the search makes counts (``T`` samples each).  The cost curve ``C(K_m)`` and the
verdict on every iterate come from separate evaluation rollouts (``problem.judge``),
which are not counted.

The sampled cost ``Ĉ_j`` is Algorithm 2's plain sum over ``t = 0..T`` (finite for any
rollout that stayed bounded).  A run *fails* at the first iteration whose gain ``K_m``
truly fails as a controller (verdict ``unstable``, ``fell`` or ``diverged``), or whose
gradient estimate is not finite (a perturbed rollout diverged); it then stops.  A
``slow`` iterate is a controller with a long transient: the search goes on.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.search import estimators, model_informed
from hybridpg_mj.search.problem import Problem

ESTIMATORS = ("one_point", "two_point", "ars", "model_cv", "model_cv_one_point")
STEP_RULES = ("fixed", "normalized", "momentum", "adam", "natural")
ONE_POINT = ("one_point", "model_cv_one_point")
"""Estimators that roll out ``K + U_j`` only (``J`` rollouts per iteration, not ``2 J``)."""


@dataclass(frozen=True)
class SearchConfig:
    """Hyperparameters of the policy search (Algorithms 1 and 2 and their variants)."""

    estimator: str = "two_point"
    """Gradient estimator: "one_point" (Algorithm 2), "two_point", "ars", or the linear
    model as control variate, "model_cv" (two-point) or "model_cv_one_point"."""
    step: str = "fixed"
    """Step rule: "fixed" (K -= eta g), "normalized" (K -= eta g / |g|_F), "momentum"
    (heavy ball: v = beta v + g, K -= eta v), "adam", or "natural" (the model's
    Gauss–Newton metric: K -= gn_step (R + BᵀP_K B)⁻¹ g Σ_K⁻¹; the fixed step where the
    model's closed loop at K is unstable)."""
    eta: float = 0.01
    """Step size (fixed, and natural's fall-back), step length (normalized) or learning
    rate (adam)."""
    r: float = 0.001
    """Smoothing radius: Frobenius norm of each direction U_j."""
    J: int = 3
    """Directions per iteration (one rollout each for one_point, two for the others)."""
    T: int = 2000
    """Rollout horizon in steps: Σ_{t=0}^{T}, T transitions per rollout (ignored when
    ``horizon_s`` is set)."""
    horizon_s: float | None = None
    """Rollout horizon in seconds, like every other horizon: ``T = round(horizon_s / dt)``
    with the plant's step (:meth:`for_step`); null: ``T`` steps."""
    M: int = 500
    """Iterations."""
    orthogonal: bool = False
    """Draw the J directions as a random orthonormal frame (J <= d)."""
    top: int = 0
    """ARS: directions kept (0 means all J)."""
    max_step: float | None = None
    """Clip the Frobenius norm of each update to this (None: no clipping)."""
    beta: float = 0.9
    """Momentum: decay of the heavy-ball velocity."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam's moment decay rates."""
    gn_step: float = 0.5
    """Natural: the Gauss–Newton step size (1/2 is policy iteration on the model)."""
    gn_finite: bool = False
    """Natural: the metric from the model's sums over the rollout horizon ``t = 0..T``
    (the truncated cost's), not the infinite-horizon Lyapunov solutions."""

    def validate(self) -> None:
        """Raise ``ValueError`` naming the first bad field."""
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.step not in STEP_RULES:
            raise ValueError(f"step must be one of {STEP_RULES}, got {self.step!r}")
        if self.max_step is not None and not (math.isfinite(self.max_step)
                                              and self.max_step > 0):
            raise ValueError(f"max_step must be finite and > 0, or null, got {self.max_step}")
        for name in ("eta", "r", "gn_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value}")
        if not 0 <= self.beta < 1:
            raise ValueError(f"beta must be in [0, 1), got {self.beta}")
        if len(self.adam_betas) != 2 or not all(0 <= b < 1 for b in self.adam_betas):
            raise ValueError(f"adam_betas must be two numbers in [0, 1), got "
                             f"{list(self.adam_betas)}")
        for name in ("J", "T", "M"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.top < 0 or self.top > self.J:
            raise ValueError(f"top must be in [0, J], got {self.top}")
        if self.horizon_s is not None and not (math.isfinite(self.horizon_s)
                                               and self.horizon_s > 0):
            raise ValueError(f"horizon_s must be finite and > 0 seconds (or null), got "
                             f"{self.horizon_s}")

    def for_step(self, dt: float) -> SearchConfig:
        """This config on a plant with step ``dt`` (s): ``T`` from ``horizon_s`` if set."""
        if self.horizon_s is None:
            return self
        T = round(self.horizon_s / dt)
        if T < 1:
            raise ValueError(f"horizon_s = {self.horizon_s:g} s is shorter than one step of "
                             f"{dt:g} s")
        return dataclasses.replace(self, T=T)

    @property
    def rollouts_per_iteration(self) -> int:
        return self.J if self.estimator in ONE_POINT else 2 * self.J


@dataclass(frozen=True)
class Iteration:
    """What the callback sees after iteration ``m`` (arrays over all runs)."""

    m: int
    K: np.ndarray
    """``(runs, p, n)`` gains K_m (the last gain for failed runs)."""
    cost: np.ndarray
    """``(runs,)`` C(K_m) over the verdict's horizon (inf once failed)."""
    grad_norm: np.ndarray
    """``(runs,)`` Frobenius norm of the estimate that produced K_m (nan at m = 0)."""
    samples: np.ndarray
    """``(runs,)`` samples used so far."""
    active: np.ndarray
    """``(runs,)`` runs that have not failed."""
    outcome: np.ndarray
    """``(runs,)`` verdict on K_m (the failing verdict for failed runs)."""


@dataclass(frozen=True)
class SearchResult:
    """Per-run histories; ``M`` iterations give ``M + 1`` entries (K_0 … K_M)."""

    K: np.ndarray
    """``(runs, M + 1, p, n)`` gain iterates (held at the last gain after a failure)."""
    cost: np.ndarray
    """``(runs, M + 1)`` C(K_m) by evaluation rollouts (inf from a failure on)."""
    outcome: np.ndarray
    """``(runs, M + 1)`` str verdict on K_m (held at the failing verdict after a failure)."""
    rho: np.ndarray
    """``(runs, M + 1)`` spectral radius of the linearised closed loop ρ(A − B K_m)."""
    ratio: np.ndarray
    """``(runs, M + 1)`` ``‖x_T‖ / ‖x_0‖`` of K_m at the verdict's horizon (the worst over the
    support; ``inf`` once failed): what a fixed-window rule would have judged."""
    grad_norm: np.ndarray
    """``(runs, M + 1)`` |ĝ|_F of the step into K_m (nan at m = 0 and after a failure)."""
    samples: np.ndarray
    """``(runs, M + 1)`` cumulative samples used by the search when K_m was reached."""
    eval_samples: np.ndarray
    """``(runs,)`` transitions spent on the (uncounted) evaluation rollouts."""
    failed_at: np.ndarray
    """``(runs,)`` first iteration at which the run failed, or -1."""
    failure: list[str]
    """``(runs,)`` reason of the failure, or ''."""

    @property
    def K_final(self) -> np.ndarray:
        return self.K[:, -1]

    @property
    def stabilised(self) -> np.ndarray:
        """``(runs,)`` the run never failed: its final gain is ``converged`` or ``slow``."""
        return self.failed_at < 0

    @property
    def outcome_final(self) -> np.ndarray:
        """``(runs,)`` the verdict on each run's last gain."""
        return self.outcome[:, -1]


def policy_search(
    problem: Problem,
    K0: np.ndarray,
    config: SearchConfig,
    rngs: Sequence[np.random.Generator],
    callback: Callable[[Iteration], None] | None = None,
) -> SearchResult:
    """Run Algorithm 1 from ``K0: (runs, p, n)``, one generator per run.

    (About 140 lines, one function on purpose, as brax's ``train``: the loop's state is
    the arrays below, and every step rule and estimator reads and writes them in place.)"""
    config.validate()
    K0 = np.asarray(K0, dtype=float)
    runs, p, n = K0.shape
    if runs != problem.runs or len(rngs) != runs:
        raise ValueError(f"K0 has {runs} runs, the problem {problem.runs}, rngs {len(rngs)}")
    c = config
    M, J, r = c.M, c.J, c.r
    top = c.top or J
    ids = np.arange(runs)

    K_hist = np.empty((runs, M + 1, p, n))
    cost = np.full((runs, M + 1), np.inf)
    gnorm = np.full((runs, M + 1), np.nan)
    samples = np.zeros((runs, M + 1), dtype=np.int64)
    outcome = np.full((runs, M + 1), "diverged", dtype="<U9")
    rho = np.full((runs, M + 1), np.nan)
    ratio = np.full((runs, M + 1), np.inf)
    failed_at = np.full(runs, -1)
    failure = [""] * runs
    m1 = np.zeros((runs, p, n))  # momentum / Adam moments
    m2 = np.zeros((runs, p, n))
    if c.estimator.startswith("model_cv") or c.step == "natural":
        A_mod, B_mod, Sigma0 = model_informed.problem_models(problem)
        Q, R = problem.Q, problem.R

    K = K0.copy()
    K_hist[:, 0] = K
    verdict = problem.judge(ids, K)
    cost[:, 0], outcome[:, 0], rho[:, 0] = verdict.cost, verdict.outcome, verdict.rho
    ratio[:, 0] = verdict.ratio
    eval_samples = verdict.samples.astype(np.int64)
    for i in np.flatnonzero(verdict.failed):
        failed_at[i], failure[i] = 0, f"K_0 {verdict.outcome[i]}"
    active = failed_at < 0
    _report(callback, 0, K, cost[:, 0], gnorm[:, 0], samples[:, 0], active, outcome[:, 0])

    for m in range(1, M + 1):
        act = np.flatnonzero(active)
        # 1. directions and initial states, from each run's own generator
        U = np.stack([estimators.sphere_directions(rngs[i], J, (p, n), r, c.orthogonal)
                      for i in act]) if len(act) else np.zeros((0, J, p, n))
        if c.estimator in ONE_POINT:
            cand = K[act, None] + U  # (a, J, p, n)
            x0 = np.stack([problem.sample_x0(i, rngs[i], J) for i in act]) if len(act) else None
        else:
            cand = np.concatenate([K[act, None] + U, K[act, None] - U], axis=1)  # (a, 2J, p, n)
            x0 = (np.stack([np.tile(problem.sample_x0(i, rngs[i], J), (2, 1)) for i in act])
                  if len(act) else None)
        per = cand.shape[1]
        # 2. all rollouts of all active runs in one batch
        if len(act):
            sampled = problem.rollouts(np.repeat(act, per), cand.reshape(-1, p, n),
                                       x0.reshape(-1, x0.shape[-1]), c.T)
            C_hat = sampled.truncated.reshape(len(act), per)
        # 3. estimate, step
        for a, i in enumerate(act):
            if c.estimator == "one_point":
                g = estimators.one_point(U[a], C_hat[a], r)
            elif c.estimator == "two_point":
                g = estimators.two_point(U[a], C_hat[a, :J], C_hat[a, J:], r)
            elif c.estimator == "ars":
                g = estimators.ars(U[a], C_hat[a, :J], C_hat[a, J:], r, top)
            else:  # the model as control variate: same directions, same x0
                s_ = problem.systems[i]
                A_i, B_i = A_mod[s_], B_mod[s_]
                model_C = model_informed.finite_cost(A_i, B_i, Q, R, cand[a], x0[a], c.T)
                model_g = model_informed.finite_gradient(A_i, B_i, Q, R, K[i], Sigma0[s_],
                                                         c.T)
                if c.estimator == "model_cv":
                    g = estimators.model_cv(U[a], C_hat[a, :J], C_hat[a, J:], model_C[:J],
                                            model_C[J:], model_g, r)
                else:
                    g = estimators.model_cv_one_point(U[a], C_hat[a], model_C, model_g, r)
            samples[i, m] = samples[i, m - 1] + per * c.T
            gn = float(np.linalg.norm(g))
            gnorm[i, m] = gn
            if not np.isfinite(gn):
                failed_at[i], failure[i] = m, "a perturbed rollout diverged"
                outcome[i, m] = "diverged"
                continue
            natural = None
            if c.step == "natural":
                s_ = problem.systems[i]
                natural = model_informed.natural_step(A_mod[s_], B_mod[s_], Q, R, K[i], g,
                                                      Sigma0[s_], c.gn_step,
                                                      c.T if c.gn_finite else None)
            if natural is not None:
                delta = natural
            elif c.step in ("fixed", "natural"):  # natural: the model is unstable at K
                delta = c.eta * g
            elif c.step == "normalized":
                delta = c.eta * g / gn if gn > 0 else 0.0 * g
            elif c.step == "momentum":
                m1[i] = c.beta * m1[i] + g
                delta = c.eta * m1[i]
            else:
                b1, b2 = c.adam_betas
                m1[i] = b1 * m1[i] + (1 - b1) * g
                m2[i] = b2 * m2[i] + (1 - b2) * g * g
                mhat, vhat = m1[i] / (1 - b1**m), m2[i] / (1 - b2**m)
                delta = c.eta * mhat / (np.sqrt(vhat) + 1e-12)
            dn = np.linalg.norm(delta)
            if c.max_step is not None and dn > c.max_step:
                delta = delta * (c.max_step / dn)
            with np.errstate(invalid="ignore", over="ignore"):
                K[i] = K[i] - delta
        for i in np.flatnonzero(~active):
            samples[i, m] = samples[i, m - 1]
            if failed_at[i] < m:  # failed earlier: hold the failing verdict
                outcome[i, m], rho[i, m] = outcome[i, m - 1], rho[i, m - 1]
        active = failed_at < 0
        # 4. the verdict on the new gains (uncounted); a run fails when its controller does
        act = np.flatnonzero(active)
        if len(act):
            finite = np.all(np.isfinite(K[act]), axis=(1, 2))
            for i in act[~finite]:
                failed_at[i], failure[i], outcome[i, m] = m, f"K_{m} is not finite", "diverged"
            judged = act[finite]
            if judged.size:
                verdict = problem.judge(judged, K[judged])
                cost[judged, m] = verdict.cost
                outcome[judged, m], rho[judged, m] = verdict.outcome, verdict.rho
                ratio[judged, m] = verdict.ratio
                eval_samples[judged] += verdict.samples
                for i, bad, what in zip(judged, verdict.failed, verdict.outcome, strict=True):
                    if bad:
                        failed_at[i], failure[i] = m, f"K_{m} {what}"
        K_hist[:, m] = K
        active = failed_at < 0
        _report(callback, m, K, cost[:, m], gnorm[:, m], samples[:, m], active, outcome[:, m])

    return SearchResult(K=K_hist, cost=cost, outcome=outcome, rho=rho, ratio=ratio,
                        grad_norm=gnorm,
                        samples=samples, eval_samples=eval_samples, failed_at=failed_at,
                        failure=failure)


def _report(callback, m, K, cost, gnorm, samples, active, outcome) -> None:
    if callback is not None:
        callback(Iteration(m=m, K=K.copy(), cost=cost.copy(), grad_norm=gnorm.copy(),
                           samples=samples.copy(), active=active.copy(),
                           outcome=outcome.copy()))
