"""Example 2 of the paper (Figures 2 and 5): the finite-cost set of the 2-D plant, its
components, where the state parks, and the scaling remark.  Pure compute; see
``landscape``."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.optimize

from hybridpg_mj.control.lqr import lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import check_positive, check_range
from hybridpg_mj.plants.analytic import SyntheticPlant
from hybridpg_mj.plants.examples import (
    example2_plant,
)
from hybridpg_mj.rollout import evaluate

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

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        check_range("example2.k1_range", self.k1_range)
        check_range("example2.k2_range", self.k2_range)
        check_positive("example2.scale", self.scale)
        if not 0 <= self.min_component_frac < 1:
            raise InputError(f"example2.min_component_frac must be in [0, 1), got "
                             f"{self.min_component_frac}")
        for name in ("T", "t_limit"):
            if not 1 <= getattr(self, name) <= 10_000_000:
                raise InputError(f"example2.{name} must be in [1, 1e7], got {getattr(self, name)}")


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


