"""The plants of the paper's Examples 1 and 2 (Figures 1, 2 and 5), in closed form."""

from __future__ import annotations

import math

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants.analytic import SyntheticPlant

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
