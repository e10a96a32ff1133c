"""Example 1 of the paper (Figure 1): the scalar plant's cost curve, its local minima, and
gradient descent from K_lin and from many starts.  Pure compute; see ``landscape``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.optimize

from hybridpg_mj.control.lqr import lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import check_positive, check_range
from hybridpg_mj.plants.analytic import SyntheticPlant
from hybridpg_mj.plants.examples import (
    example1_plant,
)
from hybridpg_mj.rollout import evaluate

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

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        check_range("example1.k_range", self.k_range)
        for name in ("lr", "fd_eps", "step_tol", "k_tol"):
            check_positive(f"example1.{name}", getattr(self, name))
        for name in ("T", "max_iters", "n_starts"):
            if not 1 <= getattr(self, name) <= 10_000_000:
                raise InputError(f"example1.{name} must be in [1, 1e7], got {getattr(self, name)}")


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


