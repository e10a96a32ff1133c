"""The tasks as Gymnasium environments: Gymnasium's own checker on every card, the return of
K_lin equal to the engine's cost, and the vector environment equal to the single one step
for step (next-step autoreset included)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import hybridpg_mj.envs as envs
from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import TASKS
from hybridpg_mj.rollout import ClosedLoop
from tests.conftest import buildable

CARDS = [c for c in TASKS if buildable(c)]


def test_every_card_has_an_id():
    assert envs.IDS == [f"hybridpg/{c}-v0" for c in TASKS]
    assert all(i in gym.registry for i in envs.IDS)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("card", CARDS)
def test_check_env_passes(card):
    env = gym.make(envs.env_id(card)).unwrapped
    check_env(env, skip_render_check=True)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, env.spec_.x0)


@pytest.mark.parametrize("card", ["cartpole", "gym-inverted-pendulum"])
def test_return_of_k_lin_is_minus_the_engine_cost(card):
    env = envs.TaskEnv(card)
    sp = env.spec_
    A, B = linearize(sp.plant)
    K = lqr(A, B, sp.Q, sp.R).K
    obs, _ = env.reset()
    total, steps, done = 0.0, 0, False
    while not done:
        # the engine clips -K x to the actuator's box; the env clips its action the same way
        obs, reward, term, trunc, _ = env.step(-K @ obs)
        total += reward
        steps += 1
        done = term or trunc
    assert steps == sp.T and trunc and not term
    loop = ClosedLoop(sp.plant, K, sp.x0, sp.Q, sp.R, threads=1)
    loop.run(sp.T, final_term=False)
    assert abs(-total - loop.cost[0]) <= 1e-12 * loop.cost[0]


def _unbounded(env):
    """``env`` with its action box opened (so that a push can leave the divergence bound
    within a short horizon; the card's ±30 N never would)."""
    loops = env.unwrapped._loops
    loops.lo, loops.hi = np.full_like(loops.lo, -np.inf), np.full_like(loops.hi, np.inf)
    return env


def test_termination_never_pays():
    env = _unbounded(envs.TaskEnv("cartpole", horizon=200))
    env.reset()
    total, done = 0.0, False
    while not done:
        _, reward, term, trunc, _ = env.step(np.array([1e6]))  # push until it leaves the bound
        total += reward
        done = term or trunc
    assert term
    stay = envs.TaskEnv("cartpole", horizon=200)
    obs, _ = stay.reset()
    calm = sum(stay.step(np.zeros(1))[1] for _ in range(200))
    assert total < calm


def test_vector_env_equals_single_envs_step_for_step():
    b, T = 4, 40
    vec = gym.make_vec("hybridpg/cartpole-v0", num_envs=b, vectorization_mode="vector_entry_point",
                       horizon=T)
    _unbounded(vec)
    singles = [_unbounded(envs.TaskEnv("cartpole", horizon=T)) for _ in range(b)]
    sp = singles[0].spec_
    A, B = linearize(sp.plant)
    K = lqr(A, B, sp.Q, sp.R).K
    gains = K[None] * np.array([1.0, 0.9, 1.2, -3.0])[:, None, None]  # the last one falls
    obs_v, _ = vec.reset()
    obs_s = np.stack([e.reset()[0] for e in singles])
    done = np.zeros(b, dtype=bool)
    terminated_somewhere = False
    for _ in range(3 * T):
        act = -(gains * obs_v[:, None, :]).sum(axis=-1)  # the same arithmetic per row
        obs_v, rew_v, term_v, trunc_v, _ = vec.step(act)
        for i, e in enumerate(singles):
            if done[i]:  # next-step autoreset: the action is ignored, the episode restarts
                o, r, te, tr = e.reset()[0], 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(-(gains[i] * obs_s[i][None, :]).sum(axis=-1))
            obs_s[i] = o
            assert rew_v[i] == r and term_v[i] == te and trunc_v[i] == tr
            done[i] = te or tr
            terminated_somewhere |= te
        np.testing.assert_array_equal(obs_v, obs_s)
    assert terminated_somewhere


def test_bad_actions_and_states_are_named_errors():
    env = envs.TaskEnv("cartpole", horizon=5)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(1))  # before reset
    for x0, what in (([0.1], "shape"), ([np.nan, 0, 0, 0], "finite"), (["a"] * 4, "numbers"),
                     ([1e300, 0, 0, 0], "beyond")):
        with pytest.raises(ValueError, match=f"options\\['x0'\\].*{what}"):
            env.reset(options={"x0": x0})
    env.reset()
    for action, what in ((None, "None"), (np.zeros(2), "shape"), (np.array([np.nan]), "finite"),
                         ("x", "numbers")):
        with pytest.raises(ValueError, match=f"action.*{what}|{what}.*action"):
            env.step(action)
    for _ in range(5):
        *_, term, trunc, _ = env.step(np.zeros(1))
    assert trunc and not term
    with pytest.raises(gym.error.ResetNeeded):  # after the episode ended
        env.step(np.zeros(1))
    vec = envs.TaskVectorEnv(3, "cartpole", horizon=5)
    with pytest.raises(ValueError, match="shape"):
        vec.reset(options={"x0": np.zeros((2, 4)) + 0.1})
    vec.reset(options={"x0": np.full((3, 4), 0.1)})  # one state per copy is taken
    with pytest.raises(ValueError, match="action must have shape \\(3, 1\\)"):
        vec.step(np.zeros(3))


def test_vector_env_with_per_copy_states_autoresets_as_sync_vector_env():
    """A per-copy x0 at reset, then next-step autoresets: equal to SyncVectorEnv over single
    environments (which reset to the card's x0 on autoreset: no options are passed then)."""
    b, T = 3, 4
    x0 = np.array([[0.1, 0.0, 0.0, 0.0], [0.0, 0.2, 0.0, 0.0], [0.0, 0.0, 0.3, 0.0]])
    vec = envs.TaskVectorEnv(b, "cartpole", horizon=T)
    sync = gym.vector.SyncVectorEnv([lambda: envs.TaskEnv("cartpole", horizon=T)] * b)
    obs_v, _ = vec.reset(options={"x0": x0})
    sync.reset()  # SyncVectorEnv passes one options to all: each sub-env's x0 by hand
    obs_s = np.stack([e.reset(options={"x0": x0[i]})[0] for i, e in enumerate(sync.envs)])
    np.testing.assert_array_equal(obs_v, obs_s)
    for t in range(3 * T):
        act = np.full((b, 1), 0.01 * t)
        ov, rv, tv, trv, _ = vec.step(act)
        os_, rs, ts, trs, _ = sync.step(act)
        np.testing.assert_array_equal(ov, os_)
        np.testing.assert_array_equal(rv, rs)
        np.testing.assert_array_equal(tv, ts)
        np.testing.assert_array_equal(trv, trs)


def test_complex_inputs_and_a_bad_num_envs_are_named():
    env = envs.TaskEnv("cartpole", horizon=5)
    with pytest.raises(ValueError, match="real numbers"):
        env.reset(options={"x0": np.array([0.1j, 0, 0, 0])})
    env.reset()
    with pytest.raises(ValueError, match="real numbers"):
        env.step(np.array([1 + 1j]))
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="num_envs"):
            envs.TaskVectorEnv(bad, "cartpole")


@pytest.mark.parametrize("condition", ["spread+noisy", "gaussian"])
def test_vector_env_under_a_condition_equals_sync_vector_env(condition):
    """x0 ~ D at every (auto)reset and the noise at every step, from per-copy generators
    seeded as SyncVectorEnv seeds its copies: the same numbers, bit for bit."""
    b, T = 3, 6
    vec = envs.TaskVectorEnv(b, "cartpole", horizon=T, condition=condition)
    sync = gym.vector.SyncVectorEnv(
        [lambda: envs.TaskEnv("cartpole", horizon=T, condition=condition)] * b)
    ov, _ = vec.reset(seed=11)
    os_, _ = sync.reset(seed=11)
    np.testing.assert_array_equal(ov, os_)
    assert len({tuple(o) for o in ov}) == b  # the copies drew different states
    K = np.array([[-1.0, 20.0, -2.0, 5.0]])
    for _ in range(3 * T):
        act = -(K[None] * ov[:, None, :]).sum(axis=-1)
        ov, rv, tv, trv, _ = vec.step(act)
        os_, rs, ts, trs, _ = sync.step(act)
        for a, s in ((ov, os_), (rv, rs), (tv, ts), (trv, trs)):
            np.testing.assert_array_equal(a, s)


def test_the_double_cartpoles_noise_leaves_k_lin_bounded():
    """Under spread+noisy each card's noise is the condition's times its noise_scale; on the
    double cart-pole (0.1: 0.005 N·m of process noise) K_lin's noisy episodes stay bounded."""
    from hybridpg_mj.plants import task

    card = task("double-cartpole")
    assert card.noise_scale == 0.1
    T = 300
    vec = envs.TaskVectorEnv(8, "double-cartpole", horizon=T, condition="spread+noisy")
    sp = vec.spec_
    assert (sp.sensor, sp.process) == pytest.approx((0.001, 0.005))
    A, B = linearize(sp.plant)
    K = lqr(A, B, sp.Q, sp.R).K
    obs, _ = vec.reset(seed=3)
    for _ in range(T - 1):
        obs, _, term, trunc, _ = vec.step(-(K[None] * obs[:, None, :]).sum(axis=-1))
        assert not term.any()
