"""The verdict: outcome classes of constructed gains, the certificate's math, and agreement
with a long-horizon written-out ``mj_step`` loop."""

import numpy as np
import pytest
import scipy.linalg

from hybridpg_mj.bench import python_loop_rollout
from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import make_plant
from hybridpg_mj.rollout import evaluate
from hybridpg_mj.verdict import (
    FAILED,
    STABILISING,
    VerdictConfig,
    certify,
    fixed_windows,
    judge,
    measure_remainder,
    plant_local_model,
    worst,
)

X0 = np.array([0.8, 0.8, 0.2, 0.2])
Q, R = np.eye(4), np.eye(1)


@pytest.fixture(scope="module")
def cartpole():
    plant = make_plant("cartpole")
    A, B = linearize(plant)
    model = plant_local_model(plant, A, B, np.random.default_rng(0))
    return plant, A, B, model, lqr(A, B, Q, R).K


def _judge(cartpole, K, x0=X0, **kw):
    plant, _, _, model, _ = cartpole
    K = np.asarray(K, dtype=float).reshape(-1, 1, 4)
    return judge(plant, model, np.zeros(len(K), dtype=int), K, x0, Q, R, VerdictConfig(**kw))


def test_lqr_gain_converges_within_the_first_horizon(cartpole):
    j = _judge(cartpole, cartpole[4])
    assert j.outcome[0] == "converged" and j.decided_s[0] == 100.0
    assert j.cost[0] == evaluate(cartpole[0], cartpole[4], X0, 2000, Q, R).costs[0]


def test_slow_but_stabilising_gain_is_not_a_failure(cartpole):
    """ρ ≈ 0.997: the fixed window ‖x_2000‖ ≤ 1e-3 ‖x0‖ rejects it, the verdict extends the
    horizon and certifies it; a 800 s rollout confirms it converges."""
    K = np.array([[-0.221, 13.316, -4.104, 9.524]])
    plant = cartpole[0]
    assert not evaluate(plant, K, X0, 2000, Q, R).stabilised[0]
    j = _judge(cartpole, K)
    assert 0.99 < j.rho[0] < 1 and j.outcome[0] in STABILISING and j.decided_s[0] > 100
    assert np.isfinite(j.cost[0])
    long = fixed_windows(plant, K[None], X0, Q, R, (800.0,))
    assert long.ratio[0, 0] < 1e-6


def test_linearly_unstable_gain_that_passes_near_the_origin_is_unstable(cartpole):
    """ρ(A − BK) > 1: the old window rule accepts it at 100 s; later the pole falls."""
    K = np.array([[-0.768, 14.602, -8.01, 11.952]])
    plant = cartpole[0]
    assert evaluate(plant, K, X0, 2000, Q, R).stabilised[0]  # the old rule is fooled
    j = _judge(cartpole, K)
    assert j.rho[0] > 1 and j.outcome[0] == "unstable" and j.cost[0] == np.inf
    assert fixed_windows(plant, K[None], X0, Q, R, (400.0,)).ratio[0, 0] > 1.0  # it fell


def test_pole_that_falls_and_swings_below_the_cart_fell(cartpole):
    """A linearly stable gain whose trajectory from x0 leaves the basin: the pole turns
    over (φ passes π) and the loop settles far from the equilibrium (φ = −2π, the cart
    hundreds of metres away, where −K x = 0)."""
    K = np.array([[-0.25, 10.66, -2.09, 5.01]])
    res = evaluate(cartpole[0], K, X0, 2000, Q, R, trajectories=True)
    assert np.abs(res.X[0, :, 1]).max() > np.pi and not res.diverged[0]
    assert fixed_windows(cartpole[0], K[None], X0, Q, R, (400.0,)).ratio[0, 0] > 10
    j = _judge(cartpole, K)
    assert j.rho[0] < 1 and j.outcome[0] == "fell" and j.cost[0] == np.inf


def test_zero_gain_is_unstable_and_a_huge_one_diverges(cartpole):
    k_lin = cartpole[4]
    j = _judge(cartpole, np.stack([np.zeros((1, 4)), -10 * k_lin]))
    assert list(j.outcome) == ["unstable", "diverged"]


def test_mujoco_reset_is_diverged_not_converged(cartpole):
    """1e13 K_lin: MuJoCo resets the simulation to qpos0 = the equilibrium; with no state
    bound the only evidence is the fault flag."""
    j = _judge(cartpole, cartpole[4] * 1e13, bound=np.inf)
    assert j.outcome[0] == "diverged"


def test_lyapunov_factor_and_contraction_rate(cartpole):
    """P from the batched Kronecker solve equals scipy's; ‖A_K x‖_P ≤ ρ_P ‖x‖_P."""
    _, A, B, model, k_lin = cartpole
    K = k_lin[None] * np.array([1.0, 0.8, 1.2])[:, None, None]
    cert = certify(model, np.zeros(3, dtype=int), K)
    rng = np.random.default_rng(1)
    for i in range(3):
        Acl = A - B @ K[i]
        P = scipy.linalg.solve_discrete_lyapunov(Acl.T, np.eye(4))
        np.testing.assert_allclose(cert.L[i] @ cert.L[i].T, P, rtol=1e-8)
        rho_P = np.sqrt(1 - 1 / np.linalg.eigvalsh(P)[-1])
        assert cert.rate[i] == pytest.approx(0.5 * (1 + rho_P))
        X = rng.standard_normal((50, 4))
        Lb = np.repeat(cert.L[i:i + 1], 50, axis=0)
        before = np.linalg.norm(np.einsum("bji,bj->bi", Lb, X), axis=1)
        after = np.linalg.norm(np.einsum("bji,bj->bi", Lb, X @ Acl.T), axis=1)
        assert np.all(after <= rho_P * before * (1 + 1e-12))


def test_remainder_of_a_linear_plant_is_zero_and_of_a_cubic_one_is_measured():
    """g = 0 certifies the whole grid; g(x) = c x³ gives γ(s) = safety · c s²."""
    A = np.array([[[0.5]]])
    B = np.array([[[1.0]]])
    rng = np.random.default_rng(0)

    def linear(ids, X, U):
        return X @ A[0].T + U @ B[0].T

    lin = measure_remainder(linear, A, B, rng, safety=2.0)
    assert np.all(lin.gamma == 0)

    def cubic(ids, X, U):
        return linear(ids, X, U) + 0.3 * X**3

    cub = measure_remainder(cubic, A, B, rng, safety=2.0)
    # the largest ‖g‖/‖z‖ on the sphere of radius s is 0.3 s² (at z = (±s, 0))
    np.testing.assert_allclose(cub.gamma[0], 2.0 * 0.3 * cub.radii**2, rtol=1e-3)


def test_worst_outcome_over_a_support():
    o = np.array([["converged", "slow"], ["fell", "converged"], ["diverged", "unstable"]])
    assert list(worst(o)) == ["slow", "fell", "diverged"]


def test_verdict_agrees_with_a_long_written_out_loop(cartpole):
    """Random gains around K_lin: no false ``converged`` and no gain that converges by
    400 s is called a failure, against a 600 s written-out ``mj_step`` loop."""
    plant, _, _, model, k_lin = cartpole
    rng = np.random.default_rng(7)
    K = k_lin[None] * np.exp(0.7 * rng.standard_normal((30, 1, 4)))
    j = _judge(cartpole, K)
    T_ref = round(600.0 / plant.dt)
    X, _, _ = python_loop_rollout(plant, K, np.tile(X0, (len(K), 1)), T_ref, Q, R)
    with np.errstate(invalid="ignore", over="ignore"):
        ratio = np.linalg.norm(X, axis=2) / np.linalg.norm(X0)  # (b, T_ref + 1)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    bounded = np.all(ratio < 1e4, axis=1)
    t400 = round(400.0 / plant.dt)
    by_400 = bounded & (ratio[:, t400:].max(axis=1) <= 1e-3)
    converged_at_end = bounded & (ratio[:, -1] <= 1e-3)
    outcome = j.outcome
    assert len(set(outcome)) >= 3  # the sample covers several classes
    assert np.all(converged_at_end[outcome == "converged"])  # no false converged
    assert not np.any(by_400 & np.isin(outcome, list(FAILED)))  # none that converge failed


@pytest.mark.parametrize("field,value", [("horizon_s", 0.0), ("horizon_s", np.nan),
                                         ("max_horizon_s", 50.0), ("min_contraction", 1.0),
                                         ("chunk_s", -1.0)])
def test_bad_verdict_settings_are_refused(field, value):
    from hybridpg_mj.errors import InputError

    with pytest.raises(InputError, match=field):
        VerdictConfig(**{field: value}).validate()
