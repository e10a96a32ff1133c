"""Algorithm 1 of the paper, vectorised over runs: ``K_{m+1} = K_m − step(ĝ(K_m))``.

``policy_search`` is a pure function: it takes the problem, the initial gains of every
run, a frozen config, one ``numpy.random.Generator`` per run and an optional callback,
and returns a :class:`SearchResult`.  It never prints, plots or writes files.

All runs advance together in one batch for the engine: their perturbed rollouts and the
verdicts on their iterates (see :func:`policy_search`, "the schedule").  Run ``i`` draws all
its randomness from ``rngs[i]`` alone, so its result does not depend on which other runs
share the batch, nor on the schedule.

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

from hybridpg_mj.rollout import ClosedLoop, Scheduler
from hybridpg_mj.search import estimators, model_informed
from hybridpg_mj.search.estimators import ESTIMATORS
from hybridpg_mj.search.problem import Problem
from hybridpg_mj.search.steps import STEP_RULES
from hybridpg_mj.verdict import FAILED, spectral_radius

MAX_STEP_SETTING = 1e6
"""The largest step size, smoothing radius or trust region any setting takes (beyond it
the arithmetic overflows before the search could say anything)."""
MAX_T = 10_000_000
"""The longest rollout (steps) and the most directions a setting takes."""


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
            raise ValueError(f"estimator must be one of {tuple(ESTIMATORS)}, got "
                             f"{self.estimator!r}")
        if self.step not in STEP_RULES:
            raise ValueError(f"step must be one of {tuple(STEP_RULES)}, got {self.step!r}")
        if self.max_step is not None and not (math.isfinite(self.max_step)
                                              and self.max_step > 0):
            raise ValueError(f"max_step must be finite and > 0, or null, got {self.max_step}")
        for name in ("eta", "r", "gn_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= MAX_STEP_SETTING):
                raise ValueError(f"{name} must be in (0, {MAX_STEP_SETTING:g}], got {value}")
        if self.max_step is not None and self.max_step > MAX_STEP_SETTING:
            raise ValueError(f"max_step must be <= {MAX_STEP_SETTING:g} (or null), got "
                             f"{self.max_step}")
        if not 0 <= self.beta < 1:
            raise ValueError(f"beta must be in [0, 1), got {self.beta}")
        if len(self.adam_betas) != 2 or not all(0 <= b < 1 for b in self.adam_betas):
            raise ValueError(f"adam_betas must be two numbers in [0, 1), got "
                             f"{list(self.adam_betas)}")
        for name in ("J", "T", "M"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.T > MAX_T or self.J > MAX_T:
            raise ValueError(f"T and J must be <= {MAX_T:,}, got T = {self.T}, J = {self.J}")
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
        return ESTIMATORS[self.estimator].rollouts(self.J)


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
    simulated: int = 0
    """Transitions the engine simulated: the counted samples, the evaluations, and the work
    of runs ahead of a verdict that failed them (discarded)."""
    simulator_calls: int = 0
    """Simulator steps the engine called for them (``simulated / simulator_calls`` rows each,
    on average)."""

    @property
    def stabilised(self) -> np.ndarray:
        """``(runs,)`` the run never failed: its final gain is ``converged`` or ``slow``."""
        return self.failed_at < 0


def policy_search(
    problem: Problem,
    K0: np.ndarray,
    config: SearchConfig,
    rngs: Sequence[np.random.Generator],
    callback: Callable[[Iteration], None] | None = None,
    *,
    depth: int | None = None,
) -> SearchResult:
    """Run Algorithm 1 from ``K0: (runs, p, n)``, one generator per run.

    **The schedule** (it changes no number: every loop's arithmetic is its own).  Every
    run's perturbed rollouts and the verdicts on its iterates share one
    :class:`~hybridpg_mj.rollout.ClosedLoop` batch, advanced by a
    :class:`~hybridpg_mj.rollout.Scheduler`: run ``i`` starts its rollouts of iteration
    ``m + 1`` as soon as ``K_m`` is known, while the verdict on ``K_m`` (100 s of simulated
    time or more, longer than the rollouts) is still running.  A run is ahead of its
    verdicts by up to ``depth`` iterates (default: ``⌈verdict horizon / T⌉ + 2``, at most
    ``M + 1``; ``depth =
    1``: it waits for the verdict on each gain) and waits only for itself.  Results are
    committed in iteration order: a run whose verdict on ``K_m`` comes back failed stops at
    ``m``, exactly as if it had waited, and the work it did ahead is discarded (not counted
    in ``samples`` or ``eval_samples``, only in ``simulated``; ``rngs[i]`` of a failed run is
    not used again).  A run whose ``K_m`` has ``ρ(A − B K_m) ≥ 1`` on the model does not go
    ahead at all: that verdict fails whatever the simulation shows.

    The estimator and the step rule are the named objects of ``ESTIMATORS``
    (:mod:`~hybridpg_mj.search.estimators`) and ``STEP_RULES``
    (:mod:`~hybridpg_mj.search.steps`).  (One function on purpose, as brax's ``train``: the
    loop's state is the arrays below; a step rule's moments are rows of them.)"""
    config.validate()
    K0 = np.asarray(K0, dtype=float)
    runs, p, n = K0.shape
    if runs != problem.runs or len(rngs) != runs:
        raise ValueError(f"K0 has {runs} runs, the problem {problem.runs}, rngs {len(rngs)}")
    c = config
    est, rule = ESTIMATORS[c.estimator], STEP_RULES[c.step]
    M, J, r = c.M, c.J, c.r
    top = c.top or J
    per = c.rollouts_per_iteration
    support = problem.x0s.shape[1]

    K_hist = np.empty((runs, M + 1, p, n))
    cost = np.full((runs, M + 1), np.inf)
    gnorm = np.full((runs, M + 1), np.nan)
    samples = np.zeros((runs, M + 1), dtype=np.int64)
    outcome = np.full((runs, M + 1), "diverged", dtype="<U9")
    rho = np.full((runs, M + 1), np.nan)
    ratio = np.full((runs, M + 1), np.inf)
    eval_samples = np.zeros(runs, dtype=np.int64)
    failed_at = np.full(runs, -1)
    failure = [""] * runs
    m1 = np.zeros((runs, p, n))  # momentum / Adam moments
    m2 = np.zeros((runs, p, n))
    if est.uses_model or rule.uses_model:
        A_mod, B_mod, Sigma0 = model_informed.problem_models(problem)
        Q, R = problem.Q, problem.R

    # the engine: run i owns rows [i·cap, (i + 1)·cap): its per rollouts, then `depth`
    # verdict slots of `support` rows each (so row k is always system systems[k // cap])
    if depth is None:
        dt = problem.plant_for(problem.systems[:1]).dt
        depth = min(-(-problem.verdict.steps(dt)[0] // c.T) + 2, M + 1)
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    cap = per + support * depth
    loop = ClosedLoop.empty(problem.plant_for(np.repeat(problem.systems, cap)), runs * cap,
                            problem.Q, problem.R, threads=problem.threads,
                            bound=problem.verdict.bound)
    engine = Scheduler(loop)
    free = [list(range(depth)) for _ in range(runs)]  # verdict slots not in use
    K = K0.copy()  # each run's latest gain (ahead of what is committed)
    ahead = np.zeros(runs, dtype=bool)  # stopped: failed, or about to be found failed
    steps: list[dict] = [{} for _ in range(runs)]  # m -> (|g|, K_m or None, failure)
    judged: list[dict] = [{} for _ in range(runs)]  # m -> the verdict's numbers on K_m
    started = np.zeros(runs, dtype=int)  # per run: iterations whose rollouts have started
    rolling = np.zeros(runs, dtype=bool)  # per run: its rollouts are in the batch

    def slot_rows(i: int, slot: int) -> np.ndarray:
        return i * cap + per + slot * support + np.arange(support)

    def submit_verdict(ms: np.ndarray, ids: np.ndarray, gains: np.ndarray) -> None:
        """The verdicts on ``K_{ms[k]}`` of runs ``ids[k]`` (``gains[k]``), one job."""
        slots = [free[i].pop() for i in ids]
        rows = np.concatenate([slot_rows(i, k) for i, k in zip(ids, slots, strict=True)])

        def done(v) -> None:
            for k, (i, slot) in enumerate(zip(ids, slots, strict=True)):
                free[i].append(slot)
                judged[i][ms[k]] = (v.outcome[k], v.cost[k], v.rho[k], v.ratio[k],
                                    v.samples[k])
                if v.failed[k]:
                    ahead[i] = True

        engine.submit(problem.judge_job(loop, rows, ids, gains.copy()), done)
        # a gain whose linearisation is unstable fails its verdict, whatever the simulation
        # shows: its run goes no further ahead (the verdict still runs, for its numbers)
        doomed = ~(spectral_radius(problem.model, problem.systems[ids], gains) < 1)
        ahead[ids[doomed]] = True

    def start_iterations(act: np.ndarray) -> None:
        """The next iteration of runs ``act`` (each at its own ``m``): their rollouts, one
        job."""
        started[act] += 1
        ms = started[act].copy()
        # 1. directions and initial states, from each run's own generator
        U = np.stack([estimators.sphere_directions(rngs[i], J, (p, n), r, c.orthogonal)
                      for i in act])
        draws = [problem.draws(i, rngs[i], J, c.T) for i in act]
        pairs = 2 if est.antithetic else 1  # ±U_j share their x0 and noise
        if est.antithetic:
            cand = np.concatenate([K[act, None] + U, K[act, None] - U], axis=1)  # (a, 2J, p, n)
        else:
            cand = K[act, None] + U  # (a, J, p, n)
        x0 = np.stack([np.tile(d.x0, (pairs, 1)) for d in draws])
        noise = None
        if problem.noisy:
            noise = tuple(None if getattr(draws[0], f) is None else np.concatenate(
                [np.tile(getattr(d, f), (pairs, 1, 1)) for d in draws])
                for f in ("sensor", "process"))
        rows = (act[:, None] * cap + np.arange(per)).ravel()
        rolling[act] = True
        # 2. their rollouts, in the batch shared with every other job
        engine.submit(problem.rollouts_job(loop, rows, cand.reshape(-1, p, n),
                                           x0.reshape(-1, x0.shape[-1]), c.T, noise),
                      lambda C: stepped(ms, act, U, cand, x0, C.reshape(len(act), per)))

    def stepped(ms: np.ndarray, act: np.ndarray, U: np.ndarray, cand: np.ndarray,
                x0: np.ndarray, C_hat: np.ndarray) -> None:
        rolling[act] = False
        # 3. estimate, step
        for a, i in enumerate(act):
            m = int(ms[a])
            if ahead[i]:  # found failed while its rollouts ran: nothing of it counts
                continue
            model_C = model_g = None
            if est.uses_model:  # the model as control variate: same directions, same x0
                s_ = problem.systems[i]
                model_C = model_informed.finite_cost(A_mod[s_], B_mod[s_], Q, R, cand[a],
                                                     x0[a], c.T)
                model_g = model_informed.finite_gradient(A_mod[s_], B_mod[s_], Q, R, K[i],
                                                         Sigma0[s_], c.T)
            g = est.estimate(U[a], C_hat[a], r, top, model_C, model_g)
            gn = float(np.linalg.norm(g))
            if not np.isfinite(gn):
                steps[i][m] = (gn, None, "a perturbed rollout diverged")
                ahead[i] = True
                continue

            def natural(i=i, g=g):
                s_ = problem.systems[i]
                return model_informed.natural_step(A_mod[s_], B_mod[s_], Q, R, K[i], g,
                                                   Sigma0[s_], c.gn_step,
                                                   c.T if c.gn_finite else None)

            delta = rule.delta(g, gn, m, c, m1[i], m2[i], natural)
            dn = np.linalg.norm(delta)
            if c.max_step is not None and dn > c.max_step:
                delta = delta * (c.max_step / dn)
            with np.errstate(invalid="ignore", over="ignore"):
                K[i] = K[i] - delta
            if not np.all(np.isfinite(K[i])):
                steps[i][m] = (gn, K[i].copy(), f"K_{m} is not finite")
                ahead[i] = True
            else:
                steps[i][m] = (gn, K[i].copy(), "")
        # 4. the verdict on the new gains (uncounted), behind the next iterations' rollouts
        new = [a for a, i in enumerate(act) if ms[a] in steps[i] and not steps[i][ms[a]][2]]
        if new:
            submit_verdict(ms[new], act[new], K[act[new]])

    def resolved(i: int, m: int) -> bool:
        if m == 0:
            return 0 in judged[i]
        if failed_at[i] >= 0:
            return True
        return m in steps[i] and (bool(steps[i][m][2]) or m in judged[i])

    def commit(m: int) -> None:
        """Iteration ``m``'s numbers, in the order a run that waits for its verdicts sees."""
        for i in range(runs):
            if m > 0 and failed_at[i] >= 0:  # failed earlier: hold the failing verdict
                K_hist[i, m], samples[i, m] = K_hist[i, m - 1], samples[i, m - 1]
                outcome[i, m], rho[i, m] = outcome[i, m - 1], rho[i, m - 1]
                continue
            if m > 0:
                gn, K_m, why = steps[i][m]
                samples[i, m] = samples[i, m - 1] + per * c.T
                gnorm[i, m] = gn
                K_hist[i, m] = K_hist[i, m - 1] if K_m is None else K_m
                if why:
                    failed_at[i], failure[i], outcome[i, m] = m, why, "diverged"
                    continue
            else:
                K_hist[i, 0] = K0[i]
            what, cost[i, m], rho[i, m], ratio[i, m], spent = judged[i][m]
            outcome[i, m] = what
            eval_samples[i] += spent
            if what in FAILED:
                failed_at[i], failure[i] = m, f"K_{m} {what}"
        _report(callback, m, K_hist[:, m], cost[:, m], gnorm[:, m], samples[:, m],
                failed_at < 0, outcome[:, m])

    submit_verdict(np.zeros(runs, dtype=int), np.arange(runs), K0)
    committed = 0
    while committed <= M:
        ready = np.flatnonzero(~ahead & ~rolling & (started < M)
                               & np.array([bool(f) for f in free]))
        if ready.size:
            start_iterations(ready)
        advanced = engine.tick()
        before = committed
        while committed <= M and all(resolved(i, committed) for i in range(runs)):
            commit(committed)
            committed += 1
        if not advanced and committed == before:
            raise RuntimeError(f"policy_search: iteration {committed} cannot be committed")
    return SearchResult(K=K_hist, cost=cost, outcome=outcome, rho=rho, ratio=ratio,
                        grad_norm=gnorm,
                        samples=samples, eval_samples=eval_samples, failed_at=failed_at,
                        failure=failure, simulated=loop.simulated,
                        simulator_calls=loop.calls)


def _report(callback, m, K, cost, gnorm, samples, active, outcome) -> None:
    if callback is not None:
        callback(Iteration(m=m, K=K.copy(), cost=cost.copy(), grad_norm=gnorm.copy(),
                           samples=samples.copy(), active=active.copy(),
                           outcome=outcome.copy()))
