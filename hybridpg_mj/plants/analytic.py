"""The paper's own plants, written out in numpy.

``CartPoleAnalytic`` is the closed-form cart-pole of Section 4.2 (Magdy et al. 2019),
discretised by forward Euler with step ``tau`` exactly as in the paper.  It exists to
cross-check the MuJoCo model and to reproduce the paper on its own terms.

``SyntheticPlant`` is ``x' = A x + B u + f(x)`` with a user-supplied vectorised ``f``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.plants.base import NumpyPlant


@dataclass(frozen=True)
class CartPoleParams:
    """Physical parameters (SI units) of the paper's cart-pole (Figure 3 caption)."""

    M: float = 0.5  # cart mass, kg
    m: float = 0.2  # pole mass, kg
    b: float = 0.1  # viscous cart friction, N s / m
    I: float = 0.006  # pole inertia about its centre of mass, kg m^2  # noqa: E741
    l: float = 0.3  # pivot to pole centre of mass, m  # noqa: E741
    g: float = 9.81  # gravity, m / s^2


def cartpole_acceleration(
    params: CartPoleParams, X: np.ndarray, F: np.ndarray, forces: np.ndarray | None = None
) -> np.ndarray:
    """Continuous-time ``(ÿ, φ̈)`` of the paper's equations; ``X: (b, 4), F: (b,) -> (b, 2)``;
    ``forces: (b, 2)``: generalised forces on the cart (N) and the pole (N m) besides ``F``
    (process noise)."""
    P = params
    phi, dy, dphi = X[:, 1], X[:, 2], X[:, 3]
    c, s = np.cos(phi), np.sin(phi)
    m11, m12, m22 = P.M + P.m, -P.m * P.l * c, P.I + P.m * P.l**2
    r1 = -P.b * dy - P.m * P.l * dphi**2 * s + F
    r2 = P.m * P.g * P.l * s
    if forces is not None:
        r1, r2 = r1 + forces[:, 0], r2 + forces[:, 1]
    det = m11 * m22 - m12**2
    return np.stack([(m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det], axis=1)


def cartpole_linearization(params: CartPoleParams) -> tuple[np.ndarray, np.ndarray]:
    """The paper's continuous-time linearisation ``(A_c: (4, 4), B_c: (4, 1))`` at upright."""
    P = params
    den = P.I * (P.M + P.m) + P.M * P.m * P.l**2
    A = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, P.m**2 * P.g * P.l**2 / den, -(P.I + P.m * P.l**2) * P.b / den, 0.0],
            [0.0, P.m * P.g * P.l * (P.M + P.m) / den, -P.m * P.l * P.b / den, 0.0],
        ]
    )
    B = np.array([[0.0], [0.0], [(P.I + P.m * P.l**2) / den], [P.m * P.l / den]])
    return A, B


class CartPoleAnalytic(NumpyPlant):
    """The paper's nonlinear cart-pole, forward Euler with step ``dt`` (s).

    State ``x = [y, φ, ẏ, φ̇]`` (m, rad, m/s, rad/s), φ = 0 upright; input ``u = F`` (N).
    """

    n, p = 4, 1

    def __init__(self, params: CartPoleParams = CartPoleParams(), dt: float = 0.05):
        self.name = "cartpole-analytic"
        self.params = params
        self.dt = float(dt)

    def state_names(self) -> list[str]:
        return ["y [m]", "phi [rad]", "y_dot [m/s]", "phi_dot [rad/s]"]

    def input_names(self) -> list[str]:
        return ["F [N]"]

    takes_forces = True

    def transition(
        self, X: np.ndarray, U: np.ndarray, rows: np.ndarray | None = None,
        forces: np.ndarray | None = None
    ) -> np.ndarray:
        acc = cartpole_acceleration(self.params, X, U[:, 0], forces)
        dX = np.concatenate([X[:, 2:], acc], axis=1)
        return X + self.dt * dX

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """The paper's discrete linear model ``(I + τ A_c, τ B_c)``."""
        A_c, B_c = cartpole_linearization(self.params)
        return np.eye(4) + self.dt * A_c, self.dt * B_c

    def describe(self) -> dict:
        return {**super().describe(), "params": vars(self.params), "integrator": "forward Euler"}


class SyntheticPlant(NumpyPlant):
    """``x_{t+1} = A x_t + B u_t + f(x_t)``; ``f`` maps ``(b, n) -> (b, n)`` with ``f(0) = 0``."""

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        f: Callable[[np.ndarray], np.ndarray] | None = None,
        name: str = "synthetic",
        dt: float = 1.0,
    ):
        self.A = np.atleast_2d(np.asarray(A, dtype=float))
        self.B = np.asarray(B, dtype=float).reshape(self.A.shape[0], -1)
        self.n, self.p = self.B.shape
        self.f = f
        self.name = name
        self.dt = dt

    def transition(
        self, X: np.ndarray, U: np.ndarray, rows: np.ndarray | None = None
    ) -> np.ndarray:
        out = X @ self.A.T + U @ self.B.T
        if self.f is not None:
            out = out + self.f(X)
        return out

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """The known linear part ``(A, B)``."""
        return self.A, self.B


def paper_synthetic_f(ell: float) -> Callable[[np.ndarray], np.ndarray]:
    """The synthetic experiments' ``f(x) = ℓ x / (1 − 0.9 sin x)``, elementwise."""

    def f(X: np.ndarray) -> np.ndarray:
        return ell * X / (1.0 - 0.9 * np.sin(X))

    return f
