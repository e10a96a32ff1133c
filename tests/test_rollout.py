"""The batched engine: exact agreement with a per-system loop, divergence, determinism."""

import numpy as np
import pytest

from hybridpg_mj.bench import python_loop_rollout
from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import make_plant
from hybridpg_mj.rollout import evaluate

X0 = np.array([0.8, 0.8, 0.2, 0.2])
Q, R = np.eye(4), np.eye(1)


@pytest.fixture(scope="module")
def k_lin():
    plant = make_plant("cartpole")
    A, B = linearize(plant)
    return lqr(A, B, Q, R).K


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_batch_equals_python_loop_exactly(k_lin, threads, rng):
    plant = make_plant("cartpole")
    K = k_lin[None] * (1 + 0.1 * rng.standard_normal((7, 1, 4)))
    K[3] = 0.0  # one that falls over
    x0 = X0 * (1 + 0.1 * rng.standard_normal((7, 4)))
    res = evaluate(plant, K, x0, 300, Q, R, threads=threads, trajectories=True)
    X, U, cost = python_loop_rollout(plant, K, x0, 300, Q, R)
    kept = ~res.diverged  # a diverged system is parked by the engine, not by the loop
    assert kept.sum() >= 6 and res.stabilised.sum() >= 5
    np.testing.assert_array_equal(res.X[kept], X[kept])
    np.testing.assert_array_equal(res.U[kept], U[kept])
    np.testing.assert_array_equal(res.costs[res.stabilised], cost[res.stabilised])
    assert not res.stabilised[3]


def test_same_inputs_give_identical_results(k_lin):
    plant = make_plant("cartpole")
    K = np.repeat(k_lin[None], 5, axis=0) * np.linspace(0.5, 1.5, 5)[:, None, None]
    a = evaluate(plant, K, X0, 500, Q, R, threads=2)
    b = evaluate(plant, K, X0, 500, Q, R, threads=1)
    np.testing.assert_array_equal(a.costs, b.costs)
    np.testing.assert_array_equal(a.stabilised, b.stabilised)


def test_batch_position_does_not_change_a_result(k_lin):
    plant = make_plant("cartpole")
    alone = evaluate(plant, k_lin, X0, 400, Q, R).costs[0]
    K = np.repeat(k_lin[None], 9, axis=0)
    K[:4] *= 3.0
    K[5:] *= 0.1
    assert evaluate(plant, K, X0, 400, Q, R).costs[4] == alone


def test_lqr_stabilises_both_plants_and_cost_is_finite(k_lin):
    for name in ("cartpole", "cartpole-analytic"):
        res = evaluate(make_plant(name), k_lin, X0, 2000, Q, R)
        assert res.stabilised[0] and np.isfinite(res.costs[0])
        assert res.samples == 2000


def test_falling_pendulum_is_not_stabilised():
    """K = 0: the pole falls and swings below the cart, bounded but not converged."""
    for name in ("cartpole", "cartpole-analytic"):
        res = evaluate(make_plant(name), np.zeros((1, 4)), X0, 2000, Q, R, trajectories=True)
        assert not res.stabilised[0] and res.costs[0] == np.inf
        assert np.abs(res.X[0, :, 1]).max() > np.pi / 2  # it did fall past horizontal


def test_diverging_gain_gets_infinite_cost(k_lin):
    res = evaluate(make_plant("cartpole"), -10 * k_lin, X0, 2000, Q, R)
    assert res.diverged[0] and not res.stabilised[0] and res.costs[0] == np.inf


def test_mujoco_reset_on_bad_acceleration_never_gives_finite_cost(k_lin):
    """A force so large that MuJoCo flags a bad QACC and resets the state to qpos0 (the
    equilibrium): the reset would look like convergence; the fault flag must catch it."""
    plant = make_plant("cartpole")
    K = k_lin * 1e13  # first step: qacc ~ 1e13 > mjMAXVAL -> warning, reset
    sim = plant.simulator(1)
    sim.set_state(X0[None])
    sim.step(-(X0[None] @ K.T))
    assert sim.faulted()[0]
    res = evaluate(plant, K, X0, 50, Q, R, criterion=_no_bound())
    assert res.diverged[0] and not res.stabilised[0] and res.costs[0] == np.inf


def _no_bound():
    from hybridpg_mj.rollout import Criterion

    return Criterion(bound=np.inf)


def test_memory_without_trajectories_is_O_batch():
    """1024 x 2000 without trajectories: peak traced numpy memory well under 200 MB."""
    import tracemalloc

    plant = make_plant("cartpole-analytic")
    K = np.zeros((1024, 1, 4))
    tracemalloc.start()
    evaluate(plant, K, X0, 2000, Q, R)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 20e6
