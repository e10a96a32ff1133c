"""The synthetic experiments of the paper's Section 4.1 (Figure 3): hybrid vs model-free.

The generator (Section 4.1): ``n = p = 2``; ``A`` and ``B`` have i.i.d. ``N(0, 1)`` entries
and ``A`` is rescaled to spectral radius 0.5; the initial distribution is uniform over two
fixed states drawn from ``N(0, I)`` and rescaled to norm 2; ``Q = 2 I``, ``R = I``;
``f(x) = ℓ x / (1 − 0.9 sin x)`` elementwise.  Every ``(ℓ, repeat)`` pair is its own
system (``A``, ``B`` and the support regenerated), drawn from its own generator
``SeedSequence(seed, spawn_key=(0, ℓ index, repeat))``.

Both methods run Algorithm 1 with the same search settings on every system:

* hybrid: ``K_0 = K_lin``, the LQR gain of ``(A, B, Q, R)``;
* model-free: ``K_0 = 0`` (``A`` is open-loop stable).

All systems of all ``ℓ`` and both methods are advanced in ONE :func:`policy_search` call:
:class:`SyntheticFamily` is a plant whose rows are different systems, so every rollout of
every run is one batch for the rollout engine.

Metrics (per run, then median and 25–75 % band per ``ℓ`` and method):

* improvement over LQR ``(C(K_lin) − C(K_M)) / C(K_lin)``, ``−inf`` for a failed run;
* samples to converge: the search samples used when ``C(K_m)`` first comes within
  ``converge_rtol`` (relative) of the system's reference optimum ``C_ref`` and stays there
  until ``M``; ``inf`` for a failed run or one that never settles.  ``C_ref`` is the
  smallest cost known for the system: the damped-Newton optimum :func:`reference_optima`
  started at ``K_lin``, or any cost either method reached, whichever is lower.
  A hybrid run whose ``K_lin`` is already within the tolerance needs 0 samples.

Horizons: the search rollouts use the preset's ``T = 50``; ``C(K_m)`` is evaluated at
``eval_T = 100``, where the criterion ``‖x_T‖ ≤ 1e-3 ‖x_0‖`` is met by every closed loop
with a spectral radius up to ~0.93 (ρ(A − B K_lin) ≤ 0.65 here).  Raising ``eval_T`` to
400 changes no verdict: the K_lin that fail (0 % of systems for ℓ ≤ 0.048, 4–8 % for
ℓ ≥ 0.059 at seed 0) are stuck at spurious equilibria near ``x_i ≈ 1.7–1.9``, where
``1 − 0.9 sin x`` is small and ``f(x)/x`` approaches ``10 ℓ``.

Presets (measured at seeds 0 and 1, 10–20 systems per ℓ, M = 200):

* ``paper``: one-point, η = 0.01, r = 0.001, J = 10, T = 50, M = 200.  Every run fails
  at ``K_1``: the one-point estimate ``(d / r²) Ĉ U`` has norm ``≈ d Ĉ / (r √J)`` ≈ 4e3–3e4
  for ``Ĉ ≈ 10``, so the first step has Frobenius norm 40–300.  η = 1e-4 and 1e-5 fail the
  same way; η = 1e-6 survives but random-walks (median final cost above LQR's).
* ``default``: two-point over a full orthogonal frame (J = d = 4, 8 rollouts, 80 % of the
  paper's sample budget), heavy-ball momentum η = 5e-4, β = 0.9, updates clipped to 0.02.
  The Hessians of ``C`` at ``K*`` span ``h_max ∈ [10, 1400]`` (median 57) and ``μ`` down to
  0.015, so a fixed η = 0.01 overshoots where ``h > 200`` (6 of 80 hybrid runs failed
  after K_0) and η = 0.002 is slow; Adam (η = 0.01) and normalised steps never failed but
  converged less often; momentum with clipping converged (within 1e-3 of ``C_ref``) most
  often for both methods, and failed after ``K_0`` in 1 of 800 runs of the full sweep
  (seed 0, 50 systems per ℓ: a model-free run at ``K_2``).

``run_synthetic`` is pure; the CLI (``hybridpg synthetic``) writes the results directory.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridpg_mj.control import lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.outcomes import (
    WINDOWS_S,
    fixed_window_sensitivity,
    hybrid_better_fraction,
    outcome_counts,
)
from hybridpg_mj.experiments.results import check_run_settings, quantile
from hybridpg_mj.plants.analytic import SyntheticPlant, paper_synthetic_f
from hybridpg_mj.plants.base import NumpyPlant
from hybridpg_mj.search import Iteration, Problem, SearchConfig, SearchResult, policy_search
from hybridpg_mj.verdict import (
    FixedWindows,
    LocalModel,
    VerdictConfig,
    fixed_windows,
    measure_remainder,
)

METHODS = ("hybrid", "model_free")
N_STATE, N_INPUT = 2, 2
SPECTRAL_RADIUS = 0.5
X0_NORM = 2.0
N_X0 = 2
Q_DIAG, R_DIAG = 2.0, 1.0


# ----------------------------------------------------------------------------- plants


class SyntheticFamily(NumpyPlant):
    """``S`` synthetic systems, row ``i`` being ``x' = A_i x + B_i u + f_i(x)``.

    ``A: (S, n, n)``, ``B: (S, n, p)``, ``ell: (S,)`` and ``f_i(x) = ℓ_i x / (1 − 0.9 sin x)``
    elementwise.  A simulator of this plant must have exactly ``S`` rows; use
    :meth:`select` for a plant whose rows are chosen systems.  The transition is
    elementwise per row (no BLAS), so a system's trajectory does not depend on the
    batch it is in.
    """

    dt = 1.0

    def __init__(self, A: np.ndarray, B: np.ndarray, ell: np.ndarray, name: str = "synthetic"):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        self.ell = np.asarray(ell, dtype=float).reshape(-1)
        S, n, _ = self.A.shape
        if self.A.shape != (S, n, n) or self.B.shape[:2] != (S, n) or self.ell.shape != (S,):
            raise ValueError(f"bad family shapes A {self.A.shape}, B {self.B.shape}, "
                             f"ell {self.ell.shape}")
        self.n, self.p = n, self.B.shape[2]
        self.size = S
        self.name = name
        # columns as contiguous (S,) arrays: a[i][j] = A[:, i, j]
        self._a = [[np.ascontiguousarray(self.A[:, i, j]) for j in range(n)] for i in range(n)]
        self._b = [[np.ascontiguousarray(self.B[:, i, j]) for j in range(self.p)]
                   for i in range(n)]
        self._ell = self.ell[:, None]

    def select(self, ids: np.ndarray) -> SyntheticFamily:
        """The family whose row ``k`` is system ``ids[k]``."""
        ids = np.asarray(ids, dtype=int)
        return SyntheticFamily(self.A[ids], self.B[ids], self.ell[ids], self.name)

    def member(self, i: int) -> SyntheticPlant:
        """System ``i`` as a plain :class:`SyntheticPlant`."""
        return SyntheticPlant(self.A[i], self.B[i], paper_synthetic_f(float(self.ell[i])),
                              name=f"{self.name}[{i}]")

    def transition(
        self, X: np.ndarray, U: np.ndarray, rows: np.ndarray | None = None
    ) -> np.ndarray:
        a, b, ell = self._a, self._b, self._ell
        if rows is not None:
            a = [[c[rows] for c in row] for row in a]
            b = [[c[rows] for c in row] for row in b]
            ell = ell[rows]
        if X.shape[0] != ell.shape[0]:
            raise ValueError(f"the family has {ell.shape[0]} rows here, X has {X.shape[0]}")
        out = np.empty_like(X)
        for i in range(self.n):
            lin = a[i][0] * X[:, 0]
            for j in range(1, self.n):
                lin = lin + a[i][j] * X[:, j]
            inp = b[i][0] * U[:, 0]
            for j in range(1, self.p):
                inp = inp + b[i][j] * U[:, j]
            out[:, i] = lin + inp
        return out + ell * X / (1.0 - 0.9 * np.sin(X))

    def describe(self) -> dict:
        return {**super().describe(), "systems": self.size,
                "f": "ell * x / (1 - 0.9 sin x), elementwise"}


# ----------------------------------------------------------------------------- generator


@dataclass(frozen=True)
class Systems:
    """``S`` synthetic systems: ``A (S, n, n)``, ``B (S, n, p)``, ``x0s (S, m, n)``, ``ell (S,)``.

    ``ell_index (S,)`` and ``repeat (S,)`` say where each system sits in the sweep.
    """

    A: np.ndarray
    B: np.ndarray
    x0s: np.ndarray
    ell: np.ndarray
    ell_index: np.ndarray
    repeat: np.ndarray

    @property
    def size(self) -> int:
        return len(self.ell)

    def family(self) -> SyntheticFamily:
        return SyntheticFamily(self.A, self.B, self.ell)


def system_generator(seed: int, ell_index: int, repeat: int) -> np.random.Generator:
    """The generator of system ``(ell_index, repeat)``: ``SeedSequence(seed, (0, i, k))``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, ell_index, repeat)))


def draw_system(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One draw of the paper's generator: ``A (2, 2)`` with ρ(A) = 0.5, ``B (2, 2)``,
    support ``x0s (2, 2)`` of norm 2 each (draw order: A, B, x0s)."""
    A = rng.standard_normal((N_STATE, N_STATE))
    A *= SPECTRAL_RADIUS / np.abs(np.linalg.eigvals(A)).max()
    B = rng.standard_normal((N_STATE, N_INPUT))
    x0s = rng.standard_normal((N_X0, N_STATE))
    x0s *= X0_NORM / np.linalg.norm(x0s, axis=1, keepdims=True)
    return A, B, x0s


def make_systems(ells: np.ndarray, repeats: int, seed: int, common: bool = False) -> Systems:
    """``len(ells) · repeats`` systems, ℓ-major (system ``i · repeats + k`` is ``(ℓ_i, k)``).

    With ``common`` the same ``repeats`` draws are reused at every ``ℓ`` (their generator
    is ``(0, 0, k)``): a sweep over ``ℓ`` on fixed ``(A, B, x0s)``.
    """
    ells = np.asarray(ells, dtype=float)
    A, B, X0, ell, ii, kk = [], [], [], [], [], []
    for i, e in enumerate(ells):
        for k in range(repeats):
            a, b, x0 = draw_system(system_generator(seed, 0 if common else i, k))
            A.append(a), B.append(b), X0.append(x0)
            ell.append(e), ii.append(i), kk.append(k)
    return Systems(A=np.array(A), B=np.array(B), x0s=np.array(X0), ell=np.array(ell),
                   ell_index=np.array(ii), repeat=np.array(kk))


def weights() -> tuple[np.ndarray, np.ndarray]:
    """The paper's ``Q = 2 I (n, n)`` and ``R = I (p, p)``."""
    return Q_DIAG * np.eye(N_STATE), R_DIAG * np.eye(N_INPUT)


def lqr_gains(systems: Systems) -> np.ndarray:
    """``K_lin (S, p, n)``: the LQR gain of every system's linear part."""
    Q, R = weights()
    return np.stack([lqr(a, b, Q, R).K for a, b in zip(systems.A, systems.B, strict=True)])


# ----------------------------------------------------------------------------- reference


@dataclass(frozen=True)
class Optima:
    """Per-system reference optima: ``K (S, p, n)``, ``cost (S,)``, gradient norms ``(S,)``,
    Newton iterations used ``(S,)``; ``cost = inf`` where the start was not stabilising."""

    K: np.ndarray
    cost: np.ndarray
    grad_norm: np.ndarray
    iterations: np.ndarray
    hessian_min: np.ndarray
    """``(S,)`` smallest eigenvalue of the last finite-difference Hessian (> 0: a minimum)."""


def local_model(family: SyntheticFamily, rng: np.random.Generator,
                safety: float = 4.0) -> LocalModel:
    """The verdict's model of every system: the true linearisation ``(A + ℓ I, B)`` at the
    origin (``f'(0) = ℓ I``) and the measured remainder bound."""
    n = family.n
    A_true = family.A + family.ell[:, None, None] * np.eye(n)

    def step(ids: np.ndarray, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return family.select(ids).transition(X, U)

    return measure_remainder(step, A_true, family.B, rng, safety=safety)


def system_problem(systems: Systems, model: LocalModel, verdict: VerdictConfig,
                   run_system: np.ndarray | None = None) -> Problem:
    """The runs ``run_system`` (default: one per system) over the systems, judged by
    ``verdict``; ``problem.exact_cost(runs, K)`` is ``C(K)`` of the runs' systems."""
    Q, R = weights()
    ids = np.arange(systems.size) if run_system is None else run_system
    return Problem(plant_for=systems.family().select, Q=Q, R=R, x0s=systems.x0s,
                   systems=ids, model=model, verdict=verdict)


def remainder_generator(seed: int) -> np.random.Generator:
    """The generator of the remainder measurement's directions, ``spawn_key (3,)``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))


def reference_optima(problem: Problem, K0: np.ndarray, h: float = 1e-4, gtol: float = 1e-7,
                     max_iter: int = 50) -> Optima:
    """Damped Newton on every system's exact cost ``problem.exact_cost``, all in one batch
    (``problem`` has one run per system).

    Gradient and Hessian by central differences of step ``h`` (``1 + 2d²`` costs per
    system per iteration, ``d = p n``); the step solves ``(H + λ I) s = g`` with ``λ``
    raised until ``H + λ I`` is positive definite and the cost decreases
    (Levenberg–Marquardt).  Deterministic.  ``K0: (S, p, n)``, one start per system.
    """
    S, p, n = K0.shape
    d = p * n
    ids = np.arange(S)
    E = np.eye(d)
    # stencil: 0, ±h e_i, and ±h e_i ± h e_j (i < j)
    offs = [np.zeros(d)] + [s * h * E[i] for i in range(d) for s in (1, -1)]
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    offs += [h * (si * E[i] + sj * E[j]) for i, j in pairs for si in (1, -1) for sj in (1, -1)]
    offs = np.array(offs)  # (P, d)
    P = len(offs)
    K = K0.reshape(S, d).copy()
    cost = problem.exact_cost(ids, K.reshape(S, p, n))
    lam = np.full(S, 1e-6)
    gnorm = np.full(S, np.inf)
    iters = np.zeros(S, dtype=int)
    hmin = np.full(S, np.nan)
    active = np.isfinite(cost)
    with np.errstate(invalid="ignore", over="ignore"):
        for _ in range(max_iter):
            act = np.flatnonzero(active)
            if act.size == 0:
                break
            pts = K[act, None] + offs[None]  # (a, P, d)
            c = problem.exact_cost(np.repeat(act, P), pts.reshape(-1, p, n)).reshape(len(act), P)
            c0 = c[:, 0]
            cp, cm = c[:, 1:2 * d + 1:2], c[:, 2:2 * d + 1:2]
            g = (cp - cm) / (2 * h)
            H = np.empty((len(act), d, d))
            H[:, range(d), range(d)] = (cp - 2 * c0[:, None] + cm) / h**2
            q = c[:, 2 * d + 1:].reshape(len(act), len(pairs), 4)
            hij = (q[..., 0] - q[..., 1] - q[..., 2] + q[..., 3]) / (4 * h**2)
            for k, (i, j) in enumerate(pairs):
                H[:, i, j] = H[:, j, i] = hij[:, k]
            ok = np.all(np.isfinite(c), axis=1)
            gnorm[act] = np.where(ok, np.linalg.norm(g, axis=1), np.inf)
            done = ok & (gnorm[act] < gtol)
            active[act[done | ~ok]] = False
            sel = ok & ~done
            act, g, H = act[sel], g[sel], H[sel]
            if act.size == 0:
                break
            iters[act] += 1
            # step with λ raised until H + λI is PD and the cost decreases
            trial_done = np.zeros(len(act), dtype=bool)
            for _ in range(30):
                todo = np.flatnonzero(~trial_done)
                if todo.size == 0:
                    break
                w, V = np.linalg.eigh(H[todo])  # (t, d), (t, d, d)
                scale = np.maximum(np.abs(w).max(axis=1), 1e-12)
                lam[act[todo]] = np.maximum(lam[act[todo]], -w.min(axis=1) + 1e-8 * scale)
                inv = 1.0 / (w + lam[act[todo], None])  # > 0: (H + λI)⁻¹ in H's eigenbasis
                step = np.einsum("tij,tj,tkj,tk->ti", V, inv, V, g[todo])
                newK = K[act[todo]] - step
                newc = problem.exact_cost(act[todo], newK.reshape(-1, p, n))
                better = np.isfinite(newc) & (newc < cost[act[todo]])
                acc = todo[better]
                K[act[acc]], cost[act[acc]] = newK[better], newc[better]
                lam[act[acc]] = np.maximum(lam[act[acc]] / 10, 1e-9)
                lam[act[todo[~better]]] *= 10
                trial_done[acc] = True
            stuck = ~trial_done
            active[act[stuck]] = False  # no decrease found: at the optimum up to rounding
            hmin[act] = np.linalg.eigvalsh(H)[:, 0]
    return Optima(K=K.reshape(S, p, n), cost=cost, grad_norm=gnorm, iterations=iters,
                  hessian_min=hmin)


# ----------------------------------------------------------------------------- config


def paper_search() -> SearchConfig:
    """The paper's settings: one-point, η = 0.01, T = 50, r = 0.001, J = 10, M = 200.

    C(K) is the sum over the verdict's 100 steps (``dt = 1``).
    """
    return SearchConfig(estimator="one_point", step="fixed", eta=0.01, r=0.001, J=10, T=50,
                        M=200)


def default_search() -> SearchConfig:
    """Our measured choice (README, "Figure 3"): two-point over a full orthogonal frame
    (J = d = 4), heavy-ball momentum η = 1e-3, β = 0.9, steps clipped to 0.05, M = 200."""
    return SearchConfig(estimator="two_point", step="momentum", eta=1e-3, beta=0.9, r=0.001,
                        J=4, orthogonal=True, T=50, M=200, max_step=0.05)


PRESETS: dict[str, Callable[[], SearchConfig]] = {"paper": paper_search, "default": default_search}


def paper_ells() -> tuple[float, ...]:
    """ℓ from 0.005 to 0.08, 8 values evenly spaced (linear, as the paper's axis)."""
    return tuple(float(e) for e in np.linspace(0.005, 0.08, 8))


@dataclass(frozen=True)
class SyntheticConfig:
    """Every setting of one synthetic experiment (saved whole in ``config.json``)."""

    preset: str = "default"
    """Name of the search preset the settings came from."""
    search: SearchConfig = field(default_factory=default_search)
    """Search hyperparameters, the same for both methods."""
    runs: int = 50
    """Repeats (systems) per ℓ; each system is solved by both methods."""
    seed: int = 0
    """Root of every generator (``numpy.random.SeedSequence``)."""
    ells: tuple[float, ...] = field(default_factory=paper_ells)
    """The swept nonlinearity scales ℓ."""
    common_systems: bool = False
    """Reuse the same ``runs`` systems at every ℓ (the paper regenerates them per ℓ)."""
    converge_fraction: float = 0.98
    """A run has converged when ``C(K_m)`` first reaches this fraction of the available
    improvement ``C(K_lin) − C_ref`` of its system."""
    threads: int | None = None
    """Rollout threads (the numpy plant is single-threaded; kept for the CLI)."""
    verdict: VerdictConfig = VerdictConfig(horizon_s=100.0, max_horizon_s=400.0, chunk_s=100.0)
    """How a gain is judged (``dt = 1``: seconds are steps); C(K) sums over ``horizon_s``."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        check_run_settings(self.runs, self.seed, self.search)
        if len(self.ells) < 1 or not all(np.isfinite(e) and e >= 0 for e in self.ells):
            raise InputError(f"ells must be finite and >= 0, got {list(self.ells)}")
        if not 0 < self.converge_fraction <= 1:
            raise InputError(f"converge_fraction must be in (0, 1], got "
                             f"{self.converge_fraction}")
        self.verdict.validate()
        if self.search.estimator != "one_point" and self.search.orthogonal \
                and self.search.J > N_STATE * N_INPUT:
            raise InputError(f"orthogonal directions need J <= {N_STATE * N_INPUT}")


@dataclass(frozen=True)
class SyntheticResult:
    """Everything the experiment measured.

    Systems are ℓ-major (see :func:`make_systems`); runs are the hybrid runs of systems
    ``0 … S−1``, then the model-free runs of the same systems.
    """

    config: SyntheticConfig
    systems: Systems
    k_lin: np.ndarray
    """``(S, p, n)`` LQR gains."""
    c_lin: np.ndarray
    """``(S,)`` C(K_lin) on the nonlinear system at eval_T (inf: K_lin does not stabilise)."""
    optima: Optima
    """Damped-Newton optima started at K_lin."""
    optima_zero: Optima
    """Damped-Newton optima started at K = 0."""
    c_ref: np.ndarray
    """``(S,)`` smallest known cost: both optima and every C(K_m) of both runs."""
    methods: list[str]
    run_system: np.ndarray
    """``(runs,)`` the system of each run."""
    search: SearchResult
    wall_time: dict


def run_generator(seed: int, method: int, ell_index: int, repeat: int) -> np.random.Generator:
    """Run generator: ``SeedSequence(seed, (1, method, ell index, repeat))``, method 0 = hybrid."""
    key = (1, method, ell_index, repeat)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def run_synthetic(
    config: SyntheticConfig, progress: Callable[[Iteration], None] | None = None
) -> SyntheticResult:
    """Run both methods on every system (``2 · runs · len(ells)`` runs advanced together)."""
    config.validate()
    t0 = time.perf_counter()
    s = config.search
    systems = make_systems(np.array(config.ells), config.runs, config.seed,
                           config.common_systems)
    family = systems.family()
    S = systems.size
    ids = np.arange(S)
    k_lin = lqr_gains(systems)
    model = local_model(family, remainder_generator(config.seed), config.verdict.safety)
    per_system = system_problem(systems, model, config.verdict)
    c_lin = per_system.exact_cost(ids, k_lin)
    opt = reference_optima(per_system, k_lin)
    opt0 = reference_optima(per_system, np.zeros_like(k_lin))
    t_ref = time.perf_counter()

    run_system = np.concatenate([ids, ids])
    problem = system_problem(systems, model, config.verdict, run_system)
    K0 = np.concatenate([k_lin, np.zeros_like(k_lin)])
    rngs = [run_generator(config.seed, mi, int(systems.ell_index[i]), int(systems.repeat[i]))
            for mi in range(len(METHODS)) for i in range(S)]
    result = policy_search(problem, K0, s, rngs, progress)
    t_end = time.perf_counter()

    best_run = np.min(result.cost.reshape(2, S, -1), axis=(0, 2))
    c_ref = np.minimum(np.minimum(opt.cost, opt0.cost), best_run)
    return SyntheticResult(
        config=config, systems=systems, k_lin=k_lin, c_lin=c_lin, optima=opt,
        optima_zero=opt0, c_ref=c_ref, methods=[METHODS[0]] * S + [METHODS[1]] * S,
        run_system=run_system, search=result,
        wall_time={"reference_s": t_ref - t0, "search_s": t_end - t_ref,
                   "total_s": t_end - t0},
    )


# ----------------------------------------------------------------------------- metrics


def improvement(c_lin: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """``(C(K_lin) − C) / C(K_lin)`` elementwise; ``−inf`` where ``C`` is infinite.

    Where ``C(K_lin)`` is infinite (LQR does not stabilise the nonlinear system from the
    support) and ``C`` finite, the value is the limit 1 of the ratio."""
    c_lin = np.asarray(c_lin, dtype=float)
    cost = np.asarray(cost, dtype=float)
    with np.errstate(invalid="ignore"):
        out = np.where(np.isfinite(c_lin), (c_lin - cost) / c_lin, 1.0)
    return np.where(np.isfinite(cost), out, -np.inf)


def run_improvement(res: SyntheticResult) -> np.ndarray:
    """``(runs,)`` final improvement over LQR of every run."""
    return improvement(res.c_lin[res.run_system], res.search.cost[:, -1])


def samples_to_converge(res: SyntheticResult, fraction: float | None = None) -> np.ndarray:
    """``(runs,)`` samples used when ``C(K_m)`` first reaches ``fraction`` of the available
    improvement ``C(K_lin) − C_ref`` of the run's system.

    ``inf`` for a failed run and for one that never does; ``nan`` where ``C(K_lin)`` is
    infinite (LQR does not stabilise the system: no target is defined)."""
    fraction = res.config.converge_fraction if fraction is None else fraction
    sr = res.search
    c_lin, c_ref = res.c_lin[res.run_system], res.c_ref[res.run_system]
    with np.errstate(invalid="ignore"):
        target = c_lin - fraction * (c_lin - c_ref)
    reached = sr.cost <= target[:, None]  # (runs, M+1)
    out = np.full(len(reached), np.inf)
    ok = reached.any(axis=1) & sr.stabilised
    out[ok] = sr.samples[ok, np.argmax(reached[ok], axis=1)]
    out[~np.isfinite(c_lin)] = np.nan
    return out


def _band(values: np.ndarray) -> tuple[float, float, float]:
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]  # nan: undefined for this system (not a failure)
    return quantile(values, 0.5), quantile(values, 0.25), quantile(values, 0.75)


def _distinct_optima(res: SyntheticResult, rtol: float = 1e-6) -> np.ndarray:
    """``(S,)`` systems where Newton from K_lin and from 0 stop at different finite costs."""
    a, b = res.optima.cost, res.optima_zero.cost
    both = np.isfinite(a) & np.isfinite(b)
    with np.errstate(invalid="ignore"):
        return both & (np.abs(a - b) > rtol * np.minimum(a, b))


def summary(res: SyntheticResult) -> dict:
    """The ``summary.json`` object: per ℓ and method, improvement and samples (median,
    25–75 %) and the stabilised rate; per ℓ, facts about the systems themselves."""
    cfg, sr = res.config, res.search
    imp = run_improvement(res)
    sc = samples_to_converge(res)
    labels = np.array(res.methods)
    run_ell = res.systems.ell_index[res.run_system]
    methods: dict[str, list[dict]] = {}
    for method in METHODS:
        rows = []
        for i, ell in enumerate(cfg.ells):
            sel = (labels == method) & (run_ell == i)
            im, ilo, ihi = _band(imp[sel])
            sm, slo, shi = _band(sc[sel])
            rows.append({
                "ell": ell,
                "improvement_median": im, "improvement_p25": ilo, "improvement_p75": ihi,
                "samples_median": sm, "samples_p25": slo, "samples_p75": shi,
                "stabilised_rate": float(sr.stabilised[sel].mean()),
                "certified_rate": float((sr.outcome[sel, -1] == "converged").mean()),
                "converged_rate": float(np.isfinite(sc[sel]).mean()),
                "not_converged_rate": float(np.isinf(sc[sel]).mean()),
                "outcomes": outcome_counts(sr.outcome[sel, -1]),
                "runs": int(sel.sum()),
            })
        methods[method] = rows
    distinct = _distinct_optima(res)
    fw = final_windows(res)
    c_zero = res.search.cost[labels == "model_free", 0]  # C(0) in system order
    with np.errstate(invalid="ignore"):
        avail = improvement(res.c_lin, res.c_ref)
    systems = []
    for i, ell in enumerate(cfg.ells):
        sel = res.systems.ell_index == i
        am, alo, ahi = _band(avail[sel])
        systems.append({
            "ell": ell,
            "lqr_stabilising_rate": float(np.isfinite(res.c_lin[sel]).mean()),
            "zero_stabilising_rate": float(np.isfinite(c_zero[sel]).mean()),
            "available_improvement_median": am, "available_improvement_p25": alo,
            "available_improvement_p75": ahi,
            "distinct_local_optima": int(distinct[sel].sum()),
        })
    return {
        "preset": cfg.preset,
        "seed": cfg.seed,
        "runs": cfg.runs,
        "converge_rtol": None,
        "converge_fraction": cfg.converge_fraction,
        "sample_budget": int(cfg.search.M * cfg.search.rollouts_per_iteration * cfg.search.T),
        "ells": list(cfg.ells),
        "methods": methods,
        "systems": systems,
        "fixed_window": {m: fixed_window_sensitivity(fw, res.c_lin[res.run_system],
                                                     labels == m) for m in METHODS},
        "hybrid_better_fraction": [
            hybrid_better_fraction(imp[(labels == METHODS[0]) & (run_ell == i)],
                                   imp[(labels == METHODS[1]) & (run_ell == i)])
            for i in range(len(cfg.ells))],
        "hybrid_not_below_model_free_same_system": float(np.mean(
            imp[labels == METHODS[0]] >= imp[labels == METHODS[1]])),
        "verdict": dataclasses.asdict(cfg.verdict),
    }


def final_windows(res: SyntheticResult) -> FixedWindows:
    """The fixed-window rule's numbers for every run's final gain over its system's whole
    support (the worst ratio of the support's states, the mean cost)."""
    sy, sr = res.systems, res.search
    m, n = sy.x0s.shape[1], sy.x0s.shape[2]
    rows = np.repeat(res.run_system, m)
    K = np.where(np.isfinite(sr.K[:, -1]), sr.K[:, -1], 0.0)
    Q, R = weights()
    fw = fixed_windows(sy.family().select(rows), np.repeat(K, m, axis=0),
                       sy.x0s[res.run_system].reshape(-1, n), Q, R, WINDOWS_S,
                       bound=res.config.verdict.bound)
    bad = ~np.all(np.isfinite(sr.K[:, -1]), axis=(1, 2))
    cost = np.where(bad, np.inf, fw.cost.reshape(-1, m).mean(axis=1))
    ratio = fw.ratio.reshape(-1, m, len(WINDOWS_S)).max(axis=1)
    return FixedWindows(fw.horizons_s, cost, np.where(bad[:, None], np.inf, ratio))


def run_records(res: SyntheticResult) -> list[dict]:
    """One JSON-ready record per run (``runs.jsonl``)."""
    sr, cfg, sy = res.search, res.config, res.systems
    imp = run_improvement(res)
    sc = samples_to_converge(res)
    records = []
    for r, method in enumerate(res.methods):
        s = int(res.run_system[r])
        mi, i, k = METHODS.index(method), int(sy.ell_index[s]), int(sy.repeat[s])
        records.append({
            "method": method,
            "run": r,
            "system": s,
            "ell": float(sy.ell[s]),
            "ell_index": i,
            "repeat": k,
            "seed": cfg.seed,
            "spawn_key": [1, mi, i, k],
            "system_spawn_key": [0, 0 if cfg.common_systems else i, k],
            "A": sy.A[s], "B": sy.B[s], "x0s": sy.x0s[s],
            "K_lin": res.k_lin[s],
            "K_initial": sr.K[r, 0],
            "K_final": sr.K[r, -1],
            "K_ref": res.optima.K[s],
            "c_lin": res.c_lin[s],
            "c_ref": res.c_ref[s],
            "final_cost": sr.cost[r, -1],
            "improvement": imp[r],
            "stabilised": bool(sr.stabilised[r]),
            "outcome": str(sr.outcome[r, -1]),
            "failed_at": int(sr.failed_at[r]),
            "failure": sr.failure[r],
            "samples": int(sr.samples[r, -1]),
            "samples_to_converge": sc[r],
            "spectral_radius_lin": float(sr.rho[r, -1]),
            "cost_curve": sr.cost[r],
            "outcome_curve": [str(o) for o in sr.outcome[r]],
        })
    return records


def config_record(res: SyntheticResult) -> dict:
    """``config.json``: every setting, the generator, the versions."""
    import scipy

    import hybridpg_mj

    return {
        "experiment": "synthetic",
        **dataclasses.asdict(res.config),
        "generator": {"n": N_STATE, "p": N_INPUT, "A": "N(0,1) entries, scaled to spectral "
                      f"radius {SPECTRAL_RADIUS}", "B": "N(0,1) entries",
                      "x0s": f"{N_X0} states, N(0, I) scaled to norm {X0_NORM}",
                      "Q": f"{Q_DIAG} I", "R": f"{R_DIAG} I",
                      "f": "ell * x / (1 - 0.9 sin x), elementwise",
                      "draw_order": "A, B, x0s from SeedSequence(seed, (0, ell_index, repeat))"},
        "plant_description": res.systems.family().describe(),
        "reference": "damped Newton on the exact cost over verdict.horizon_s, from K_lin "
                     "and from 0; "
                     "c_ref = min(both, every C(K_m) of both runs)",
        "versions": {"hybridpg_mj": hybridpg_mj.__version__, "numpy": np.__version__,
                     "scipy": scipy.__version__},
    }


def timing_record(res: SyntheticResult) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent)."""
    sr = res.search
    steps = int(sr.samples[:, -1].sum() + sr.eval_samples.sum())
    return {**res.wall_time, "search_env_steps": steps,
            "search_env_steps_per_s": steps / max(res.wall_time["search_s"], 1e-9)}


# ----------------------------------------------------------------------------- figures


def write_figures(res: SyntheticResult, dir_path: Path) -> list[Path]:
    """``fig3a_improvement_vs_ell.png`` and ``fig3b_samples_vs_ell.png`` in ``dir_path``.

    Median lines with 25–75 % bands.  −∞ improvements (failed runs) are drawn at the bottom
    edge, ∞ samples at the top edge; the samples axis is log above 10³ (symlog, so that a
    hybrid run that needs 0 samples is drawn at 0).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hybridpg_mj.experiments.figures import COLORS

    labels = {"hybrid": "hybrid (K_0 = K_lin)", "model_free": "model-free (K_0 = 0)"}
    dir_path = Path(dir_path)
    s = summary(res)
    ells = np.array(s["ells"])
    out = []

    def series(method: str, key: str) -> np.ndarray:
        return np.array([np.nan if row[key] is None else row[key]
                         for row in s["methods"][method]], dtype=float)

    def col(method: str, prefix: str) -> tuple[np.ndarray, ...]:
        return tuple(series(method, f"{prefix}_{q}") for q in ("median", "p25", "p75"))

    # (a) improvement, percent
    imp = {m: [100 * v for v in col(m, "improvement")] for m in METHODS}
    avail = np.array([100 * (np.nan if r["available_improvement_median"] is None
                             else r["available_improvement_median"]) for r in s["systems"]])
    finite = np.concatenate([v[np.isfinite(v)] for m in METHODS for v in imp[m]]
                            + [avail[np.isfinite(avail)], [0.0]])
    lo, hi = finite.min(), finite.max()
    pad = 0.08 * (hi - lo or 1.0)
    bottom, top = lo - pad, hi + pad
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for m in METHODS:
        med, p25, p75 = (np.clip(v, bottom, top) for v in imp[m])
        failed = [round(100 * (1 - r["stabilised_rate"])) for r in s["methods"][m]]
        ax.plot(ells, med, "o-", color=COLORS[m],
                label=f"{labels[m]}; failed {min(failed)}-{max(failed)} %")
        ax.fill_between(ells, p25, p75, color=COLORS[m], alpha=0.25, linewidth=0)
    ax.plot(ells, np.clip(avail, bottom, top), "--", color="tab:green", lw=0.9,
            label="available (C_lin − C_ref) / C_lin, median")
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    ax.set_ylim(bottom, top)
    ax.set_xlabel("ℓ  (f(x) = ℓ x / (1 − 0.9 sin x))")
    ax.set_ylabel("improvement over LQR [%]  (−∞ at the bottom)")
    ax.set_title(f"final cost vs ℓ ({s['runs']} systems per ℓ, preset {s['preset']})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = dir_path / "fig3a_improvement_vs_ell.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    out.append(path)

    # (b) samples to converge
    smp = {m: col(m, "samples") for m in METHODS}
    finite = np.concatenate([v[np.isfinite(v)] for m in METHODS for v in smp[m]] + [[1e3]])
    top = 10 ** np.ceil(np.log10(max(finite.max(), s["sample_budget"]) * 1.5))
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for m in METHODS:
        med, p25, p75 = (np.where(np.isfinite(v), v, top) for v in smp[m])
        ax.plot(ells, med, "o-", color=COLORS[m], label=labels[m])
        ax.fill_between(ells, p25, p75, color=COLORS[m], alpha=0.25, linewidth=0)
    ax.axhline(s["sample_budget"], color="k", lw=0.8, ls=":", label="budget (M iterations)")
    ax.set_yscale("symlog", linthresh=1e3, linscale=0.3)
    ax.set_ylim(0, top * 1.05)
    ax.set_yticks([0] + [10.0**k for k in range(3, int(np.log10(top)) + 1)])
    ax.set_xlabel("ℓ")
    ax.set_ylabel(f"samples to {100 * s['converge_fraction']:g} % of C_lin − C_ref  "
                  "(∞ at the top)")
    ax.set_title("sample complexity: median and 25–75 % band")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = dir_path / "fig3b_samples_vs_ell.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    out.append(path)
    return out


def write_results(res: SyntheticResult, d) -> dict:
    """Write every result file into an open :class:`~hybridpg_mj.experiments.results.ResultsDir`
    ``d``; return the summary."""
    s = summary(res)
    d.json("config.json", config_record(res))
    d.jsonl("runs.jsonl", run_records(res))
    d.json("summary.json", s)
    d.json("timing.json", timing_record(res))
    write_figures(res, d.file("."))
    return s


def summary_table(s: dict) -> str:
    """A short text table of a summary (what the CLI prints)."""

    def pct(x) -> str:
        return "   -inf" if x is None or not np.isfinite(x) else f"{100 * x:6.2f}%"

    def num(x) -> str:
        return "    inf" if x is None or not np.isfinite(x) else f"{x:7.0f}"

    lines = [f"synthetic, preset {s['preset']}, {s['runs']} systems per ell, seed {s['seed']}, "
             f"converged = {100 * s['converge_fraction']:g} % of C_lin - C_ref reached",
             f"{'ell':>7} {'avail':>7} | " + " | ".join(
                 f"{m:^37}" for m in METHODS),
             f"{'':>7} {'':>7} | " + " | ".join(
                 f"{'impr med [p25, p75]':>26} {'stab':>4} {'samp':>7}" for _ in METHODS)]
    for k, ell in enumerate(s["ells"]):
        row = f"{ell:7.4f} {pct(s['systems'][k]['available_improvement_median'])} | "
        row += " | ".join(
            f"{pct(r['improvement_median'])} [{pct(r['improvement_p25'])}, "
            f"{pct(r['improvement_p75'])}] {r['stabilised_rate']:4.0%} {num(r['samples_median'])}"
            for r in (s["methods"][m][k] for m in METHODS))
        lines.append(row)
    return "\n".join(lines)
