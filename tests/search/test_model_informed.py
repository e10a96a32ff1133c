"""Model-informed search (issue 12) against closed forms: the Gauss–Newton step is policy
iteration on the model, the control variate is unbiased with less variance, and the
``natural`` preset reaches K* on the MuJoCo cart-pole in a few iterations."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from hybridpg_mj.plants import SyntheticPlant
from hybridpg_mj.search import Problem, SearchConfig, policy_search
from hybridpg_mj.search import estimators as est
from hybridpg_mj.search import model_informed as mi
from hybridpg_mj.verdict import plant_local_model

A = np.array([[1.1, 0.2], [0.0, 0.9]])
B = np.array([[1.0], [0.5]])
Q, R = np.eye(2), np.eye(1)


def _random_stabilising(rng, A, B):
    while True:
        K = rng.normal(0.0, 1.5, (B.shape[1], A.shape[0]))
        if mi.spectral_radius(A - B @ K) < 0.95:
            return K


def test_finite_cost_and_gradient_match_a_plain_rollout_and_finite_differences(rng):
    K, x0, T = np.array([[0.9, 0.6]]), np.array([1.0, -1.0]), 40
    x, c = x0.copy(), 0.0
    for _ in range(T + 1):
        u = -K @ x
        c += x @ Q @ x + u @ R @ u
        x = A @ x + B @ u
    np.testing.assert_allclose(mi.finite_cost(A, B, Q, R, K[None], x0[None], T), [c],
                               rtol=1e-12)
    S0 = np.outer(x0, x0)
    g = mi.finite_gradient(A, B, Q, R, K, S0, T)
    h, E = 1e-6, np.eye(2)
    fd = [(mi.finite_cost(A, B, Q, R, (K + h * E[i])[None], x0[None], T)[0]
           - mi.finite_cost(A, B, Q, R, (K - h * E[i])[None], x0[None], T)[0]) / (2 * h)
          for i in range(2)]
    np.testing.assert_allclose(g[0], fd, rtol=1e-6)
    # a long horizon gives Fazel et al.'s infinite-horizon gradient 2 E_K Σ_K
    np.testing.assert_allclose(mi.finite_gradient(A, B, Q, R, K, S0, 2000),
                               mi.model_gradient(A, B, Q, R, K, S0), rtol=1e-10)


@pytest.mark.parametrize("trial", range(5))
def test_gauss_newton_step_of_size_half_is_policy_iteration(trial):
    """From any stabilising K, K − ½ (R + BᵀP_K B)⁻¹ ∇C(K) Σ_K⁻¹ = (R + BᵀP_K B)⁻¹ BᵀP_K A."""
    rng = np.random.default_rng(trial)
    n, p = 3, 2
    A3 = rng.normal(0.0, 0.6, (n, n))
    B3 = rng.normal(0.0, 1.0, (n, p))
    Q3, R3 = np.diag(rng.uniform(0.5, 2.0, n)), np.diag(rng.uniform(0.5, 2.0, p))
    K = _random_stabilising(rng, A3, B3)
    X0 = rng.normal(size=(n, n))
    S0 = X0 @ X0.T + 0.1 * np.eye(n)
    g = mi.model_gradient(A3, B3, Q3, R3, K, S0)
    delta = mi.natural_step(A3, B3, Q3, R3, K, g, S0, eta=0.5)
    P = scipy.linalg.solve_discrete_lyapunov((A3 - B3 @ K).T, Q3 + K.T @ R3 @ K)
    K_pi = np.linalg.solve(R3 + B3.T @ P @ B3, B3.T @ P @ A3)
    np.testing.assert_allclose(K - delta, K_pi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mi.policy_iteration(A3, B3, Q3, R3, K), K_pi, rtol=1e-12)


def test_natural_step_is_none_where_the_model_is_unstable():
    K = np.array([[-1.0, 0.0]])  # A - B K has eigenvalue 2.1
    assert mi.natural_step(A, B, Q, R, K, np.ones((1, 2)), np.eye(2)) is None


def _linear_problem(runs, x0s):
    plant = SyntheticPlant(A, B)
    model = plant_local_model(plant, A, B, np.random.default_rng(0))
    return Problem.shared(plant, Q, R, x0s, runs, model, linear_model=(A[None], B[None]))


def test_search_step_on_a_linear_plant_is_policy_iteration():
    """Exact model, long horizon: the control variate returns the model's gradient and
    the natural step of size 1/2 lands on policy iteration's gain."""
    x0s = np.array([[1.0, -1.0], [0.5, 1.0]])
    prob = _linear_problem(2, x0s)
    cfg = SearchConfig(estimator="model_cv", step="natural", r=1e-3, J=2, T=400, M=1)
    K0 = np.tile(np.array([[[0.9, 0.6]]]), (2, 1, 1))
    res = policy_search(prob, K0, cfg, [np.random.default_rng(i) for i in range(2)])
    K_pi = mi.policy_iteration(A, B, Q, R, K0[0])
    np.testing.assert_allclose(res.K[:, 1], np.stack([K_pi, K_pi]), rtol=1e-8)
    assert res.stabilised.all()
    np.testing.assert_array_equal(res.samples[:, -1], cfg.rollouts_per_iteration * cfg.T)


def _quadratic_with_x0(rng, d):
    H = rng.standard_normal((d, d))
    H = H @ H.T + d * np.eye(d)
    b, W = rng.standard_normal(d), rng.standard_normal((d, 2))

    def cost(k, x0):  # k: (N, d), x0: (N, 2)
        return (0.5 * np.einsum("ni,ij,nj->n", k, H, k) + k @ b
                + np.einsum("ni,ij,nj->n", k, W, x0) + 3.0 + 10 * (x0**2).sum(axis=1))

    return cost, H, b, W


def test_control_variate_is_unbiased_on_a_quadratic_with_less_variance(rng):
    """One-point, random x0 from a two-state support: the plain estimate's variance comes
    from C itself and from x0; the control variate's only from the plant−model gap."""
    d, r, N = 4, 0.5, 200_000
    cost, H, b, W = _quadratic_with_x0(rng, d)
    support = np.array([[1.0, -1.0], [0.5, 1.0]])
    k = rng.standard_normal(d)
    U = est.sphere_directions(rng, N, (1, d), r, orthogonal=False)[:, 0]
    x0 = support[rng.integers(2, size=N)]
    grad = H @ k + b + W @ support.mean(axis=0)
    plant = cost(k + U, x0)
    plain = (d / r**2) * plant[:, None] * U

    H2, b2 = 0.1 * np.eye(d), 0.3 * np.ones(d)  # an inexact (quadratic) model
    for eps in (0.0, 1.0):
        model = cost(k + U, x0) + eps * (0.5 * np.einsum("ni,ij,nj->n", k + U, H2, k + U)
                                         + (k + U) @ b2)
        model_grad = grad + eps * (H2 @ k + b2)
        cv = model_grad + (d / r**2) * (plant - model)[:, None] * U
        mean, se = cv.mean(axis=0), cv.std(axis=0) / np.sqrt(N)
        assert np.all(np.abs(mean - grad) < 4 * se + 1e-9)
        assert cv.var(axis=0).sum() < 0.01 * plain.var(axis=0).sum()
        if eps == 0.0:  # exact model: no variance at all
            np.testing.assert_allclose(cv, np.broadcast_to(grad, cv.shape), atol=1e-6)
        g = est.model_cv_one_point(U[:100, None], plant[:100], model[:100],
                                   model_grad[None], r)[0]
        np.testing.assert_allclose(g, cv[:100].mean(axis=0), rtol=1e-9)
    # the two-point form: exact model gives the model's gradient whatever the directions
    m = cost(k + U[:3], x0[:3]), cost(k - U[:3], x0[:3])
    g2 = est.model_cv(U[:3, None], m[0], m[1], m[0], m[1], grad[None], r)[0]
    np.testing.assert_allclose(g2, grad, rtol=1e-12)


def test_natural_preset_reaches_k_star_on_the_mujoco_cartpole():
    from hybridpg_mj.experiments.pendulum import (
        PRESETS,
        PendulumConfig,
        run_pendulum,
        samples_to_fraction,
    )

    search = dataclasses.replace(PRESETS["natural"](), M=4)
    res = run_pendulum(PendulumConfig(runs=1, search=search, preset="natural"))
    hybrid = np.array(res.methods) == "hybrid"
    assert res.search.stabilised[hybrid].all()
    assert np.all(samples_to_fraction(res)[hybrid] <= 50_000)
    gap = res.c_lin - res.optimum.cost
    assert np.all(res.search.cost[hybrid, -1] - res.optimum.cost <= 0.01 * gap)


def test_natural_search_reaches_k_star_on_a_linear_synthetic_family():
    """ℓ = 0: the plant is ``(A, B)`` itself, so K* is its LQR gain (closed form).  The
    natural preset at the policy-iteration step (1/2, unclipped) leaves the hybrid at K*
    and takes the model-free run from K = 0 to K* in four iterations (quadratic
    convergence); the damped preset and the plain two-point variant keep the hybrid at K*."""
    from hybridpg_mj.experiments import synthetic as syn

    pi = dataclasses.replace(syn.PRESETS["natural"](), gn_step=0.5, max_step=None, M=4)
    for search, tol_mf in ((pi, 1e-6), (syn.PRESETS["natural"](), None),
                           (syn.PRESETS["natural-plain"](), None)):
        res = syn.run_synthetic(syn.SyntheticConfig(search=search, runs=3, ells=(0.0,)))
        Q3, R3 = syn.weights()
        k_star = np.stack([scipy.linalg.solve(
            R3 + b.T @ (P := scipy.linalg.solve_discrete_are(a, b, Q3, R3)) @ b, b.T @ P @ a)
            for a, b in zip(res.systems.A, res.systems.B, strict=True)])
        hybrid = np.array(res.methods) == "hybrid"
        assert res.search.stabilised.all()
        np.testing.assert_allclose(res.search.K[hybrid, 0], k_star, rtol=1e-9, atol=1e-12)
        K_final = res.search.K[:, -1]
        np.testing.assert_allclose(K_final[hybrid], k_star, atol=1e-4)
        assert np.all(res.search.cost[hybrid, -1] <= res.c_lin * (1 + 1e-6))
        if tol_mf is not None:
            np.testing.assert_allclose(K_final[~hybrid], k_star, atol=tol_mf)
