"""Throughput of the rollout engine against MuJoCo's own limits, measured side by side.

Five rates on one model, batch and thread count, in env-steps per second:

* ``engine``: :func:`hybridpg_mj.rollout.evaluate`, closed loop as it runs: the feedback
  inside MuJoCo's loop (:mod:`hybridpg_mj.plants.native`), or the numpy loop where that is
  not available (``engine_path`` says which);
* ``numpy_engine``: the same with the feedback in numpy between ``mujoco.batch`` steps;
* ``open_loop``: ``mujoco.rollout`` with a fixed control sequence, the C limit;
* ``step_loop``: the same fixed controls written into a ``mujoco.batch.Batch`` and stepped
  one call per step from Python, with no feedback: the limit of any closed loop that, like
  the engine, must read the state after every step (the engine's feedback and cost are
  what it adds to this);
* ``python_loop``: one ``MjData`` per system and a plain Python ``mj_step`` loop with the
  feedback computed per system — what one writes without a batch engine.

``python_loop_rollout`` is also the reference that the engine must match exactly.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from hybridpg_mj.plants import MujocoPlant, native
from hybridpg_mj.rollout import evaluate


def engine_path() -> str:
    """``"native"`` (the feedback inside MuJoCo's loop) or ``"numpy: <why>"``."""
    why = native.status()
    return "native" if why is None else f"numpy: {why}"


def python_loop_rollout(
    plant: MujocoPlant,
    K: np.ndarray,
    x0: np.ndarray,
    T: int,
    Q: np.ndarray,
    R: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-system ``mj_step`` loop; returns ``(X: (b, T+1, n), U: (b, T+1, p), raw cost (b,))``.

    ``Q`` and ``R`` must be diagonal.  The raw cost is the sum before any stability
    test; the arithmetic is the engine's, term by term, so results are equal exactly.
    """
    m, b = plant.model, K.shape[0]
    x0 = np.broadcast_to(x0, (b, plant.n))
    q, r = np.diag(Q), np.diag(R)
    X = np.empty((b, T + 1, plant.n))
    U = np.empty((b, T + 1, plant.p))
    cost = np.empty(b)
    data = mujoco.MjData(m)
    for i in range(b):
        mujoco.mj_resetData(m, data)
        data.qpos[plant.qpos_ids] = x0[i, : plant.nq]
        data.qvel[plant.qvel_ids] = x0[i, plant.nq :]
        x = x0[i].copy()
        acc_x, acc_u = np.zeros(plant.n), np.zeros(plant.p)
        for t in range(T + 1):
            u = K[i, :, 0] * x[0]
            for j in range(1, plant.n):
                u = u + K[i, :, j] * x[j]
            u = -u
            acc_x += x * x * q  # the engine's order: (x x) q
            acc_u += u * u * r
            X[i, t], U[i, t] = x, u
            if t == T:
                break
            data.ctrl[plant.ctrl_ids] = u
            mujoco.mj_step(m, data)
            x = np.concatenate([data.qpos[plant.qpos_ids], data.qvel[plant.qvel_ids]])
        cost[i] = acc_x.sum() + acc_u.sum()
    return X, U, cost


def _stable_gains(plant: MujocoPlant, batch: int, rng: np.random.Generator) -> np.ndarray:
    from hybridpg_mj.control import linearize, lqr

    A, B = linearize(plant)
    K = lqr(A, B, np.eye(plant.n), np.eye(plant.p)).K
    return K[None] * (1.0 + 0.05 * rng.standard_normal((batch, 1, 1)))


def _open_loop_inputs(plant: MujocoPlant, batch: int, steps: int, threads: int,
                      rng: np.random.Generator):
    """``(initial states (batch, nstate), controls (batch, steps, nu), datas)`` of
    ``mujoco.rollout``: every system from the model's initial state."""
    m = plant.model
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, mujoco.MjData(m), state0, spec)
    control = 0.01 * rng.standard_normal((batch, steps, m.nu))
    return np.tile(state0, (batch, 1)), control, [mujoco.MjData(m) for _ in range(threads)]


def open_loop_rate(plant: MujocoPlant, batch: int, steps: int, threads: int,
                   seed: int = 0, repeats: int = 3) -> float:
    """MuJoCo's own open-loop rate (``mujoco.rollout``, env-steps/s, best of ``repeats``)."""
    initial, control, datas = _open_loop_inputs(plant, batch, steps, threads,
                                                np.random.default_rng(seed))
    best = 0.0
    with mj_rollout.Rollout(nthread=threads) as roll:
        roll.rollout(plant.model, datas, initial, control[:, :10])  # warms the pool
        for _ in range(repeats):
            t0 = time.perf_counter()
            roll.rollout(plant.model, datas, initial, control)
            best = max(best, batch * steps / (time.perf_counter() - t0))
    return best


def step_loop(plant: MujocoPlant, control: np.ndarray, threads: int) -> float:
    """Seconds to step ``control: (batch, steps, nu)`` through a ``mujoco.batch.Batch``, one
    ``Batch.step`` per time step (the batch is built and warmed first, not timed)."""
    batch, steps = control.shape[:2]
    sim = mujoco.batch.Batch(plant.model, nsim=batch, nthread=threads)
    ctrl = sim.bind("ctrl")
    sim.step(None, nstep=1)  # warms the pool
    sim.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    t0 = time.perf_counter()
    for t in range(steps):
        ctrl[...] = control[:, t]
        sim.step(None, nstep=1)
    return time.perf_counter() - t0


def step_loop_rate(plant: MujocoPlant, batch: int, steps: int, threads: int,
                   seed: int = 0, repeats: int = 3) -> float:
    """:func:`step_loop`'s rate (env-steps/s, best of ``repeats``) on :func:`open_loop_rate`'s
    controls."""
    _, control, _ = _open_loop_inputs(plant, batch, steps, threads, np.random.default_rng(seed))
    return max(batch * steps / step_loop(plant, control, threads) for _ in range(repeats))


def run_bench(
    plant: MujocoPlant, batch: int = 512, steps: int = 1000, threads: int = 2, seed: int = 0,
    repeats: int = 3,
) -> dict:
    """Measure the four rates in one run; returns the ``hybridpg bench`` JSON object.

    The engine, the open-loop rollout and the step loop are timed ``repeats`` times,
    interleaved, and the best of each is kept (the machine is shared: the best is the least
    disturbed); the slow Python loop is timed once.
    """
    rng = np.random.default_rng(seed)
    K = _stable_gains(plant, batch, rng)
    x0 = np.array([0.1, 0.1, 0.0, 0.0])[: plant.n]
    Q, R = np.eye(plant.n), np.eye(plant.p)

    m = plant.model
    initial, control, datas = _open_loop_inputs(plant, batch, steps, threads, rng)

    engine = numpy_engine = open_loop = stepped = 0.0
    evaluate(plant, K, x0, 10, Q, R, threads=threads)  # builds and warms the batch
    with native.numpy_loop():
        evaluate(plant, K, x0, 10, Q, R, threads=threads)
    with mj_rollout.Rollout(nthread=threads) as roll:
        roll.rollout(m, datas, initial, control[:, :10])  # warms the pool
        for _ in range(repeats):
            t0 = time.perf_counter()
            evaluate(plant, K, x0, steps, Q, R, threads=threads)
            engine = max(engine, batch * steps / (time.perf_counter() - t0))
            with native.numpy_loop():
                t0 = time.perf_counter()
                evaluate(plant, K, x0, steps, Q, R, threads=threads)
                numpy_engine = max(numpy_engine, batch * steps / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            roll.rollout(m, datas, initial, control)
            open_loop = max(open_loop, batch * steps / (time.perf_counter() - t0))
            stepped = max(stepped, batch * steps / step_loop(plant, control, threads))

    t0 = time.perf_counter()
    python_loop_rollout(plant, K, x0, steps, Q, R)
    python_loop = batch * steps / (time.perf_counter() - t0)
    return {
        "engine_path": engine_path(),
        "engine_steps_per_s": engine,
        "numpy_engine_steps_per_s": numpy_engine,
        "open_loop_steps_per_s": open_loop,
        "python_loop_steps_per_s": python_loop,
        "step_loop_steps_per_s": stepped,
        "ratio_vs_open_loop": engine / open_loop,
        "ratio_numpy_engine_vs_open_loop": numpy_engine / open_loop,
        "ratio_vs_numpy_engine": engine / numpy_engine,
        "ratio_step_loop_vs_open_loop": stepped / open_loop,
        "ratio_vs_step_loop": engine / stepped,
        "ratio_vs_python_loop": engine / python_loop,
        "batch": batch,
        "steps": steps,
        "threads": threads,
    }
