"""Theorem 1 of the paper, in numbers: the constants of Assumptions 1–4 and the bounds on ℓ.

(One module: the constants of four assumptions, the three bounds built from them and
the empirical threshold they are compared with are one derivation, kept in one place.)

For a system ``x' = A x + B u + f(x)`` with cost ``(Q, R)`` and a finite initial support,
:func:`assumption_constants` computes what can be computed:

* Assumption 1: ``σ = λ_min(R + Bᵀ Q B)``.  The assumption also asks ``‖Q‖, ‖R‖ ≤ 1``;
  the paper's synthetic cost ``Q = 2I`` breaks it, so the cost is rescaled by
  ``s = 1 / max(1, ‖Q‖, ‖R‖)`` first (the paper's "without loss of generality": scaling
  ``C`` does not move its minimiser) and ``σ`` is that of ``(sQ, sR)``.
* Assumption 2: ``Γ = max(‖A‖, ‖B‖, ‖K_lin‖, 1)`` and a pair ``(c_lin, ρ_lin)`` with
  ``‖(A − B K_lin)^t‖ ≤ c_lin ρ_lin^t``.  Every ``ρ_lin`` in (spectral radius, 1) has its
  smallest ``c_lin(ρ) = max_t ‖Φ^t‖ / ρ^t``; the theorem holds for each such pair, so we
  take the ``ρ_lin`` on a grid that gives the largest bound (:func:`decay_fit`).
* Assumption 3: ``D_0 = max ‖x_0‖`` and ``σ_x = λ_min(E x_0 x_0ᵀ)`` over the support.
* Assumption 4: ``ℓ`` and ``ℓ'``, the Lipschitz constants of ``f`` and of its Jacobian.
  The paper's ``f(x) = ℓ x / (1 − 0.9 sin x)`` is not globally Lipschitz (``f'`` grows
  like ``|x|``), so they are estimated on the ball the closed loop of ``K_lin`` visits
  from the support: ``ℓ_f = max ‖∂f‖``, ``ℓ'_f = max ‖∂f(x) − ∂f(x')‖ / ‖x − x'‖`` over a
  grid (:func:`lipschitz_estimates`).

Theorem 1's sufficient conditions, with ``ρ_0 = (ρ_lin + 1)/2`` and ``c_0 = 2 c_lin`` (the
smallest admissible choices, which give the largest bounds):

* "theorem": the statement with its ``≲`` constants taken as 1,
  ``ℓ ≤ (σσ_x)² (1−ρ_0)^8 / (Γ^9 c_0^15 D_0^4)``, ``ℓ' ≤ (σσ_x)² (1−ρ_0)^8 / (Γ^9 c_0^18 D_0^5)``;
* "appendix": Appendix B's explicit constants, with ``c = 2 c_0`` and ``ρ = (1 + ρ_0)/2``:
  ``ℓ ≤ (σσ_x)² (1−ρ)^8 / (96² Γ^9 c^15 D_0^4)``, ``ℓ' ≤ (σσ_x)² (1−ρ)^8 / (96² Γ^9 c^18 D_0^5)``;
* "stability": Lemma 2's condition alone, ``ℓ ≤ (1 − ρ_0) / (4 c_0)`` (finite cost on Ω).

For the synthetic family ``f = ℓ g`` with ``g(x) = x / (1 − 0.9 sin x)``, so ``ℓ_f = ℓ L_g``
and ``ℓ'_f = ℓ L'_g`` and the theorem's bound on the family parameter is
``min(bound_ℓ / L_g, bound_ℓ' / L'_g)``.  :func:`empirical_threshold` measures the largest
``ℓ`` at which the warm-started search still reaches ``K*``, for comparison.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hybridpg_mj.control import lqr
from hybridpg_mj.experiments import family as syn
from hybridpg_mj.experiments import synthetic
from hybridpg_mj.experiments.common import quantile
from hybridpg_mj.experiments.protocol import Experiment
from hybridpg_mj.plants.analytic import paper_synthetic_f
from hybridpg_mj.search import SearchConfig, policy_search
from hybridpg_mj.search.newton import reference_optima
from hybridpg_mj.verdict import VerdictConfig, remainder_directions


def spectral_norm(M: np.ndarray) -> float:
    return float(np.linalg.norm(M, 2))


def decay_curve(Phi: np.ndarray, rho: float, t_max: int = 20_000) -> np.ndarray:
    """``‖Φ^t‖ / ρ^t`` for ``t = 0, 1, …`` until it is below 1e-3 of its maximum (or t_max)."""
    out = [1.0]
    P = np.eye(Phi.shape[0])
    scale = 1.0
    for _ in range(t_max):
        P = P @ Phi / rho  # (Φ/ρ)^t: no under- or overflow of ρ^t
        v = spectral_norm(P)
        out.append(v)
        scale = max(scale, v)
        if v < 1e-3 * scale and len(out) > 10:
            break
    return np.array(out)


@dataclass(frozen=True)
class DecayFit:
    """``‖Φ^t‖ ≤ c ρ^t`` for all t, with ``c`` the smallest for this ``ρ``."""

    rho: float
    c: float
    spectral_radius: float


def decay_fit(Phi: np.ndarray, rho: float) -> DecayFit:
    """The smallest ``c`` with ``‖Φ^t‖ ≤ c ρ^t`` (``ρ`` must exceed the spectral radius)."""
    sr = float(np.abs(np.linalg.eigvals(Phi)).max())
    if not sr < rho:
        raise ValueError(f"rho {rho} must exceed the spectral radius {sr}")
    return DecayFit(rho=float(rho), c=float(decay_curve(Phi, rho).max()), spectral_radius=sr)


def lipschitz_estimates(f: Callable[[np.ndarray], np.ndarray], n: int, radius: float,
                        per_axis: int = 201, h: float = 1e-5) -> tuple[float, float]:
    """``(ℓ, ℓ')`` of a vectorised ``f: (b, n) -> (b, n)`` on the ball of ``radius``.

    ``ℓ = max ‖∂f(x)‖`` (the Lipschitz constant on a convex set); ``ℓ' = max
    ‖∂f(x + δ e_k) − ∂f(x)‖ / δ`` over neighbouring points of a grid of ``per_axis`` points
    per axis (``per_axis^n`` points: for small n).  Jacobians by central differences.
    """
    axis = np.linspace(-radius, radius, per_axis)
    delta = axis[1] - axis[0]
    grid = np.stack(np.meshgrid(*[axis] * n, indexing="ij"), axis=-1)  # (g,…,g, n)

    def jac(X: np.ndarray) -> np.ndarray:  # (b, n) -> (b, n, n)
        J = np.empty((len(X), n, n))
        for k in range(n):
            e = np.zeros(n)
            e[k] = h
            J[:, :, k] = (f(X + e) - f(X - e)) / (2 * h)
        return J

    Jg = jac(grid.reshape(-1, n)).reshape(*grid.shape[:-1], n, n)
    inside = np.linalg.norm(grid, axis=-1) <= radius
    ell = float(np.linalg.norm(Jg[inside], ord=2, axis=(-2, -1)).max())
    ell_p = 0.0
    for k in range(n):
        a = [slice(None)] * n
        b = [slice(None)] * n
        a[k], b[k] = slice(1, None), slice(None, -1)
        ok = inside[tuple(a)] & inside[tuple(b)]
        dJ = np.linalg.norm(Jg[tuple(a)] - Jg[tuple(b)], ord=2, axis=(-2, -1)) / delta
        ell_p = max(ell_p, float(dJ[ok].max()))
    return ell, ell_p


def visited_radius(A: np.ndarray, B: np.ndarray, K: np.ndarray, x0s: np.ndarray,
                   f: Callable[[np.ndarray], np.ndarray] | None = None, T: int = 200) -> float:
    """``max_t ‖x_t‖`` of ``x' = (A − BK) x + f(x)`` from every state of ``x0s: (m, n)``."""
    X = np.array(x0s, dtype=float)
    Phi = A - B @ K
    r = float(np.linalg.norm(X, axis=1).max())
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(T):
            X = X @ Phi.T + (f(X) if f is not None else 0.0)
            r = max(r, float(np.linalg.norm(X, axis=1).max()))
    return r


@dataclass(frozen=True)
class Bounds:
    """Theorem 1's sufficient bounds on ``(ℓ, ℓ')`` and the radius they hold in."""

    ell: float
    ell_prime: float
    delta: float
    """Radius of the strongly convex region Λ(δ) around K_lin."""


@dataclass(frozen=True)
class AssumptionConstants:
    """The computable quantities of Assumptions 1–4 and Theorem 1 for one system."""

    cost_scale: float
    """``s``: Q and R were multiplied by it so that ``‖sQ‖, ‖sR‖ ≤ 1`` (Assumption 1)."""
    sigma: float
    sigma_x: float
    D0: float
    Gamma: float
    K_lin: np.ndarray
    spectral_radius_lin: float
    rho_lin: float
    c_lin: float
    rho0: float
    c0: float
    radius: float
    """Radius of the ball on which ℓ_f and ℓ'_f were estimated."""
    ell_f: float | None
    ell_prime_f: float | None
    theorem: Bounds
    """The statement's bounds with the ``≲`` constants taken as 1."""
    appendix: Bounds
    """Appendix B's explicit constants (96², c = 2 c_0, ρ = (1 + ρ_0)/2)."""
    stability_ell: float
    """Lemma 2 alone: ``ℓ ≤ (1 − ρ_0) / (4 c_0)``."""


def _bounds(sigma: float, sigma_x: float, Gamma: float, c: float, rho: float, D0: float,
            k: float) -> Bounds:
    """Theorem 1's expressions at ``(c, ρ)``, divided by ``k`` (1 or 96²)."""
    ss = sigma * sigma_x
    return Bounds(
        ell=ss**2 * (1 - rho) ** 8 / (k * Gamma**9 * c**15 * D0**4),
        ell_prime=ss**2 * (1 - rho) ** 8 / (k * Gamma**9 * c**18 * D0**5),
        delta=ss * (1 - rho) ** 4 / (np.sqrt(k) * Gamma**5 * c**7 * D0**2),
    )


def assumption_constants(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, x0s: np.ndarray,
    f: Callable[[np.ndarray], np.ndarray] | None = None, *, radius: float | None = None,
    rho_grid: int = 99, per_axis: int = 201,
) -> AssumptionConstants:
    """Everything of Assumptions 1–4 and Theorem 1 for one system.

    ``A (n, n)``, ``B (n, p)``, ``Q (n, n)``, ``R (p, p)``, ``x0s (m, n)`` the support of
    the uniform initial distribution, ``f`` vectorised ``(b, n) -> (b, n)`` or None (then
    ``ℓ_f``, ``ℓ'_f`` are not estimated).  ``radius`` of the Lipschitz region defaults to
    :func:`visited_radius` of ``K_lin`` on the nonlinear system.  ``ρ_lin`` is chosen on
    ``rho_grid`` points of (spectral radius, 1) to maximise the theorem's bound on ``ℓ``.
    """
    A, B = np.atleast_2d(A).astype(float), np.asarray(B, dtype=float).reshape(len(A), -1)
    Q, R = np.atleast_2d(Q).astype(float), np.atleast_2d(R).astype(float)
    x0s = np.atleast_2d(np.asarray(x0s, dtype=float))
    K = lqr(A, B, Q, R).K
    s = 1.0 / max(1.0, spectral_norm(Q), spectral_norm(R))
    sigma = float(np.linalg.eigvalsh(s * (R + B.T @ Q @ B)).min())
    Sx = x0s.T @ x0s / len(x0s)
    sigma_x = float(np.linalg.eigvalsh(Sx).min())
    D0 = float(np.linalg.norm(x0s, axis=1).max())
    Gamma = max(spectral_norm(A), spectral_norm(B), spectral_norm(K), 1.0)
    Phi = A - B @ K
    sr = float(np.abs(np.linalg.eigvals(Phi)).max())

    best = None
    for frac in np.linspace(0.01, 0.99, rho_grid):
        fit = decay_fit(Phi, sr + frac * (1 - sr))
        rho0, c0 = (fit.rho + 1) / 2, 2 * fit.c
        b = _bounds(sigma, sigma_x, Gamma, c0, rho0, D0, 1.0)
        if best is None or b.ell > best[1].ell:
            best = (fit, b)
    fit, theorem = best
    rho0, c0 = (fit.rho + 1) / 2, 2 * fit.c
    appendix = _bounds(sigma, sigma_x, Gamma, 2 * c0, (1 + rho0) / 2, D0, 96.0**2)

    ell_f = ell_p = None
    if radius is None:
        radius = visited_radius(A, B, K, x0s, f)
    if f is not None:
        ell_f, ell_p = lipschitz_estimates(f, A.shape[0], radius, per_axis)
    return AssumptionConstants(
        cost_scale=s, sigma=sigma, sigma_x=sigma_x, D0=D0, Gamma=Gamma, K_lin=K,
        spectral_radius_lin=sr, rho_lin=fit.rho, c_lin=fit.c, rho0=rho0, c0=c0,
        radius=float(radius), ell_f=ell_f, ell_prime_f=ell_p, theorem=theorem,
        appendix=appendix, stability_ell=(1 - rho0) / (4 * c0),
    )


def family_bound(consts: AssumptionConstants, L_g: float, Lp_g: float, which: str = "theorem"
                 ) -> float:
    """The largest family parameter ``ℓ`` with ``ℓ L_g ≤ bound_ℓ`` and ``ℓ L'_g ≤ bound_ℓ'``."""
    b: Bounds = getattr(consts, which)
    return float(min(b.ell / L_g, b.ell_prime / Lp_g))


# ----------------------------------------------------------------------------- threshold


def threshold_search() -> SearchConfig:
    """The search of the threshold experiment: the default synthetic preset."""
    return syn.default_search()


def threshold_ells() -> tuple[float, ...]:
    """ℓ from 0.01 to 0.16 by factors of √2 (9 values)."""
    return tuple(float(e) for e in np.geomspace(0.01, 0.16, 9))


@dataclass(frozen=True)
class ThresholdConfig:
    """Settings of the empirical-threshold experiment."""

    systems: int = 20
    """Systems per ℓ; the same systems at every ℓ (``common_systems``)."""
    seed: int = 0
    """Root of every generator."""
    ells: tuple[float, ...] = field(default_factory=threshold_ells)
    """The ℓ grid."""
    search: SearchConfig = field(default_factory=threshold_search)
    """Search settings of the warm-started (hybrid) runs."""
    tol: float = 0.01
    """Success: stabilised and ``C(K_M) ≤ (1 + tol) C_ref``."""
    required: float = 0.95
    """Fraction of systems that must succeed at an ℓ."""
    verdict: VerdictConfig = VerdictConfig()


@dataclass(frozen=True)
class ThresholdResult:
    """Per-ℓ success rates, the empirical threshold and the theorem's, per system."""

    config: ThresholdConfig
    success_rate: np.ndarray
    """``(L,)`` fraction of systems whose hybrid run reached ``K*`` within ``tol``."""
    success_rate_tight: np.ndarray
    """``(L,)`` the same within 1e-3."""
    lqr_stabilising_rate: np.ndarray
    """``(L,)`` fraction of systems whose K_lin stabilises the nonlinear system."""
    empirical: float
    """Largest grid ℓ such that every grid ℓ' ≤ ℓ reaches the required rate (nan: none)."""
    empirical_any: float
    """Largest grid ℓ that reaches the required rate."""
    constants: list[AssumptionConstants]
    """Per system (the same at every ℓ)."""
    L_g: float
    Lp_g: float
    """Lipschitz constants of ``g(x) = x / (1 − 0.9 sin x)`` and of its Jacobian (region
    radius: the largest visited radius among the systems)."""
    theorem_bound: np.ndarray
    """``(systems,)`` the theorem's bound on the family ℓ (constants = 1)."""
    appendix_bound: np.ndarray
    stability_bound: np.ndarray
    """``(systems,)`` Lemma 2 alone: ``stability_ell / L_g``."""
    k_star_distance: np.ndarray
    """``(L, systems)`` ``‖K_ref − K_lin‖_F``."""
    wall_time: dict

    def theoretical(self, which: str = "theorem") -> float:
        """The largest ℓ at which the bound covers ``required`` of the systems.

        With the per-system bounds sorted ascending, ``b_(j)`` for the largest ``j`` with
        ``#{b ≥ b_(j)} = N − j + 1 ≥ required · N`` (20 systems, 95 %: the 2nd smallest)."""
        b = np.sort({"theorem": self.theorem_bound, "appendix": self.appendix_bound,
                     "stability": self.stability_bound}[which])
        N = len(b)
        j = int(np.floor(N * (1 - self.config.required) + 1e-9))  # 0-based index
        return float(b[min(j, N - 1)])

    def ratio(self, which: str = "theorem") -> float:
        return self.empirical / self.theoretical(which)


def empirical_threshold(config: ThresholdConfig = ThresholdConfig(),
                        progress: Callable | None = None) -> ThresholdResult:
    """Run the hybrid search on ``systems`` fixed systems at every ℓ (one batch) and find
    the largest ℓ at which it still reaches ``K*``; compute Theorem 1's bound per system."""
    t0 = time.perf_counter()
    cfg, s = config, config.search
    systems = syn.make_systems(np.array(cfg.ells), cfg.systems, cfg.seed, common=True)
    family = systems.family()
    S = systems.size
    ids = np.arange(S)
    k_lin = syn.lqr_gains(systems)
    model = syn.local_model(family, remainder_directions(), cfg.verdict.safety)
    problem = syn.system_problem(systems, model, cfg.verdict)
    c_lin = problem.exact_cost(ids, k_lin)
    opt = reference_optima(problem, k_lin)
    opt0 = reference_optima(problem, np.zeros_like(k_lin))
    Q, R = syn.weights()
    rngs = [syn.run_generator(cfg.seed, 0, int(systems.ell_index[i]), int(systems.repeat[i]))
            for i in ids]
    res = policy_search(problem, k_lin, s, rngs, progress)
    t_search = time.perf_counter()
    c_ref = np.minimum.reduce([opt.cost, opt0.cost, res.cost.min(axis=1)])
    final = res.cost[:, -1]
    ok = res.stabilised & (final <= (1 + cfg.tol) * c_ref)
    ok_tight = res.stabilised & (final <= (1 + 1e-3) * c_ref)
    L = len(cfg.ells)
    by_ell = lambda v: v.reshape(L, cfg.systems)  # noqa: E731  (ℓ-major)
    rate = by_ell(ok).mean(axis=1)
    passing = rate >= cfg.required
    below = np.logical_and.accumulate(passing)
    empirical = float(np.array(cfg.ells)[below].max()) if below.any() else float("nan")
    empirical_any = float(np.array(cfg.ells)[passing].max()) if passing.any() else float("nan")
    K_best = np.where((opt0.cost < opt.cost)[:, None, None], opt0.K, opt.K)
    dist = by_ell(np.linalg.norm((K_best - k_lin).reshape(S, -1), axis=1))

    # the region the trajectories visit: K_lin's closed loop on the nonlinear system at the
    # largest ℓ of the grid (the widest of the family)
    f_max = paper_synthetic_f(max(cfg.ells))
    consts = [assumption_constants(systems.A[k], systems.B[k], Q, R, systems.x0s[k],
                                   radius=visited_radius(systems.A[k], systems.B[k],
                                                         k_lin[k], systems.x0s[k], f_max))
              for k in range(cfg.systems)]
    radius = max(c.radius for c in consts)
    g = paper_synthetic_f(1.0)
    L_g, Lp_g = lipschitz_estimates(g, syn.N_STATE, radius)
    return ThresholdResult(
        config=cfg, success_rate=rate, success_rate_tight=by_ell(ok_tight).mean(axis=1),
        lqr_stabilising_rate=by_ell(np.isfinite(c_lin)).mean(axis=1),
        empirical=empirical, empirical_any=empirical_any, constants=consts, L_g=L_g,
        Lp_g=Lp_g,
        theorem_bound=np.array([family_bound(c, L_g, Lp_g, "theorem") for c in consts]),
        appendix_bound=np.array([family_bound(c, L_g, Lp_g, "appendix") for c in consts]),
        stability_bound=np.array([c.stability_ell / L_g for c in consts]),
        k_star_distance=dist,
        wall_time={"search_s": t_search - t0, "total_s": time.perf_counter() - t0},
    )


def threshold_summary(res: ThresholdResult) -> dict:
    """JSON-ready summary of :func:`empirical_threshold`."""
    cfg = res.config
    consts = res.constants

    def q(v) -> dict:
        v = np.asarray(v, dtype=float)
        return {"min": float(v.min()), "median": quantile(v, 0.5), "max": float(v.max())}

    return {
        "ells": list(cfg.ells),
        "systems": cfg.systems,
        "seed": cfg.seed,
        "tol": cfg.tol,
        "required": cfg.required,
        "success_rate": res.success_rate,
        "success_rate_within_1e-3": res.success_rate_tight,
        "lqr_stabilising_rate": res.lqr_stabilising_rate,
        "k_star_distance_median": np.median(res.k_star_distance, axis=1),
        "empirical_threshold": res.empirical,
        "empirical_threshold_any": res.empirical_any,
        "L_g": res.L_g, "Lp_g": res.Lp_g,
        "theoretical_threshold": {w: res.theoretical(w)
                                  for w in ("theorem", "appendix", "stability")},
        "ratio_empirical_over_theoretical": {w: res.ratio(w)
                                             for w in ("theorem", "appendix", "stability")},
        "ell_prime_binds_rate": float(np.mean(
            [c.theorem.ell_prime / res.Lp_g < c.theorem.ell / res.L_g for c in consts])),
        "per_system_theorem_bound": q(res.theorem_bound),
        "per_system_appendix_bound": q(res.appendix_bound),
        "constants": {
            "cost_scale": consts[0].cost_scale,
            "sigma": q([c.sigma for c in consts]),
            "sigma_x": q([c.sigma_x for c in consts]),
            "D0": q([c.D0 for c in consts]),
            "Gamma": q([c.Gamma for c in consts]),
            "spectral_radius_lin": q([c.spectral_radius_lin for c in consts]),
            "rho_lin": q([c.rho_lin for c in consts]),
            "c_lin": q([c.c_lin for c in consts]),
            "radius": q([c.radius for c in consts]),
            "delta_theorem": q([c.theorem.delta for c in consts]),
        },
    }


def companion_config(config: synthetic.SyntheticConfig, shortcuts: dict) -> ThresholdConfig:
    """``--theory``: Theorem 1's threshold on 20 fixed systems (5 when ``runs`` < 20), the
    run's seed, and the run's ``--iterations`` if given."""
    search = threshold_search()
    if shortcuts.get("search.M") is not None:
        search = dataclasses.replace(search, M=shortcuts["search.M"])
    return ThresholdConfig(systems=5 if config.runs < 20 else 20, seed=config.seed,
                              search=search)


def _run(config: ThresholdConfig, progress: Callable | None = None) -> ThresholdResult:
    return empirical_threshold(config, progress)


SPEC = Experiment(
    name="theory",
    config_type=ThresholdConfig, presets={"default": ThresholdConfig}, run=_run,
    summarise=threshold_summary, out_name=lambda c: "theory", iterations=lambda c: 0)
