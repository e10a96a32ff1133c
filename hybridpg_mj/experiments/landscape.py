"""Cost landscapes of the paper's Examples 1 and 2 (Figures 1, 2 and 5).

Example 1 is the scalar plant ``x' = 0.5 x + u + 0.01 x / (1 + 0.9 sin x)``: its cost
``C(K)`` has many local minima, yet gradient descent from the LQR gain of the linear
part reaches the global one.  Example 2 is the 2-D plant with three "contracting
points": gains that park the state at one of them form a ring, and the finite-cost
gains inside it are an island cut off from the component holding K_lin and K*.

The cost of a gain is :func:`hybridpg_mj.rollout.evaluate`'s: a finite horizon ``T``,
and ``+inf`` unless ``‖x_T‖ ≤ 10⁻³ ‖x_0‖`` (a state parked at a contracting point has
infinite cost).  Convention: ``u = -K x``.

The compute functions (:func:`example1_landscape`, :func:`example2_landscape`,
:func:`example2_scaling`) return results and never print, save or plot;
:func:`write_landscape` writes ``summary.json``, ``details.json`` and the figures.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.ndimage
import scipy.optimize

from hybridpg_mj.control.lqr import lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import write_json
from hybridpg_mj.plants.analytic import SyntheticPlant
from hybridpg_mj.rollout import evaluate

# --------------------------------------------------------------------------- plants

EXAMPLE2_POINTS = np.array([[3.0, 0.0], [4.5, -3.0], [5.0, -1.0]])
"""The contracting points ``x_i`` of Example 2, ``(3, 2)``."""
EXAMPLE2_STRENGTHS = np.array([0.1, 0.7, 0.9])
"""Their strengths ``α_i`` at scale 1, ``(3,)``."""
EXAMPLE2_GAINS = np.array([[-1.0, -0.2], [0.0, 0.7], [-0.2, 0.5]])
"""The gains ``K_i`` written in ``f``, ``(3, 2)``.

With ``u = -K x`` and the formula as printed, point ``i`` holds the state when
``(K + K_i) x_i ≈ 0`` — a line in the ``(K1, K2)`` plane, so the three activated sets are
tongues along three lines, which together make the paper's "ring".
"""


def example1_plant() -> tuple[SyntheticPlant, np.ndarray, np.ndarray, np.ndarray]:
    """Example 1: ``x' = 0.5 x + u + 0.01 x / (1 + 0.9 sin x)``; returns ``(plant, x0 (1,), Q, R)``.

    ``x0 = 50``, ``Q = 10``, ``R = 1``; ``|f(x)| ≤ 0.1 |x|``.
    """

    def f(X: np.ndarray) -> np.ndarray:
        return 0.01 * X / (1.0 + 0.9 * np.sin(X))

    plant = SyntheticPlant(np.array([[0.5]]), np.array([[1.0]]), f, name="example1")
    return plant, np.array([50.0]), np.array([[10.0]]), np.array([[1.0]])


def example2_matrices(scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Example 2's linear part at ``scale`` s: ``(I + s (A - I): (2, 2), s B: (2, 1))``."""
    if not 0.0 < scale <= 1.0:
        raise InputError(f"scale must be in (0, 1], got {scale}")
    c, s_ = math.cos(0.2), math.sin(0.2)
    A = 0.95 * np.array([[c, -s_], [s_, c]])
    B = np.array([[0.2], [0.15]])
    return np.eye(2) + scale * (A - np.eye(2)), scale * B


def example2_plant(
    scale: float = 1.0,
) -> tuple[SyntheticPlant, np.ndarray, np.ndarray, np.ndarray]:
    """Example 2 (the paper's 2-D plant), returns ``(plant, x0 (2,), Q (2, 2), R (1, 1))``.

    ``f(x) = Σ_i [α_i (x_i − x) − (A − I) x − B K_i x] / (‖x − x_i‖² + 1)² + f0`` with
    ``f0`` chosen so that ``f(0) = 0`` exactly, ``x0 = (5, −6)``, ``R = 0.5``,
    ``Q = [[1, −0.999], [−0.999, 1]]``.

    ``scale`` s ∈ (0, 1] is the paper's remark that the phenomenon survives small ``f``:
    ``A → I + s (A − I)``, ``B → s B``, ``α_i → s α_i`` (one factor for all three), with
    ``f`` written in terms of the scaled ``A`` and ``B``.  Then ``f`` itself scales by s and
    ``x' − x = s · (x' − x at s = 1)`` for every gain: the scaled plant is the same vector
    field advanced with a step s times shorter.  Its fixed points are the same and a
    contracting point stays contracting (Jacobian eigenvalues ``1 + s (λ − 1)``), so the
    disconnected finite-cost set survives, provided the horizon grows like ``1 / s``
    (checked numerically by :func:`example2_scaling`).  ``‖f‖`` and its Lipschitz constant
    shrink like s, while ``‖A − I‖`` and ``‖B‖`` shrink with it.
    """
    A, B = example2_matrices(scale)
    alpha = scale * EXAMPLE2_STRENGTHS
    # M_i = (A - I) + B K_i, so the i-th numerator is α_i (x_i - x) - M_i x.
    M = [A - np.eye(2) + B @ EXAMPLE2_GAINS[i][None, :] for i in range(3)]
    pts = EXAMPLE2_POINTS

    def bumps(X: np.ndarray) -> np.ndarray:
        # Column by column, elementwise only: a row's value does not depend on its batch.
        x1, x2 = X[:, 0], X[:, 1]
        out1 = np.zeros_like(x1)
        out2 = np.zeros_like(x2)
        for i in range(3):
            d1, d2 = x1 - pts[i, 0], x2 - pts[i, 1]
            w = d1 * d1 + d2 * d2 + 1.0
            w = 1.0 / (w * w)
            out1 += (-alpha[i] * d1 - (M[i][0, 0] * x1 + M[i][0, 1] * x2)) * w
            out2 += (-alpha[i] * d2 - (M[i][1, 0] * x1 + M[i][1, 1] * x2)) * w
        return np.stack([out1, out2], axis=1)

    f0 = -bumps(np.zeros((1, 2)))[0]

    def f(X: np.ndarray) -> np.ndarray:
        return bumps(X) + f0

    plant = SyntheticPlant(A, B, f, name=f"example2(s={scale:g})")
    Q = np.array([[1.0, -0.999], [-0.999, 1.0]])
    return plant, np.array([5.0, -6.0]), Q, np.array([[0.5]])


# --------------------------------------------------------------------------- helpers


def _costs_1d(plant: SyntheticPlant, x0: np.ndarray, T: int, Q, R) -> Callable:
    """``C: (m,) -> (m,)`` for scalar gains, one vectorised batch per call."""

    def C(k: np.ndarray) -> np.ndarray:
        k = np.asarray(k, dtype=float).reshape(-1)
        return evaluate(plant, k[:, None, None], x0, T, Q, R).costs

    return C


def local_minima(costs: np.ndarray) -> np.ndarray:
    """Indices ``(j,)`` of strict local minima of a sampled curve ``costs: (m,)``.

    Only points whose two neighbours are finite count, so an edge of a finite run is
    never a minimum.
    """
    c = np.asarray(costs, dtype=float)
    mid, left, right = c[1:-1], c[:-2], c[2:]
    ok = np.isfinite(mid) & np.isfinite(left) & np.isfinite(right)
    return np.flatnonzero(ok & (mid < left) & (mid < right)) + 1


@dataclass(frozen=True)
class DescentResult:
    """End points of gradient descent from ``s`` starts, all ``(s,)``."""

    k: np.ndarray
    """Last iterate (the last finite one for a run that left the finite-cost set)."""
    converged: np.ndarray
    """``|k_{t+1} − k_{t−1}| < step_tol``: at a fixed point or a 2-cycle of the step."""
    left: np.ndarray
    """A finite-difference probe had infinite cost: the run left the finite-cost set."""
    iterations: np.ndarray
    """Iterations taken by each run."""


def gradient_descent(
    cost: Callable[[np.ndarray], np.ndarray],
    k0: np.ndarray,
    *,
    lr: float,
    fd_eps: float,
    max_iters: int,
    step_tol: float,
) -> DescentResult:
    """Plain fixed-step descent ``k ← k − lr · ∂C/∂k`` on scalar gains, ``k0: (s,)``.

    The derivative is central finite differences of ``cost: (m,) -> (m,)``; each
    iteration evaluates ``k ± fd_eps`` of every still-running start in one call.
    """
    k = np.array(k0, dtype=float).reshape(-1)
    s = k.size
    prev = np.full(s, np.nan)  # k_{t-1}
    running = np.ones(s, dtype=bool)
    converged = np.zeros(s, dtype=bool)
    left = np.zeros(s, dtype=bool)
    iters = np.zeros(s, dtype=int)
    for _ in range(max_iters):
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        kk = k[idx]
        c = cost(np.concatenate([kk + fd_eps, kk - fd_eps]))
        with np.errstate(invalid="ignore"):
            g = (c[: idx.size] - c[idx.size :]) / (2.0 * fd_eps)
        bad = ~np.isfinite(g)
        left[idx[bad]] = True
        running[idx[bad]] = False
        good = idx[~bad]
        new = k[good] - lr * g[~bad]
        # Stop at a fixed point or a 2-cycle of the step map (k_{t+1} = k_{t-1}): a
        # fixed step bouncing across a sharp minimum is as stuck as one resting in it.
        done = np.abs(new - prev[good]) < step_tol
        prev[good] = k[good]
        k[good] = new
        iters[good] += 1
        converged[good[done]] = True
        running[good[done]] = False
    return DescentResult(k=k, converged=converged, left=left, iterations=iters)


# --------------------------------------------------------------------------- Example 1


@dataclass(frozen=True)
class Example1Config:
    """Grid, horizon and descent settings of Example 1."""

    k_range: tuple[float, float] = (-0.6, 1.7)
    """Grid of K.  The closed-loop factor is ``0.5 − K + 0.01/(1 + 0.9 sin x)`` with the
    last term in ``[0.0053, 0.1]``, so ``K < −0.495`` or ``K > 1.6`` diverges for sure:
    the grid shows every finite-cost K (its ends are checked to be infinite)."""
    n_grid: int = 23001
    """Grid points (spacing 1e-4 by default)."""
    T: int = 1000
    """Horizon of every rollout."""
    lr: float = 3e-7
    """Fixed descent step on C (cost ~2.6e4): ``lr · C''(K*) ≈ 0.017``, close to gradient
    flow.  How many starts stick depends on it: larger steps jump over the small spurious
    minima (at 1e-6 none of 50 sticks) and, from the jagged ends of the range, out of the
    finite-cost set; ``details.json`` records a sweep."""
    fd_eps: float = 1e-6
    """Half-width of the central finite difference."""
    max_iters: int = 1500
    """Iterations before a run counts as unconverged."""
    step_tol: float = 1e-6
    """A run has converged when ``|k_{t+1} − k_{t−1}|`` falls below this."""
    n_starts: int = 50
    """Starting points, evenly spaced (cell midpoints) over the finite-cost range."""
    k_tol: float = 1e-3
    """A converged run within this of K* has reached K*."""


_OUTCOMES = ("global", "spurious", "left", "unconverged")


@dataclass(frozen=True)
class Example1Result:
    """Example 1's landscape; grids ``(m,)``, descent arrays ``(n_starts,)``."""

    k_grid: np.ndarray
    costs: np.ndarray
    """``C(K)`` on the grid, ``+inf`` where not stabilising."""
    minima: np.ndarray
    """Grid indices of the strict local minima of the finite-cost curve."""
    k_lin: float
    k_star: float
    c_lin: float
    c_star: float
    finite_k_range: tuple[float, float]
    lin_descent_k: float
    """Where descent from K_lin ended."""
    lin_descent_converged: bool
    starts: np.ndarray
    descent_k: np.ndarray
    outcome: np.ndarray
    """Per start: ``"global"``, ``"spurious"`` (converged — to a fixed point or a 2-cycle
    across a sharp minimum — away from K*), ``"left"`` (the finite-cost set) or
    ``"unconverged"``."""
    config: Example1Config

    @property
    def n_local_minima(self) -> int:
        return int(self.minima.size)

    def summary(self) -> dict:
        """The summary: exactly the keys the runner and tests use."""
        return {
            "k_lin": self.k_lin,
            "k_star": self.k_star,
            "c_lin": self.c_lin,
            "c_star": self.c_star,
            "n_local_minima": self.n_local_minima,
            "finite_k_range": list(self.finite_k_range),
            "descent_from_k_lin_reaches_k_star": bool(
                self.lin_descent_converged
                and abs(self.lin_descent_k - self.k_star) < self.config.k_tol
            ),
            "descent_from_elsewhere_stuck": int(np.count_nonzero(self.outcome == "spurious")),
        }

    def outcome_counts(self) -> dict[str, int]:
        """How many of the starts ended in each outcome."""
        return {n: int(np.count_nonzero(self.outcome == n)) for n in _OUTCOMES}


def example1_landscape(config: Example1Config = Example1Config()) -> Example1Result:
    """Cost over a K grid (one batch), K_lin, K*, local minima, descent from K_lin and starts."""
    plant, x0, Q, R = example1_plant()
    cfg = config
    C = _costs_1d(plant, x0, cfg.T, Q, R)
    k_grid = np.linspace(*cfg.k_range, cfg.n_grid)
    costs = C(k_grid)
    finite = np.isfinite(costs)
    if not finite.any():
        raise InputError("no gain on the grid has finite cost; widen k_range or raise T")
    if finite[0] or finite[-1]:
        raise InputError(f"k_range {cfg.k_range} cuts the finite-cost set; widen it")

    k_lin = float(lqr(plant.A, plant.B, Q, R).K[0, 0])
    c_lin = float(C(np.array([k_lin]))[0])

    i = int(np.argmin(costs))
    lo, hi = k_grid[max(i - 1, 0)], k_grid[min(i + 1, cfg.n_grid - 1)]
    opt = scipy.optimize.minimize_scalar(
        lambda k: float(C(np.array([k]))[0]),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": 1e-9},
    )
    if opt.fun <= costs[i]:
        k_star, c_star = float(opt.x), float(opt.fun)
    else:
        k_star, c_star = float(k_grid[i]), float(costs[i])

    fin_k = k_grid[finite]
    finite_range = (float(fin_k.min()), float(fin_k.max()))
    n = cfg.n_starts
    starts = finite_range[0] + (np.arange(n) + 0.5) * (finite_range[1] - finite_range[0]) / n

    lin_end, lin_conv, k_end, outcome = _example1_descent(C, k_lin, k_star, starts, cfg, cfg.lr)
    return Example1Result(
        k_grid=k_grid,
        costs=costs,
        minima=local_minima(costs),
        k_lin=k_lin,
        k_star=k_star,
        c_lin=c_lin,
        c_star=c_star,
        finite_k_range=finite_range,
        lin_descent_k=lin_end,
        lin_descent_converged=lin_conv,
        starts=starts,
        descent_k=k_end,
        outcome=outcome,
        config=cfg,
    )


def _example1_descent(
    C: Callable[[np.ndarray], np.ndarray],
    k_lin: float,
    k_star: float,
    starts: np.ndarray,
    cfg: Example1Config,
    lr: float,
) -> tuple[float, bool, np.ndarray, np.ndarray]:
    """Descent from K_lin and ``starts: (s,)`` in one batch.

    Returns ``(end of the K_lin run, whether it converged, ends (s,), outcomes (s,))``.
    """
    d = gradient_descent(
        C,
        np.concatenate([[k_lin], starts]),
        lr=lr,
        fd_eps=cfg.fd_eps,
        max_iters=cfg.max_iters,
        step_tol=cfg.step_tol,
    )
    k_end, conv, left = d.k[1:], d.converged[1:], d.left[1:]
    near = np.abs(k_end - k_star) < cfg.k_tol
    outcome = np.where(
        left, "left", np.where(~conv, "unconverged", np.where(near, "global", "spurious"))
    )
    return float(d.k[0]), bool(d.converged[0]), k_end, outcome


def example1_step_sweep(result: Example1Result, lrs: tuple[float, ...]) -> dict[float, dict]:
    """Re-run the descents of ``result`` with other fixed steps; ``{lr: outcome counts}``.

    How many starts stick at a spurious minimum depends on the step: a large one jumps
    over the small minima (or out of the finite-cost set).
    """
    plant, x0, Q, R = example1_plant()
    cfg = result.config
    C = _costs_1d(plant, x0, cfg.T, Q, R)
    out: dict[float, dict] = {}
    for lr in lrs:
        lin_end, lin_conv, _, outcome = _example1_descent(
            C, result.k_lin, result.k_star, result.starts, cfg, lr
        )
        counts = {n: int(np.count_nonzero(outcome == n)) for n in _OUTCOMES}
        counts["k_lin_reaches_k_star"] = bool(lin_conv and abs(lin_end - result.k_star) < cfg.k_tol)
        out[float(lr)] = counts
    return out


# --------------------------------------------------------------------------- Example 2


@dataclass(frozen=True)
class Example2Config:
    """Grid and horizons of Example 2."""

    k1_range: tuple[float, float] = (-2.0, 1.5)
    k2_range: tuple[float, float] = (-1.5, 2.0)
    """The window of Figure 2.  It holds K_lin, K*, the whole ring of activated gains and
    the finite island inside it, but the finite-cost set extends beyond it (the stability
    triangle of the linearisation reaches K ≈ (−37, 75) and (8, 1.7)): components that
    touch the window's edge may join outside it."""
    n_grid: int = 300
    """Points per axis."""
    T: int = 400
    """Horizon at scale 1 (``ceil(T / scale)`` is used)."""
    t_limit: int = 100
    """Figure 5 plots ``‖x_t‖²`` at this t at scale 1 (``round(t_limit / scale)``)."""
    scale: float = 1.0
    """The factor s of :func:`example2_plant`."""
    min_component_frac: float = 1e-3
    """Components smaller than this fraction of the grid are ignored."""
    refine: bool = True
    """Refine K* from the grid argmin with Nelder–Mead on the exact cost."""


@dataclass(frozen=True)
class Example2Result:
    """Example 2's landscape; maps are ``(n_grid, n_grid)`` indexed ``[i1, i2]``."""

    k1: np.ndarray
    k2: np.ndarray
    costs: np.ndarray
    """``C(K)``, ``+inf`` where not stabilising."""
    labels: np.ndarray
    """Component label of each finite cell, 0 for infinite cells and small components."""
    limit_sq: np.ndarray
    """``‖x_t‖²`` at ``t = t_limit / scale`` (Figure 5); ``inf`` where it diverged."""
    k_lin: np.ndarray
    k_star: np.ndarray
    c_lin: float
    c_star: float
    n_finite_components: int
    """Components of the finite-cost set in the window (8-connected, large ones only)."""
    n_enclosed_components: int
    """Of those, how many do not touch the window's edge (cannot join outside it)."""
    same_component: bool
    config: Example2Config

    @property
    def n_components_lower_bound(self) -> int:
        """Components the whole finite-cost set certainly has, whatever lies outside."""
        touching = self.n_finite_components - self.n_enclosed_components
        return self.n_enclosed_components + min(touching, 1)

    def summary(self) -> dict:
        """The summary: the keys the runner and tests use."""
        return {
            "k_lin": self.k_lin.tolist(),
            "k_star": self.k_star.tolist(),
            "c_lin": self.c_lin,
            "c_star": self.c_star,
            "n_finite_components": self.n_finite_components,
            "same_component": self.same_component,
        }


def finite_components(finite: np.ndarray, min_frac: float) -> tuple[np.ndarray, int, int]:
    """Label ``finite: (N1, N2)`` bool; return ``(labels, n_large, n_enclosed)``.

    8-connectivity (two cells touching at a corner are joined), so a count of several
    components never rests on a one-cell diagonal gap.  Components below ``min_frac`` of
    the grid get label 0; the rest are renumbered 1..n_large.  ``n_enclosed`` counts the
    large ones that do not touch the grid's edge.
    """
    raw, n = scipy.ndimage.label(finite, structure=np.ones((3, 3), dtype=int))
    sizes = np.bincount(raw.ravel(), minlength=n + 1)
    keep = np.flatnonzero(sizes >= min_frac * finite.size)
    keep = keep[keep > 0]
    relabel = np.zeros(n + 1, dtype=int)
    relabel[keep] = np.arange(1, keep.size + 1)
    labels = relabel[raw]
    edge = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    n_enclosed = int(keep.size - np.count_nonzero(edge > 0))
    return labels, int(keep.size), n_enclosed


def state_at(plant: SyntheticPlant, K: np.ndarray, x0: np.ndarray, t: int) -> np.ndarray:
    """``x_t`` of the closed loops ``u = -K x``, ``K: (b, p, n)`` -> ``(b, n)``, one batch."""
    K = np.asarray(K, dtype=float)
    sim = plant.simulator(K.shape[0])
    sim.set_state(np.broadcast_to(x0, (K.shape[0], plant.n)))
    x = sim.state()
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(t):
            sim.step(-np.einsum("bpn,bn->bp", K, x))
            x = sim.state()
    return x


def _cell(k1: np.ndarray, k2: np.ndarray, K: np.ndarray) -> tuple[int, int]:
    return int(np.abs(k1 - K[0]).argmin()), int(np.abs(k2 - K[1]).argmin())


def example2_landscape(config: Example2Config = Example2Config()) -> Example2Result:
    """Finite-cost set and ``‖x_t‖²`` map over the (K1, K2) grid, each in one batch."""
    cfg = config
    plant, x0, Q, R = example2_plant(cfg.scale)
    T = math.ceil(cfg.T / cfg.scale)
    k1 = np.linspace(*cfg.k1_range, cfg.n_grid)
    k2 = np.linspace(*cfg.k2_range, cfg.n_grid)
    G1, G2 = np.meshgrid(k1, k2, indexing="ij")
    K = np.stack([G1.ravel(), G2.ravel()], axis=1)[:, None, :]  # (N², 1, 2)
    shape = (cfg.n_grid, cfg.n_grid)

    costs = evaluate(plant, K, x0, T, Q, R).costs.reshape(shape)
    x_t = state_at(plant, K, x0, round(cfg.t_limit / cfg.scale))
    with np.errstate(over="ignore", invalid="ignore"):
        limit_sq = np.sum(x_t * x_t, axis=1)
    limit_sq = np.where(np.isfinite(limit_sq), limit_sq, np.inf).reshape(shape)

    labels, n_comp, n_enclosed = finite_components(np.isfinite(costs), cfg.min_component_frac)

    def C(k: np.ndarray) -> float:
        return float(
            evaluate(plant, np.asarray(k, dtype=float)[None, None, :], x0, T, Q, R).costs[0]
        )

    k_lin = lqr(plant.A, plant.B, Q, R).K[0]
    c_lin = C(k_lin)
    i = np.unravel_index(int(np.argmin(costs)), shape)
    k_star, c_star = np.array([k1[i[0]], k2[i[1]]]), float(costs[i])
    if cfg.refine and math.isfinite(c_star):
        h = np.array([k1[1] - k1[0], k2[1] - k2[0]])
        opt = scipy.optimize.minimize(
            C,
            k_star,
            method="Nelder-Mead",
            options={
                "initial_simplex": np.array([k_star, k_star + [h[0], 0], k_star + [0, h[1]]]),
                "xatol": 1e-6,
                "fatol": 1e-9 * c_star,
                "maxfev": 400,
            },
        )
        if opt.fun < c_star:
            k_star, c_star = np.asarray(opt.x, dtype=float), float(opt.fun)

    lab_lin = labels[_cell(k1, k2, k_lin)]
    lab_star = labels[_cell(k1, k2, k_star)]
    return Example2Result(
        k1=k1,
        k2=k2,
        costs=costs,
        labels=labels,
        limit_sq=limit_sq,
        k_lin=np.asarray(k_lin, dtype=float),
        k_star=k_star,
        c_lin=c_lin,
        c_star=c_star,
        n_finite_components=n_comp,
        n_enclosed_components=n_enclosed,
        same_component=bool(lab_lin > 0 and lab_lin == lab_star),
        config=cfg,
    )


def example2_scaling(
    scales: tuple[float, ...] = (0.5, 0.25),
    config: Example2Config = Example2Config(n_grid=200, refine=False),
) -> dict[float, dict]:
    """The paper's small-``f`` remark: Example 2's components at each scale s.

    Returns ``{s: {"n_finite_components", "n_enclosed_components",
    "n_components_lower_bound", "same_component", "k_lin"}}`` (the same window, horizons
    ``T / s``).
    """
    out: dict[float, dict] = {}
    for s in scales:
        r = example2_landscape(dataclasses.replace(config, scale=float(s)))
        out[float(s)] = {
            "n_finite_components": r.n_finite_components,
            "n_enclosed_components": r.n_enclosed_components,
            "n_components_lower_bound": r.n_components_lower_bound,
            "same_component": r.same_component,
            "k_lin": r.k_lin.tolist(),
        }
    return out


# --------------------------------------------------------------------------- output

QUICK_EXAMPLE1 = Example1Config(n_grid=4601, T=400, max_iters=1500)
QUICK_EXAMPLE2 = Example2Config(n_grid=120)


def _plot_example1(r: Example1Result, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    fin = np.isfinite(r.costs)
    ax.semilogy(r.k_grid[fin], r.costs[fin], lw=0.7, color="tab:blue", label="C(K)")
    ax.plot(
        r.k_grid[r.minima],
        r.costs[r.minima],
        ".",
        ms=3,
        color="tab:orange",
        label=f"local minima ({r.n_local_minima})",
    )
    ax.axvline(r.k_lin, color="magenta", lw=1.0, label=f"$K_{{lin}}$ = {r.k_lin:.4f}")
    ax.axvline(r.k_star, color="green", lw=1.0, ls="--", label=f"$K^*$ = {r.k_star:.4f}")
    ax.set_xlabel("K")
    ax.set_ylabel("cost C(K)")
    ax.set_title("Example 1: cost landscape")
    ax.legend(fontsize=8)
    fig.tight_layout()
    name = "fig1_example1_cost.png"
    fig.savefig(out_dir / name, dpi=150)
    plt.close(fig)
    return [name]


def _plot_example2(r: Example2Result, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    extent = [r.k1[0], r.k1[-1], r.k2[0], r.k2[-1]]
    names = []

    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    with np.errstate(divide="ignore"):
        logc = np.where(np.isfinite(r.costs), np.log10(r.costs), np.nan)
    im = ax.imshow(logc.T, origin="lower", extent=extent, aspect="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label="log10 C(K)  (white: infinite)")
    ax.plot(*r.k_lin, "o", color="magenta", ms=6, label="$K_{lin}$")
    ax.plot(*r.k_star, "*", color="green", ms=9, label="$K^*$")
    ax.set_xlabel("$K_1$")
    ax.set_ylabel("$K_2$")
    ax.set_title(f"Example 2 (s={r.config.scale:g}): {r.n_finite_components} finite components")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    names.append("fig2_example2_finite_set.png")
    fig.savefig(out_dir / names[-1], dpi=150)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    cap = 40.0  # above every contracting point's ‖x_i‖² (9, 29.25, 26): diverging
    cmap = plt.get_cmap("magma").with_extremes(over="lightgrey", bad="lightgrey")
    shown = np.where(np.isfinite(r.limit_sq), r.limit_sq, np.nan)
    im = ax.imshow(
        shown.T, origin="lower", extent=extent, aspect="auto", cmap=cmap, vmin=0.0, vmax=cap
    )
    fig.colorbar(im, ax=ax, extend="max", label=f"‖x_t‖²  (grey: > {cap:g}, diverging)")
    ax.set_xlabel("$K_1$")
    ax.set_ylabel("$K_2$")
    t = round(r.config.t_limit / r.config.scale)
    ax.set_title(f"Example 2: squared norm of $x_{{{t}}}$")
    fig.tight_layout()
    names.append("fig5_example2_limit_state.png")
    fig.savefig(out_dir / names[-1], dpi=150)
    plt.close(fig)
    return names


def write_landscape(
    example: int,
    out_dir: Path,
    *,
    quick: bool = False,
    config: Example1Config | Example2Config | None = None,
    scales: tuple[float, ...] = (0.5, 0.25),
    lrs: tuple[float, ...] | None = None,
) -> tuple[dict, Example1Result | Example2Result]:
    """Compute example 1 or 2; write ``summary.json``, ``details.json``, PNGs.

    Returns the summary and the result (for the recording).

    ``summary.json`` holds the summary keys only; ``details.json`` the config, figure
    names and the extra checks: for example 1 the descent outcomes, also for each step in
    ``lrs`` (default ``(1e-7, 1e-6)``, none when ``quick``); for example 2 the components
    at each scale in ``scales``.  Non-finite numbers are written as ``null``.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if example == 1:
        cfg1 = config if config is not None else (QUICK_EXAMPLE1 if quick else Example1Config())
        if not isinstance(cfg1, Example1Config):
            raise InputError("example 1 takes an Example1Config")
        r1 = example1_landscape(cfg1)
        summary = r1.summary()
        details = {
            "config": dataclasses.asdict(cfg1),
            "descent_outcomes": r1.outcome_counts(),
            "descent_from_k_lin_end": r1.lin_descent_k,
            "local_minima_k": r1.k_grid[r1.minima],
            "descent_by_step": example1_step_sweep(
                r1, lrs if lrs is not None else (() if quick else (1e-7, 1e-6))
            ),
            "figures": _plot_example1(r1, out_dir),
        }
    elif example == 2:
        cfg2 = config if config is not None else (QUICK_EXAMPLE2 if quick else Example2Config())
        if not isinstance(cfg2, Example2Config):
            raise InputError("example 2 takes an Example2Config")
        r2 = example2_landscape(cfg2)
        summary = r2.summary()
        scale_cfg = dataclasses.replace(cfg2, n_grid=min(cfg2.n_grid, 200), refine=False)
        details = {
            "config": dataclasses.asdict(cfg2),
            "n_enclosed_components": r2.n_enclosed_components,
            "n_components_lower_bound": r2.n_components_lower_bound,
            "scaling": {f"{s:g}": v for s, v in example2_scaling(scales, scale_cfg).items()},
            "figures": _plot_example2(r2, out_dir),
        }
    else:
        raise InputError(f"example must be 1 or 2, got {example!r}")
    write_json(out_dir / "summary.json", summary)
    write_json(out_dir / "details.json", details)
    return summary, (r1 if example == 1 else r2)
