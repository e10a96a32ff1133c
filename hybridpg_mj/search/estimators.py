"""Zeroth-order gradient estimators over gains ``K: (p, n)``, ``d = p n``.

All take the sampled directions ``U: (J, p, n)`` (Frobenius norm ``r`` each) and the
sampled costs, and return ``ĝ: (p, n)``.  Non-finite costs give a non-finite estimate.

* one-point (the paper's Algorithm 2): ``ĝ = (1/J) Σ_j (d / r²) Ĉ_j U_j``;
* two-point (antithetic): ``ĝ = (1/J) Σ_j (d / (2 r²)) (Ĉ_j⁺ − Ĉ_j⁻) U_j``;
* ARS (Mania et al. 2018, V1-t): the ``top`` directions with the smallest
  ``min(Ĉ⁺, Ĉ⁻)``, ``ĝ = 1 / (top σ) Σ (Ĉ⁺ − Ĉ⁻) U_j / r``, σ the std of those ``2 top``
  costs (σ = 0 is replaced by 1, so a flat patch gives a zero step, not a NaN);
* model control variate (``model_cv``, ``model_cv_one_point``): the model's exact
  gradient plus the two- or one-point estimate of the gradient of the plant−model cost
  difference (:mod:`hybridpg_mj.search.model_informed`).

The one- and two-point estimators are unbiased for the gradient of the smoothed cost
``C_r(K) = E_{V ~ Ball(r)} C(K + V)`` (Flaxman et al. 2005; the paper's Lemma 6); so are
the control-variate ones when the model's cost is quadratic in ``K`` (in general they are
biased by the model's ``∇C − ∇C_r = O(r²)``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


def sphere_directions(
    rng: np.random.Generator, J: int, shape: tuple[int, int], r: float, orthogonal: bool
) -> np.ndarray:
    """``J`` directions ``(J, p, n)`` uniform on the Frobenius sphere of radius ``r``.

    With ``orthogonal`` (needs ``J ≤ d``), they are a uniformly random orthonormal frame
    (QR of a Gaussian, signs fixed), scaled to ``r``: each is still uniform on the sphere.
    """
    d = shape[0] * shape[1]
    G = rng.standard_normal((J, d))
    if orthogonal:
        if J > d:
            raise ValueError(f"orthogonal directions need J <= d = {d}, got {J}")
        Qm, Rm = np.linalg.qr(G.T)
        G = (Qm * np.sign(np.diag(Rm))).T
    U = G / np.linalg.norm(G, axis=1, keepdims=True)
    return r * U.reshape(J, *shape)


def one_point(U: np.ndarray, costs: np.ndarray, r: float) -> np.ndarray:
    """Algorithm 2: ``U: (J, p, n)``, ``costs: (J,)`` of ``K + U_j``."""
    d = U[0].size
    with np.errstate(invalid="ignore", over="ignore"):
        return (d / r**2) * np.tensordot(costs, U, axes=1) / len(U)


def two_point(U: np.ndarray, plus: np.ndarray, minus: np.ndarray, r: float) -> np.ndarray:
    """Antithetic: ``plus``, ``minus``: ``(J,)`` costs of ``K ± U_j``."""
    d = U[0].size
    with np.errstate(invalid="ignore", over="ignore"):
        return (d / (2 * r**2)) * np.tensordot(plus - minus, U, axes=1) / len(U)


def ars(U: np.ndarray, plus: np.ndarray, minus: np.ndarray, r: float, top: int) -> np.ndarray:
    """ARS-style: the ``top`` best directions, step scaled by the std of their costs."""
    with np.errstate(invalid="ignore", over="ignore"):
        order = np.argsort(np.minimum(plus, minus), kind="stable")[:top]
        sigma = np.std(np.concatenate([plus[order], minus[order]]))
        if not np.isfinite(sigma):
            return np.full(U.shape[1:], np.nan)
        if sigma == 0.0:
            sigma = 1.0
        return np.tensordot(plus[order] - minus[order], U[order], axes=1) / (top * sigma * r)


def model_cv(U: np.ndarray, plus: np.ndarray, minus: np.ndarray, model_plus: np.ndarray,
             model_minus: np.ndarray, model_grad: np.ndarray, r: float) -> np.ndarray:
    """Two-point with the model as control variate: ``∇C_model(K)`` plus the two-point
    estimate of the gradient of (plant − model) cost, from the same ``U`` and ``x0``.

    ``model_plus``, ``model_minus``: ``(J,)`` the model's costs of ``K ± U_j``;
    ``model_grad``: ``(p, n)`` the model's exact gradient at ``K``."""
    with np.errstate(invalid="ignore", over="ignore"):
        return model_grad + two_point(U, plus - model_plus, minus - model_minus, r)


def model_cv_one_point(U: np.ndarray, costs: np.ndarray, model_costs: np.ndarray,
                       model_grad: np.ndarray, r: float) -> np.ndarray:
    """One-point with the model as control variate: ``∇C_model(K)`` plus Algorithm 2's
    estimate on the differences ``Ĉ_j − C_model(K + U_j)`` (same ``U_j``, same ``x0_j``)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return model_grad + one_point(U, costs - model_costs, r)


# ----------------------------------------------------------------------------- by name


@dataclass(frozen=True)
class Estimator:
    """A gradient estimator by name (``SearchConfig.estimator``), as the search uses it."""

    name: str
    antithetic: bool
    """Rolls out ``K ± U_j`` (``2 J`` rollouts per iteration, ``+`` first), else ``K + U_j``."""
    uses_model: bool
    """Needs the model's costs of the candidates and its exact gradient at ``K``."""
    estimate: Callable[..., np.ndarray]
    """``estimate(U (J, p, n), C (J,) or (2 J,), r, top, model_C, model_grad) -> ĝ (p, n)``
    (``model_C``, ``model_grad``: None unless :attr:`uses_model`)."""

    def rollouts(self, J: int) -> int:
        """Rollouts per iteration with ``J`` directions."""
        return 2 * J if self.antithetic else J


ESTIMATORS: dict[str, Estimator] = {e.name: e for e in (
    Estimator("one_point", False, False,
              lambda U, C, r, top, mC, mg: one_point(U, C, r)),
    Estimator("two_point", True, False,
              lambda U, C, r, top, mC, mg: two_point(U, C[:len(U)], C[len(U):], r)),
    Estimator("ars", True, False,
              lambda U, C, r, top, mC, mg: ars(U, C[:len(U)], C[len(U):], r, top)),
    Estimator("model_cv", True, True,
              lambda U, C, r, top, mC, mg: model_cv(U, C[:len(U)], C[len(U):], mC[:len(U)],
                                                    mC[len(U):], mg, r)),
    Estimator("model_cv_one_point", False, True,
              lambda U, C, r, top, mC, mg: model_cv_one_point(U, C, mC, mg, r)),
)}
"""Every estimator by name; a new one is one entry here."""
