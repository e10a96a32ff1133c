"""Linearisation, least-squares identification and LQR against closed forms."""

import numpy as np
import pytest

from hybridpg_mj.control import LQRError, fd_linearize, identify_least_squares, lqr
from hybridpg_mj.plants import SyntheticPlant
from hybridpg_mj.rollout import evaluate


def test_lqr_closed_form_A0_B1():
    """A = 0, B = I: P = Q and K = 0 (python-control's closed form)."""
    Q, R = np.diag([2.0, 3.0]), np.eye(2)
    sol = lqr(np.zeros((2, 2)), np.eye(2), Q, R)
    np.testing.assert_allclose(sol.P, Q, atol=1e-12)
    np.testing.assert_allclose(sol.K, 0, atol=1e-12)


def test_lqr_scalar_closed_form():
    """Scalar a, b, q, r: P solves p = q + a²p − (abp)²/(r + b²p); K = abp/(r + b²p)."""
    a, b, q, r = 1.2, 0.7, 2.0, 0.5
    A2 = b**2
    c = r * (1 - a**2) - q * b**2
    p = (-c + np.sqrt(c**2 + 4 * A2 * q * r)) / (2 * A2)
    sol = lqr([[a]], [[b]], [[q]], [[r]])
    assert sol.P[0, 0] == pytest.approx(p, rel=1e-12)
    assert sol.K[0, 0] == pytest.approx(a * b * p / (r + b**2 * p), rel=1e-12)
    assert sol.spectral_radius == pytest.approx(abs(a - b * sol.K[0, 0]), rel=1e-12)


def test_lqr_rejects_unstabilisable_pair():
    A = np.diag([1.5, 0.5])
    B = np.array([[0.0], [1.0]])  # the unstable mode is not reachable
    with pytest.raises(LQRError, match="not stabilisable"):
        lqr(A, B, np.eye(2), np.eye(1))


def test_lqr_rejects_bad_weights():
    with pytest.raises(ValueError, match="positive definite"):
        lqr(np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="semidefinite"):
        lqr(np.eye(2), np.eye(2), -np.eye(2), np.eye(2))


def test_rolled_out_lqr_cost_is_x0_P_x0(rng):
    """On a linear plant Σ_t xᵀQx + uᵀRu under K_lin equals x0ᵀ P x0 (rtol 1e-9)."""
    A = rng.standard_normal((3, 3))
    A *= 1.1 / np.abs(np.linalg.eigvals(A)).max()  # open-loop unstable
    B = rng.standard_normal((3, 2))
    Q, R = np.diag([1.0, 2.0, 0.5]), np.diag([1.0, 0.3])
    sol = lqr(A, B, Q, R)
    plant = SyntheticPlant(A, B)
    x0 = rng.standard_normal(3)
    T = int(np.ceil(np.log(1e-12) / np.log(sol.spectral_radius))) + 10
    res = evaluate(plant, sol.K, x0, T, Q, R)
    assert res.stabilised[0]
    assert res.costs[0] == pytest.approx(x0 @ sol.P @ x0, rel=1e-9)


def test_fd_and_least_squares_recover_linear_plant(rng):
    A = rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2))
    plant = SyntheticPlant(A, B)
    A_fd, B_fd = fd_linearize(plant)
    np.testing.assert_allclose(A_fd, A, atol=1e-8)
    np.testing.assert_allclose(B_fd, B, atol=1e-8)
    A_ls, B_ls = identify_least_squares(plant, rng)
    np.testing.assert_allclose(A_ls, A, atol=1e-8)
    np.testing.assert_allclose(B_ls, B, atol=1e-8)


def test_least_squares_on_cartpole_is_close_to_fd(cartpole, rng):
    """Near the origin the nonlinear residual is O(scale²): LS ≈ FD to 1e-4."""
    from hybridpg_mj.control import linearize

    A, B = linearize(cartpole)
    A_ls, B_ls = identify_least_squares(cartpole, rng, samples=400, scale=1e-4)
    np.testing.assert_allclose(A_ls, A, atol=1e-4)
    np.testing.assert_allclose(B_ls, B, atol=1e-4)
