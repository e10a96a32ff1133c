"""The reference optimum ``K*``: a deterministic optimiser on the exact cost.

BFGS (scipy) with central-difference gradients, every gradient one batch of ``2 d``
rollouts, started from ``K_lin``.  Deterministic: the same cost gives the same ``K*``.

Where an actuator saturates or a joint hits its limit the cost has kinks and more than
one basin, and BFGS from ``K_lin`` can stop short of the lowest minimum (on
``dmc-cartpole-wall`` it did).  ``K*`` is therefore the *best known* optimum:
:func:`multistart` runs BFGS from ``K_lin`` and, where that stops short (or always, if
asked), from scaled copies ``s K_lin``, and keeps the lowest; :func:`best_known` then
restarts BFGS from any gain the search found that beats it by more than ``rtol`` (a
safety net, reported in ``Optimum.start``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.interrupts import import_whole


@dataclass(frozen=True)
class Optimum:
    """``K: (p, n)``, its cost, the gradient norm there and the optimiser's report."""

    K: np.ndarray
    cost: float
    grad_norm: float
    iterations: int
    message: str
    converged: bool = True
    """BFGS reported success (``False``: it stopped short, e.g. "precision loss" on a
    kinked cost)."""
    start: str = "K_lin"
    """Where BFGS started: ``"K_lin"``, ``"0.5 K_lin"`` (:func:`multistart`) or a search's
    gain (:func:`best_known`)."""


def reference_optimum(
    cost: Callable[[np.ndarray], np.ndarray], K0: np.ndarray, h: float = 1e-5, gtol: float = 1e-4
) -> Optimum:
    """Minimise ``cost: (b, p, n) -> (b,)`` from ``K0: (p, n)``."""
    shape = K0.shape
    d = K0.size
    E = h * np.eye(d)

    def f(k: np.ndarray) -> float:
        c = float(cost(k.reshape(1, *shape))[0])
        return c if np.isfinite(c) else 1e300

    def g(k: np.ndarray) -> np.ndarray:
        c = cost(np.concatenate([k + E, k - E]).reshape(2 * d, *shape))
        with np.errstate(invalid="ignore"):  # inf − inf: a failed pair, no information
            out = (c[:d] - c[d:]) / (2 * h)
        return np.where(np.isfinite(out), out, 0.0)

    minimize = import_whole("scipy.optimize").minimize
    res = minimize(f, K0.ravel(), jac=g, method="BFGS", options={"gtol": gtol})
    return Optimum(K=res.x.reshape(shape), cost=float(res.fun),
                   grad_norm=float(np.linalg.norm(g(res.x))), iterations=int(res.nit),
                   message=str(res.message), converged=bool(res.success))


def multistart(
    cost: Callable[[np.ndarray], np.ndarray], K0: np.ndarray, scales: tuple[float, ...],
    always: bool = False, scout_gtol: float = 1e-2,
) -> Optimum:
    """The lowest minimum of BFGS from ``s · K0`` over ``scales`` (starts with an infinite
    cost skipped).  The first start runs to full precision; the others only if it did not
    converge (a kinked cost, where more basins appeared) or ``always``.  They are scouted
    with the looser ``scout_gtol`` and only a scout that ends lower is polished (a tie, to
    1e-9, keeps the earlier start)."""
    best: Optimum | None = None
    for s in scales:
        if best is not None and best.converged and not always:
            break
        start = s * K0
        if not np.isfinite(cost(start[None])[0]):
            continue
        label = "K_lin" if s == 1 else f"{s:g} K_lin"
        o = reference_optimum(cost, start, gtol=1e-4 if best is None else scout_gtol)
        if best is not None:
            if not o.cost < (1 - 1e-9) * best.cost:
                continue
            o = reference_optimum(cost, o.K)
        o = Optimum(o.K, o.cost, o.grad_norm, o.iterations, o.message, o.converged, label)
        if best is None or o.cost < (1 - 1e-9) * best.cost:
            best = o
    if best is None:
        raise ValueError("no start s K0 has a finite cost")
    return best


def best_known(
    cost: Callable[[np.ndarray], np.ndarray], optimum: Optimum, candidates: np.ndarray,
    candidate_costs: np.ndarray, what: str = "a search's final gain", rtol: float = 1e-6,
) -> Optimum:
    """``optimum``, or BFGS restarted from the best of ``candidates: (b, p, n)`` (costs
    ``(b,)``) when that is below ``(1 − rtol) C*``; the lower of the two."""
    c = np.where(np.isfinite(candidate_costs), candidate_costs, np.inf)
    if not len(c) or not c.min() < (1 - rtol) * optimum.cost:
        return optimum
    i = int(np.argmin(c))
    again = reference_optimum(cost, candidates[i])
    again = Optimum(again.K, again.cost, again.grad_norm, again.iterations, again.message,
                    again.converged, start=f"{what} {i}")
    return again if again.cost < optimum.cost else optimum
