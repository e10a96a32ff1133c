"""The feedback inside MuJoCo's loop (plants/native.py) gives exactly the numbers of the
numpy loop and of a plain ``mj_step`` loop written here, on every kind of plant card: an
equilibrium offset, saturating inputs, several physics steps per control step, weights that
are not diagonal, rows that diverge, calls on some rows, costs accumulated or not."""

import mujoco
import numpy as np
import pytest

from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import make_plant, native
from hybridpg_mj.rollout import ClosedLoop
from tests.conftest import buildable

CARDS = [c for c in ("cartpole", "double-cartpole", "gym-inverted-pendulum", "dmc-cartpole")
         if buildable(c)]


def _case(card: str, b: int = 60):
    plant = make_plant(card)
    A, B = linearize(plant)
    K = lqr(A, B, np.eye(plant.n), np.eye(plant.p)).K
    rng = np.random.default_rng(7)
    gains = K[None] * (1 + 0.3 * rng.standard_normal((b, 1, 1)))
    gains[::5] *= 4.0  # some diverge
    x0 = 0.3 * rng.standard_normal((b, plant.n))
    Q = np.eye(plant.n) + 0.05 * np.ones((plant.n, plant.n))  # not diagonal
    R = np.diag(np.arange(1.0, plant.p + 1))
    return plant, gains, x0, Q, R


def _drive(plant, gains, x0, Q, R) -> ClosedLoop:
    """A loop advanced the way the verdict and the scheduler advance theirs."""
    loop = ClosedLoop(plant, gains, x0, Q, R, threads=2)
    b = loop.b
    some = np.arange(b) % 3 != 1
    loop.run(150, some, accumulate=np.arange(b) % 4 != 0, final_term=False)
    loop.run(100, final_term=np.arange(b) % 2 == 0)
    loop.load(np.arange(0, b, 6), gains[1:b:6][: len(range(0, b, 6))], x0[: len(range(0, b, 6))])
    loop.run(300)
    loop.run(0)
    return loop


@pytest.mark.parametrize("card", CARDS)
def test_the_native_loop_gives_the_numpy_loops_numbers_exactly(card):
    assert native.status() is None
    plant, gains, x0, Q, R = _case(card)
    inside = _drive(plant, gains, x0, Q, R)
    with native.numpy_loop():
        numpy = _drive(plant, gains, x0, Q, R)
    for name in ("cost", "diverged", "t", "x", "alive"):
        np.testing.assert_array_equal(getattr(inside, name), getattr(numpy, name), err_msg=name)
    assert (inside.simulated, inside.calls) == (numpy.simulated, numpy.calls)
    assert inside.diverged.sum() < inside.b
    assert plant.input_limits is not None or inside.diverged.sum() > 0  # saturating: bounded


def test_the_native_loop_equals_a_plain_mj_step_loop():
    """Gymnasium's pendulum (the equilibrium is tilted, the input saturates at ±3, two
    physics steps per control step) against a loop of mj_step written here."""
    plant = make_plant("gym-inverted-pendulum")
    A, B = linearize(plant)
    K = 2.0 * lqr(A, B, np.eye(4), np.eye(1)).K  # saturates at the start
    x0 = np.array([0.25, -0.5, 0.1, -0.6])
    T = 200
    loop = ClosedLoop(plant, K, x0, np.eye(4), np.eye(1), threads=1)
    loop.run(T)
    m = plant.model
    d = mujoco.MjData(m)
    qid, vid, cid = plant.qpos_ids, plant.qvel_ids, plant.ctrl_ids
    eq, ceq = plant.qpos_eq[qid], plant.ctrl_eq[cid]
    lo, hi = plant.input_limits
    d.qpos[qid] = x0[:2] + eq
    d.qvel[vid] = x0[2:]
    x, acc_x, acc_u, saturated = x0.copy(), np.zeros(4), np.zeros(1), 0
    for t in range(T + 1):
        u = K[:, 0] * x[0]
        for j in range(1, 4):
            u = u + K[:, j] * x[j]
        u = np.clip(-u, lo, hi)
        saturated += bool(np.any((u == lo) | (u == hi)))
        acc_x += x * x * 1.0
        acc_u += u * u * 1.0
        if t == T:
            break
        d.ctrl[cid] = u + ceq
        for _ in range(plant.frame_skip):
            mujoco.mj_step(m, d)
        x = np.concatenate([d.qpos[qid] - eq, d.qvel[vid]])
    np.testing.assert_array_equal(loop.x[0], x)
    assert loop.cost[0] == acc_x.sum() + acc_u.sum() and saturated > 0


def test_the_callback_is_installed_only_during_a_call_and_touches_no_other_simulation():
    plant, gains, x0, Q, R = _case("cartpole", b=4)
    import ctypes

    mine = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(lambda m, d: None)
    mujoco.set_mjcb_control(mine)  # a user's own C control callback
    try:
        loop = ClosedLoop(plant, gains, x0, Q, R, threads=1)
        loop.run(20)
        assert mujoco.get_mjcb_control() is mine  # put back after the native call
    finally:
        mujoco.set_mjcb_control(None)
    m = plant.model  # a simulation that carries no magic number is left alone
    d = mujoco.MjData(m)
    d.ctrl[:] = 0.25
    with native.installed():
        mujoco.mj_step(m, d)
    assert d.ctrl[0] == 0.25


def test_the_numpy_loop_can_be_asked_for(monkeypatch):
    from hybridpg_mj.bench import engine_path

    assert engine_path() == "native"
    monkeypatch.setenv("HYBRIDPG_ENGINE", "python")
    assert engine_path() == "numpy: HYBRIDPG_ENGINE=python"
    plant, gains, x0, Q, R = _case("cartpole", b=6)
    loop = ClosedLoop(plant, gains, x0, Q, R, threads=1)
    assert loop._table is None  # the numpy loop, the same numbers (above)
