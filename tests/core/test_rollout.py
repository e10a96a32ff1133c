"""The batched engine: exact agreement with a per-system loop, divergence, determinism."""

import mujoco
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


def _plain_noisy_loop(plant, K, x0, S, P, bound):
    """My own ``mj_step`` loop (frame_skip steps per control step): the controller sees
    ``x + S[t]``, ``qfrc_applied = P[t]``; u is summed column by column as the engine does.
    Returns ``(X (T+1, n), steps until |x| left the bound or T)``."""
    m, d = plant.model, mujoco.MjData(plant.model)
    d.qpos[plant.qpos_ids] = x0[: plant.nq] + plant.qpos_eq[plant.qpos_ids]
    d.qvel[plant.qvel_ids] = x0[plant.nq :]
    x, X = x0.copy(), [x0.copy()]
    for t in range(len(P)):
        seen = x + S[t]
        u = K[:, 0] * seen[0]
        for j in range(1, plant.n):
            u = u + K[:, j] * seen[j]
        d.ctrl[plant.ctrl_ids] = -u + plant.ctrl_eq[plant.ctrl_ids]
        d.qfrc_applied[plant.qvel_ids] = P[t]
        for _ in range(plant.frame_skip):
            mujoco.mj_step(m, d)
        x = np.concatenate([d.qpos[plant.qpos_ids] - plant.qpos_eq[plant.qpos_ids],
                            d.qvel[plant.qvel_ids]])
        X.append(x.copy())
        if not np.abs(x).max() <= bound:
            return np.array(X), t + 1
    return np.array(X), len(P)


@pytest.mark.parametrize("process", [0.005, 0.05])
def test_noisy_rollouts_equal_a_plain_loop_on_a_frame_skip_card(process):
    """Sensor and process noise on the double cart-pole (frame_skip 5) equal my own loop.
    At its card's level (0.1 × the noisy condition's 0.05 N·m) K_lin stays up for 200 steps;
    at the condition's unscaled level both loops see the same fall at the same step."""
    from hybridpg_mj.plants import task
    from hybridpg_mj.rollout import ClosedLoop

    card = task("double-cartpole")
    plant = card.build()
    Qd, Rd = (np.diag(w) for w in card.weights(plant.n, plant.p))
    K = lqr(*linearize(plant), Qd, Rd).K
    assert plant.frame_skip == 5
    rng = np.random.default_rng(4)
    T, b, n = 200, 3, plant.n
    x0 = np.asarray(card.x0) + 0.05 * rng.standard_normal((b, n))
    S = 0.1 * process / 5 * rng.standard_normal((b, T + 1, n))
    P = process * rng.standard_normal((b, T, n // 2))
    loop = ClosedLoop.empty(plant, b, Qd, Rd)
    loop.load(np.arange(b), np.repeat(K[None], b, axis=0), x0, noise=(S, P))
    X, _ = loop.run(T, trajectories=True)
    for i in range(b):
        bound = 1e4 * max(1.0, np.abs(x0[i]).max())
        own, steps = _plain_noisy_loop(plant, K, x0[i], S[i], P[i], bound)
        if process == 0.005:
            assert steps == T and not loop.diverged[i]
            np.testing.assert_array_equal(X[i], own)
        else:  # K_lin falls within 2 s; the same step up to one of rounding's growth
            assert steps < 60 and loop.diverged[i]
            assert abs(int(loop.t[i]) - steps) <= 1
            np.testing.assert_allclose(X[i, : steps - 10], own[: steps - 10], rtol=1e-6,
                                       atol=1e-6)
