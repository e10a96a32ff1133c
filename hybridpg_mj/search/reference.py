"""The reference optimum ``K*``: a deterministic optimiser on the exact cost.

BFGS (scipy) with central-difference gradients, every gradient one batch of ``2 d``
rollouts, started from ``K_lin``.  Deterministic: the same cost gives the same ``K*``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.optimize


@dataclass(frozen=True)
class Optimum:
    """``K: (p, n)``, its cost, the gradient norm there and the optimiser's report."""

    K: np.ndarray
    cost: float
    grad_norm: float
    iterations: int
    message: str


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
        out = (c[:d] - c[d:]) / (2 * h)
        return np.where(np.isfinite(out), out, 0.0)

    res = scipy.optimize.minimize(f, K0.ravel(), jac=g, method="BFGS", options={"gtol": gtol})
    return Optimum(K=res.x.reshape(shape), cost=float(res.fun),
                   grad_norm=float(np.linalg.norm(g(res.x))), iterations=int(res.nit),
                   message=str(res.message))
