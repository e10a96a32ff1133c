"""Steps per second of the task's Gymnasium environments, side by side in one process.

    python runners/env_speed.py [--card cartpole] [--envs 256] [--steps 600] [--repeats 3]

Drives ``--envs`` copies of the card with perturbed LQR gains for ``--steps`` steps through
(1) the vector environment (one ``mujoco.batch`` simulator), (2) Gymnasium's
``SyncVectorEnv`` of the single environment (a tenth of the steps: it is slow), and (3) the
engine's own closed loop (``ClosedLoop``, the same gains and batch), interleaved
``--repeats`` times; prints the median steps/s of each and the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import gymnasium as gym
    import numpy as np

    import hybridpg_mj.envs as envs
    from hybridpg_mj.control import linearize, lqr
    from hybridpg_mj.rollout import ClosedLoop
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None


def drive(env, gains: np.ndarray, steps: int) -> float:
    obs, _ = env.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, *_ = env.step(-(gains * obs[:, None, :]).sum(axis=-1))
    return steps * len(gains) / (time.perf_counter() - t0)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--card", default="cartpole", help="task card")
    parser.add_argument("--envs", type=int, default=256, help="copies (the batch)")
    parser.add_argument("--steps", type=int, default=600, help="steps of each copy")
    parser.add_argument("--threads", type=int, default=None, help="simulator threads")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats")
    args = parser.parse_args()
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    spec = envs.TaskSpec.of(args.card)
    A, B = linearize(spec.plant)
    K = lqr(A, B, spec.Q, spec.R).K
    gains = K[None] * np.random.default_rng(0).uniform(0.8, 1.2, (args.envs, 1, 1))
    vec = envs.TaskVectorEnv(args.envs, args.card, threads=args.threads)
    sync = gym.vector.SyncVectorEnv([lambda: envs.TaskEnv(args.card)] * args.envs)
    rates: dict[str, list[float]] = {"vector env": [], "SyncVectorEnv": [], "engine": []}
    for _ in range(max(1, args.repeats)):
        rates["vector env"].append(drive(vec, gains, args.steps))
        rates["SyncVectorEnv"].append(drive(sync, gains, max(1, args.steps // 10)))
        loop = ClosedLoop(spec.plant, gains, spec.x0, spec.Q, spec.R, threads=args.threads)
        t0 = time.perf_counter()
        loop.run(args.steps)
        rates["engine"].append(args.steps * args.envs / (time.perf_counter() - t0))
    med = {k: statistics.median(v) for k, v in rates.items()}
    for name, rate in med.items():
        print(f"{name:<14} {rate:12,.0f} steps/s")
    print(f"vector env / SyncVectorEnv: {med['vector env'] / med['SyncVectorEnv']:.1f}x")
    print(f"vector env / engine:        {med['vector env'] / med['engine']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
