"""The verdict: is ``u = -K x`` a stabilising controller of the nonlinear plant from ``x0``?

(One module: the classes, the remainder bound, the certificate and the judge are one
definition; the fixed-window rule it is compared with sits at the end.)

Every evaluated gain gets one of five outcome classes (worst first in :data:`SEVERITY`):

* ``diverged``: the trajectory left the bound, went non-finite, or the simulator faulted;
* ``unstable``: ``ρ(A − B K) ≥ 1`` for the plant's linearisation ``(A, B)`` at the
  equilibrium, whatever the finite trajectory shows (Lyapunov's indirect method: the
  equilibrium is then not asymptotically stable, so a trajectory that passes near it is
  not caught by it);
* ``fell``: bounded and linearly stable, but the trajectory stops contracting towards the
  equilibrium (it settles elsewhere, e.g. the pole hanging below the cart, oscillates, or
  drifts away);
* ``slow``: bounded, linearly stable, still contracting at the horizon cap, not yet
  inside the certified region: a controller with a long transient;
* ``converged``: the trajectory entered a region around the equilibrium in which
  convergence under ``K`` is certified (below).

``fell``, ``unstable`` and ``diverged`` are failures (:data:`FAILED`); ``converged`` and
``slow`` are stabilising controllers.

**The certificate.**  Write the plant's one-step map as ``F(x, u) = A x + B u + g(x, u)``.
:func:`measure_remainder` measures, once per plant, ``γ(s) = safety · max ‖g(z)‖ / ‖z‖``
over ``z = (x, u)`` sampled on spheres of radius ``≤ s`` (a grid of radii).  For a gain
with ``A_K = A − B K`` stable, ``P`` solves ``A_Kᵀ P A_K − P + I = 0``, so the linear part
contracts the norm ``‖x‖_P = √(xᵀ P x)`` by ``ρ_P = √(1 − 1/λ_max(P))`` per step.  In
``{‖x‖_P ≤ c}`` we have ``‖z‖ ≤ s(c) = κ_K c / √λ_min(P)`` with ``κ_K = √(1 + ‖K‖²)``, so

    ‖x⁺‖_P ≤ (ρ_P + √(λ_max/λ_min) κ_K γ(s(c))) ‖x‖_P .

The certified level ``c`` is the largest on the grid with the bracket ``≤ (1 + ρ_P) / 2``:
the set is invariant and every trajectory in it converges at least at that rate.  The
bound on ``g`` is measured, not proved (hence the safety factor, 4 by default).

**The horizon.**  The cost ``C(K)`` is the plain sum over ``horizon_s`` (the first chunk).
A loop that is not decided at the end of a chunk is simulated for another ``chunk_s``, up
to ``max_horizon_s``.  ``fell`` needs evidence: ``‖x‖_P`` is a Lyapunov function of the
linearised loop, so a loop that is being drawn into the equilibrium has a shrinking
*envelope* (the largest ``‖x‖_P`` over a chunk, sampled at :data:`PIECES` points of it).
The first chunk is a transient allowance (saturation and the nonlinearity may first raise
``‖x‖_P``: a loop is never called ``fell`` on its first chunk); from the second chunk on, a
loop whose envelope is not at least ``min_contraction`` below the previous chunk's has
settled elsewhere (the pole hanging, a limit cycle, a drift) and ``fell``; a loop still
undecided at the cap is ``slow``.  Without any extension (``max_horizon_s < horizon_s +
chunk_s``) the only evidence is ``x_T`` against ``x_0``: ``‖x_T‖_P`` must be
``min_contraction`` below ``‖x_0‖_P``.  All horizons are in seconds, converted with the
plant's time step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants import Plant
from hybridpg_mj.rollout import Advance, ClosedLoop, Job, drive

OUTCOMES = ("converged", "slow", "fell", "unstable", "diverged")
"""Outcome classes, from best to worst."""
SEVERITY = {name: i for i, name in enumerate(OUTCOMES)}
FAILED = frozenset({"fell", "unstable", "diverged"})
"""Outcomes of a controller that failed."""
STABILISING = frozenset({"converged", "slow"})


@dataclass(frozen=True)
class VerdictConfig:
    """How a gain is judged (see the module docstring).  Times in seconds."""

    horizon_s: float = 100.0
    """Horizon of the cost ``C(K)`` and of the first check."""
    max_horizon_s: float = 400.0
    """Cap of the automatic extension of undecided loops."""
    chunk_s: float = 100.0
    """Length of each extension."""
    min_contraction: float = 0.01
    """An undecided loop must shrink ``‖x‖_P`` by this fraction per chunk to go on."""
    bound: float = 1e4
    """``|x_t,i| > bound · max(1, ‖x_0‖_∞)`` is divergence."""
    safety: float = 4.0
    """Factor on the measured nonlinear remainder ``γ(s)``."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad field."""
        for name in ("horizon_s", "max_horizon_s", "chunk_s", "bound", "safety"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0) and not (name == "bound"
                                                                and value == math.inf):
                raise InputError(f"verdict.{name} must be finite and > 0, got {value}")
        if self.max_horizon_s > MAX_HORIZON_S:
            raise InputError(f"verdict.max_horizon_s must be <= {MAX_HORIZON_S:g} s, got "
                             f"{self.max_horizon_s}")
        if self.max_horizon_s < self.horizon_s:
            raise InputError(f"verdict.max_horizon_s ({self.max_horizon_s}) must be >= "
                             f"verdict.horizon_s ({self.horizon_s})")
        if not 0 < self.min_contraction < 1:
            raise InputError(f"verdict.min_contraction must be in (0, 1), got "
                             f"{self.min_contraction}")

    def steps(self, dt: float) -> tuple[int, int, int]:
        """``(T, W, chunks)``: horizon and chunk in steps of ``dt``, extension chunks."""
        T = max(1, round(self.horizon_s / dt))
        W = max(1, round(self.chunk_s / dt))
        chunks = max(0, math.floor((self.max_horizon_s - self.horizon_s) / self.chunk_s + 1e-9))
        return T, W, chunks


MAX_HORIZON_S = 1e5
"""The longest horizon (s) a verdict may extend to (2 M steps of 0.05 s per loop)."""


# ----------------------------------------------------------------------------- local model


@dataclass(frozen=True)
class LocalModel:
    """Linearisations and remainder bounds of ``S`` systems at their equilibrium (origin).

    ``A: (S, n, n)``, ``B: (S, n, p)``; ``radii: (k,)`` increasing; ``gamma: (S, k)`` with
    ``‖F(x, u) − A x − B u‖ ≤ gamma[s, j] ‖(x, u)‖`` whenever ``‖(x, u)‖ ≤ radii[j]``
    (measured, with the safety factor).
    """

    A: np.ndarray
    B: np.ndarray
    radii: np.ndarray
    gamma: np.ndarray


RADII = np.logspace(-6, 0.5, 27)
"""Radii of ``z = (x, u)`` at which the remainder is measured."""


def measure_remainder(
    step: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    A: np.ndarray, B: np.ndarray, rng: np.random.Generator, *, directions: int = 256,
    safety: float = 4.0, radii: np.ndarray = RADII,
) -> LocalModel:
    """Measure ``γ(s)`` of ``S`` systems.

    ``step(ids, X, U) -> X'`` is the one-step map of systems ``ids: (b,)``; ``A: (S, n, n)``,
    ``B: (S, n, p)``.  ``directions`` unit vectors ``z`` (the same for every system and
    radius, plus the ``± (n + p)`` coordinate axes) are scaled to each radius; ``γ(s_j)``
    is ``safety`` times the largest ``‖g(z)‖ / ‖z‖`` over the radii ``≤ s_j``.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    S, n, p = B.shape
    Z = rng.standard_normal((directions, n + p))
    Z = np.concatenate([Z / np.linalg.norm(Z, axis=1, keepdims=True),
                        np.eye(n + p), -np.eye(n + p)])
    pts = (radii[:, None, None] * Z[None]).reshape(-1, n + p)  # (k·D, n + p)
    kd = len(pts)
    ids = np.repeat(np.arange(S), kd)
    Zs = np.tile(pts, (S, 1))
    X, U = Zs[:, :n], Zs[:, n:]
    with np.errstate(over="ignore", invalid="ignore"):
        lin = np.einsum("bij,bj->bi", A[ids], X) + np.einsum("bij,bj->bi", B[ids], U)
        g = step(ids, X, U) - lin
        ratio = np.linalg.norm(g, axis=1) / np.linalg.norm(Zs, axis=1)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf).reshape(S, len(radii), -1).max(axis=2)
    gamma = safety * np.maximum.accumulate(ratio, axis=1)
    return LocalModel(A=A, B=B, radii=np.asarray(radii, float), gamma=gamma)


def remainder_directions() -> np.random.Generator:
    """The generator of the remainder measurement's directions: a constant of the benchmark
    (``SeedSequence(0, spawn_key=(3,))``), so that ``γ(s)``, the certificate and with them
    every verdict are properties of the plant, never of an experiment's ``--seed``."""
    return np.random.default_rng(np.random.SeedSequence(0, spawn_key=(3,)))


_MODELS: dict[tuple, LocalModel] = {}
"""Measured local models by plant (description, linearisation, safety); a few at most."""


def plant_local_model(plant: Plant, A: np.ndarray, B: np.ndarray,
                      rng: np.random.Generator | None = None,
                      safety: float = 4.0) -> LocalModel:
    """:func:`measure_remainder` of one plant, whose linearisation is ``(A, B)``.

    Without ``rng`` the directions are :func:`remainder_directions` and the result is
    cached per plant (its description, ``(A, B)`` and ``safety``); an explicit ``rng`` is
    for tests that vary the directions."""
    A, B = np.asarray(A, float), np.asarray(B, float)

    def step(ids: np.ndarray, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return plant.step(X, U)

    if rng is not None:
        return measure_remainder(step, A[None], B[None], rng, safety=safety)
    key = (type(plant).__name__, repr(sorted(plant.describe().items())), A.tobytes(),
           B.tobytes(), float(safety))
    if key not in _MODELS:
        if len(_MODELS) >= 16:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[key] = measure_remainder(step, A[None], B[None], remainder_directions(),
                                         safety=safety)
    return _MODELS[key]


# ----------------------------------------------------------------------------- certificate


@dataclass(frozen=True)
class Certificate:
    """Per gain ``(b,)``: spectral radius, Lyapunov factor and certified level."""

    rho: np.ndarray
    """``ρ(A − B K)`` of the linearisation."""
    L: np.ndarray
    """``(b, n, n)`` with ``P = L Lᵀ`` (zero where ``ρ ≥ 1``): ``‖x‖_P = ‖Lᵀ x‖``."""
    level: np.ndarray
    """Certified region ``{‖x‖_P ≤ level}`` (0: none)."""
    rate: np.ndarray
    """Guaranteed contraction factor per step inside the region, ``(1 + ρ_P) / 2``."""

    def norm(self, X: np.ndarray) -> np.ndarray:
        """``‖x‖_P`` of ``X: (b, n)``."""
        return np.linalg.norm(np.einsum("bji,bj->bi", self.L, X), axis=1)


def spectral_radius(model: LocalModel, systems: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(b,)`` ``ρ(A − B K)`` of gains ``K: (b, p, n)`` of systems ``systems: (b,)``: where it is
    not below 1 the verdict is a failure (``unstable``, or ``diverged``) before any step."""
    return _radius(model.A[systems] - model.B[systems] @ np.asarray(K, float))


def _radius(Acl: np.ndarray) -> np.ndarray:
    """``(b,)`` spectral radii of ``Acl: (b, n, n)``."""
    return np.abs(np.linalg.eigvals(Acl)).max(axis=1)


def certify(model: LocalModel, systems: np.ndarray, K: np.ndarray) -> Certificate:
    """Certificates of gains ``K: (b, p, n)`` of systems ``systems: (b,)``."""
    K = np.asarray(K, float)
    b, p, n = K.shape
    Acl = model.A[systems] - model.B[systems] @ K
    rho = _radius(Acl)
    stable = np.flatnonzero(rho < 1)
    L = np.zeros((b, n, n))
    level = np.zeros(b)
    rate = np.ones(b)
    if stable.size:
        As = Acl[stable]
        # vec(A_Kᵀ P A_K) = (A_Kᵀ ⊗ A_Kᵀ) vec(P) (row-major vec): solve (I − A_Kᵀ⊗A_Kᵀ) p = vec(I)
        At = np.swapaxes(As, 1, 2)
        kron = np.einsum("bij,bkl->bikjl", At, At).reshape(-1, n * n, n * n)
        rhs = np.tile(np.eye(n).reshape(1, n * n, 1), (len(stable), 1, 1))
        P = np.linalg.solve(np.eye(n * n) - kron, rhs).reshape(-1, n, n)
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        lam = np.linalg.eigvalsh(P)
        lmin, lmax = lam[:, 0], lam[:, -1]
        ok = np.isfinite(lmax) & (lmin > 0)
        idx = stable[ok]
        P, lmin, lmax = P[ok], lmin[ok], lmax[ok]
        L[idx] = np.linalg.cholesky(P)
        rho_P = np.sqrt(np.clip(1.0 - 1.0 / lmax, 0.0, 1.0))
        kappa_K = np.sqrt(1.0 + np.linalg.norm(K[idx], ord=2, axis=(1, 2)) ** 2)
        gamma_star = (1.0 - rho_P) / (2.0 * kappa_K * np.sqrt(lmax / lmin))
        g = model.gamma[systems[idx]]  # (k', radii)
        fits = g <= gamma_star[:, None]
        # largest radius index j with every γ up to j below γ* (γ is increasing in j)
        j = np.where(fits[:, 0], fits.cumprod(axis=1).sum(axis=1) - 1, -1)
        has = j >= 0
        s = np.where(has, model.radii[np.maximum(j, 0)], 0.0)
        level[idx] = np.where(has, s * np.sqrt(lmin) / kappa_K, 0.0)
        rate[idx] = 0.5 * (1.0 + rho_P)
    return Certificate(rho=rho, L=L, level=level, rate=rate)


# ----------------------------------------------------------------------------- verdict


@dataclass(frozen=True)
class Judgement:
    """The verdict on ``b`` closed loops."""

    outcome: np.ndarray
    """``(b,)`` str, one of :data:`OUTCOMES`."""
    cost: np.ndarray
    """``(b,)`` the sum over ``horizon_s`` (``+inf`` for a failure)."""
    truncated: np.ndarray
    """``(b,)`` the same sum, finite unless the loop diverged in the first chunk."""
    rho: np.ndarray
    """``(b,)`` ``ρ(A − B K)``."""
    decided_s: np.ndarray
    """``(b,)`` simulated time (s) when the verdict was reached."""
    samples: np.ndarray
    """``(b,)`` transitions simulated."""
    ratio: np.ndarray
    """``(b,)`` ``‖x_T‖ / ‖x_0‖`` at ``horizon_s`` (``inf`` if diverged by then): the number
    a fixed-window rule at that horizon compares with its tolerance."""

    @property
    def failed(self) -> np.ndarray:
        return np.isin(self.outcome, list(FAILED))

    @property
    def stabilising(self) -> np.ndarray:
        return np.isin(self.outcome, list(STABILISING))


def judge(plant: Plant, model: LocalModel, systems: np.ndarray, K: np.ndarray, x0: np.ndarray,
          Q: np.ndarray, R: np.ndarray, config: VerdictConfig = VerdictConfig(), *,
          threads: int | None = None) -> Judgement:
    """Judge gains ``K: (b, p, n)`` from ``x0: (b, n)``; row ``i`` of ``plant`` is system
    ``systems[i]`` of ``model`` (for a single plant, ``systems = zeros(b)``)."""
    K = np.asarray(K, float)
    b = K.shape[0]
    x0 = np.broadcast_to(np.asarray(x0, float), (b, K.shape[2]))
    loop = ClosedLoop(plant, K, x0, Q, R, threads=threads, bound=config.bound)
    return drive(loop, judge_job(loop, np.arange(b), model, systems, K, config, loaded=True))


def judge_job(loop: ClosedLoop, rows: np.ndarray, model: LocalModel, systems: np.ndarray,
              K: np.ndarray, config: VerdictConfig, x0: np.ndarray | None = None, *,
              loaded: bool = False) -> Job:
    """:func:`judge` as a job on ``rows: (b,)`` of a shared ``loop`` (a
    :class:`~hybridpg_mj.rollout.Scheduler` runs many at once); it loads ``K`` from
    ``x0: (b, n)`` there (unless ``loaded``), frees the rows it has decided and returns the
    :class:`Judgement`.  The numbers are those of :func:`judge` alone."""
    K = np.asarray(K, float)
    b = K.shape[0]
    rows = np.asarray(rows, dtype=np.int64)
    systems = np.broadcast_to(np.asarray(systems, dtype=int), (b,))
    if not loaded:
        loop.load(rows, K, x0)
    dt = loop.dt
    T, W, chunks = config.steps(dt)
    cert = certify(model, systems, K)
    v0 = cert.norm(loop.x0[rows])
    envelope = yield from _run_chunk(loop, rows, cert, T, np.ones(b, dtype=bool),
                                     accumulate=True, start=v0)
    with np.errstate(over="ignore", invalid="ignore"):
        diverged = loop.diverged[rows]
        truncated = np.where(diverged, np.inf, loop.cost_of(rows))
        ratio = np.where(diverged, np.inf, np.linalg.norm(loop.x[rows], axis=1)
                         / np.linalg.norm(loop.x0[rows], axis=1))
    code = np.full(b, -1)
    decided_t = np.zeros(b, dtype=np.int64)
    previous = envelope
    for k in range(chunks + 1):
        undecided = code < 0
        div = undecided & loop.diverged[rows]
        code[div] = SEVERITY["diverged"]
        unstable = undecided & ~div & ~(cert.rho < 1)
        code[unstable] = SEVERITY["unstable"]
        undecided = code < 0
        v = cert.norm(loop.x[rows])
        conv = undecided & (v <= cert.level)
        code[conv] = SEVERITY["converged"]
        if k >= 1:  # the first chunk is the transient allowance
            contracting = envelope <= (1.0 - config.min_contraction) * previous
        elif chunks == 0:  # no extension allowed: the only evidence is x_T against x_0
            contracting = v <= (1.0 - config.min_contraction) * v0
        else:
            contracting = np.ones(b, dtype=bool)
        code[undecided & ~conv & ~contracting] = SEVERITY["fell"]
        t = loop.t[rows]
        decided_t[(code >= 0) & (decided_t == 0)] = t[(code >= 0) & (decided_t == 0)]
        undecided = code < 0
        if not undecided.any():
            break
        if k == chunks:
            code[undecided] = SEVERITY["slow"]
            decided_t[undecided] = t[undecided]
            break
        previous = envelope
        envelope = yield from _run_chunk(loop, rows, cert, W, undecided, accumulate=False,
                                         start=v)
    samples = loop.t[rows].copy()
    loop.release(rows)
    outcome = np.array(OUTCOMES, dtype=object)[code].astype(str)
    failed = np.isin(outcome, list(FAILED))
    return Judgement(outcome=outcome, cost=np.where(failed, np.inf, truncated),
                     truncated=truncated, rho=cert.rho, decided_s=decided_t * dt,
                     samples=samples, ratio=ratio)


PIECES = 10
"""Each chunk is simulated in this many pieces; ``‖x‖_P`` at their ends is its envelope."""


def _run_chunk(loop: ClosedLoop, rows: np.ndarray, cert: Certificate, steps: int,
               chosen: np.ndarray, *, accumulate: bool, start: np.ndarray) -> Job:
    """Advance ``rows[chosen]`` by ``steps`` transitions; return ``(b,)`` the chunk's
    envelope, the largest ``‖x‖_P`` at its start (``start``) and at the ends of its
    :data:`PIECES` pieces (the same arithmetic as one call: the pieces only add samples of
    the norm).  The rows not chosen (decided) are freed first."""
    loop.release(rows[~chosen])
    envelope = np.array(start, dtype=float)
    bounds = np.linspace(0, steps, min(PIECES, steps) + 1).round().astype(int)
    for i, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        yield Advance(rows[chosen], int(hi - lo), accumulate=accumulate,
                      final_term=i == len(bounds) - 2)
        with np.errstate(over="ignore", invalid="ignore"):
            envelope = np.fmax(envelope, cert.norm(loop.x[rows]))
    return envelope


def worst(outcomes: np.ndarray, axis: int = -1) -> np.ndarray:
    """The worst outcome along ``axis`` of a str array."""
    codes = np.vectorize(SEVERITY.__getitem__, otypes=[int])(outcomes)
    return np.array(OUTCOMES)[codes.max(axis=axis)]


# ----------------------------------------------------------------------------- fixed windows


@dataclass(frozen=True)
class FixedWindows:
    """The fixed-window rule's raw numbers for ``b`` loops at horizons ``horizons_s``."""

    horizons_s: tuple[float, ...]
    cost: np.ndarray
    """``(b,)`` the sum over the first horizon."""
    ratio: np.ndarray
    """``(b, h)`` ``‖x_T‖ / ‖x_0‖`` at each horizon (``inf`` once diverged)."""

    def stabilised(self, tol: float) -> np.ndarray:
        """``(b, h)`` the rule ``‖x_T‖ ≤ tol ‖x_0‖`` (and bounded) at each horizon."""
        return self.ratio <= tol


def fixed_windows(plant: Plant, K: np.ndarray, x0: np.ndarray, Q: np.ndarray, R: np.ndarray,
                  horizons_s: tuple[float, ...] = (100.0, 400.0), *, bound: float = 1e4,
                  threads: int | None = None) -> FixedWindows:
    """Roll ``K: (b, p, n)`` out from ``x0`` to each horizon (s, increasing) in one pass."""
    steps = [max(1, round(h / plant.dt)) for h in horizons_s]
    loop = ClosedLoop(plant, K, x0, Q, R, threads=threads, bound=bound)
    x0n = np.linalg.norm(loop.x0, axis=1)
    ratio, done, cost = [], 0, None
    for k, T in enumerate(steps):
        loop.run(T - done, accumulate=k == 0)
        done = T
        if cost is None:
            cost = loop.cost
        with np.errstate(over="ignore", invalid="ignore"):
            r = np.linalg.norm(loop.x, axis=1) / x0n
        ratio.append(np.where(loop.diverged, np.inf, r))
    return FixedWindows(tuple(horizons_s), cost, np.stack(ratio, axis=1))
