"""Discrete-time LQR: ``u = -K x`` minimising ``Σ xᵀ Q x + uᵀ R u`` for ``x' = A x + B u``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.interrupts import import_whole


class LQRError(InputError):
    """The pair is not stabilisable, or the Riccati equation has no stabilising solution."""


@dataclass(frozen=True)
class LQRSolution:
    """Gain ``K: (p, n)`` (``u = -K x``), DARE solution ``P: (n, n)``, and ρ(A − B K)."""

    K: np.ndarray
    P: np.ndarray
    spectral_radius: float


def check_weights(Q: np.ndarray, R: np.ndarray, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``Q: (n, n)`` symmetric PSD and ``R: (p, p)`` symmetric PD; return them."""
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    for name, M, k in (("Q", Q, n), ("R", R, p)):
        if M.shape != (k, k):
            raise InputError(f"{name} must be {k}x{k}, got shape {M.shape}")
        if not np.all(np.isfinite(M)):
            raise InputError(f"{name} has non-finite entries")
        if not np.allclose(M, M.T):
            raise InputError(f"{name} is not symmetric")
    if np.linalg.eigvalsh(Q).min() < -1e-12:
        raise InputError("Q is not positive semidefinite")
    if np.linalg.eigvalsh(R).min() <= 0:
        raise InputError("R is not positive definite")
    return Q, R


def is_stabilizable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    """PBH test: ``rank [A − λ I, B] = n`` for every eigenvalue ``|λ| ≥ 1``."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1 - tol:
            M = np.concatenate([A - lam * np.eye(n), B], axis=1)
            if np.linalg.matrix_rank(M, tol=1e-8 * max(1.0, np.abs(M).max())) < n:
                return False
    return True


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> LQRSolution:
    """Solve the DARE; raise :class:`LQRError` rather than return a NaN or unstable gain."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, p = B.shape
    Q, R = check_weights(Q, R, n, p)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise LQRError("(A, B) has non-finite entries")
    if not is_stabilizable(A, B):
        raise LQRError("(A, B) is not stabilisable: no linear gain makes A - B K stable")
    try:
        # imported here: the command line starts without loading scipy
        P = import_whole("scipy.linalg").solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise LQRError(f"the discrete Riccati equation failed: {err}") from None
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    rho = float(np.abs(np.linalg.eigvals(A - B @ K)).max())
    if not (np.all(np.isfinite(K)) and rho < 1):
        raise LQRError(f"the Riccati solution does not stabilise (spectral radius {rho:.6g})")
    return LQRSolution(K=K, P=P, spectral_radius=rho)
