"""Linear models ``(A, B)`` of a plant at its equilibrium (the origin of its state).

Three routes, all giving the discrete-time pair at the plant's time step:

* ``linearize(plant)``: MuJoCo plants use ``mujoco.mjd_transitionFD`` (centred
  differences); any other plant gets centred finite differences of ``plant.step``.
* ``identify_least_squares(plant, rng)``: the paper's "estimated from data by least
  squares" — excite the plant near the origin, regress ``x' `` on ``[x, u]``.
"""

from __future__ import annotations

import numpy as np

from hybridpg_mj.plants import MujocoPlant, Plant


def fd_linearize(plant: Plant, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Centred finite differences of ``plant.step`` at the origin: ``A: (n, n), B: (n, p)``."""
    n, p = plant.n, plant.p
    E = eps * np.eye(n + p)
    Z = np.concatenate([E, -E])  # (2(n+p), n+p): +eps then -eps along each coordinate
    Xn = plant.step(Z[:, :n], Z[:, n:])
    J = (Xn[: n + p] - Xn[n + p :]).T / (2 * eps)  # (n, n+p)
    return J[:, :n], J[:, n:]


def linearize(plant: Plant, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Discrete ``(A, B)`` at the origin: ``mjd_transitionFD`` for MuJoCo, FD otherwise."""
    if isinstance(plant, MujocoPlant):
        return plant.transition_matrices(eps)
    return fd_linearize(plant, eps)


def identify_least_squares(
    plant: Plant,
    rng: np.random.Generator,
    samples: int = 200,
    scale: float = 1e-3,
    noise: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``(A, B)`` from ``samples`` one-step transitions near the origin.

    States and inputs are drawn ``N(0, scale²)``; each measured next state gets Gaussian
    noise ``N(0, noise²)`` (drawn after the excitation, so ``noise = 0`` gives the same
    fit as before); ``x' ≈ A x + B u`` is solved by ``numpy.linalg.lstsq``.  On a linear
    plant without noise it recovers ``(A, B)`` to rounding error; on a nonlinear one the
    bias is ``O(scale)`` (the residual ``f`` is at least quadratic), and noise adds an
    error ``≈ noise / (scale √samples)``.
    """
    n, p = plant.n, plant.p
    X = scale * rng.standard_normal((samples, n))
    U = scale * rng.standard_normal((samples, p))
    Xn = plant.step(X, U)
    if noise > 0:
        Xn = Xn + noise * rng.standard_normal(Xn.shape)
    theta, *_ = np.linalg.lstsq(np.concatenate([X, U], axis=1), Xn, rcond=None)
    return theta[:n].T, theta[n:].T
