"""sb3-contrib's Augmented Random Search with a linear policy, through the task's Gymnasium
environment (the extra ``ars``: it pulls torch).

The policy is ``u = W x`` without bias, started at ``W = -K_0``; every transition ARS
steps counts against the run's budget (the oracle's environment charges each step), so the
numbers are comparable with the other methods'.  ARS draws its perturbations from torch's
global generator, seeded from the run's ``numpy.random.Generator``: runs of this method are
run one after another, never concurrently.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.methods.protocol import (
    BudgetExhausted,
    MethodSpec,
    Oracle,
    installed,
    positive,
)


@dataclass(frozen=True)
class ARSSettings:
    """sb3-contrib ``ARS("LinearPolicy", ...)``; the defaults are the library's."""

    n_delta: int = 8
    """Perturbation directions per update (two episodes each)."""
    n_top: int = 0
    """Best directions kept (0: all n_delta)."""
    learning_rate: float = 0.02
    """Step size of the update."""
    delta_std: float = 0.05
    """Standard deviation of the perturbations."""

    def validate(self) -> None:
        positive("learning_rate", self.learning_rate)
        positive("delta_std", self.delta_std)
        if self.n_delta < 1 or not 0 <= self.n_top <= self.n_delta:
            raise ValueError(f"need n_delta >= 1 and 0 <= n_top <= n_delta, got "
                             f"{self.n_delta}, {self.n_top}")


UNBOUNDED = 1e9
"""The action bound SB3 is given for an actuator without limits."""


def sb3_ars(oracle: Oracle, K0: np.ndarray, s: ARSSettings, rng: np.random.Generator,
            callback: Callable[[np.ndarray], None]) -> np.ndarray:
    import gymnasium as gym
    import torch
    from sb3_contrib import ARS
    from stable_baselines3.common.callbacks import BaseCallback

    torch.manual_seed(int(rng.integers(2**31)))
    env = oracle.env()
    box = env.action_space
    if not (np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))):
        # SB3 needs a finite box; this one never clips a loop that stays in the verdict's bound
        env.action_space = gym.spaces.Box(np.maximum(box.low, -UNBOUNDED),
                                          np.minimum(box.high, UNBOUNDED), dtype=box.dtype)
    model = ARS("LinearPolicy", env, n_delta=s.n_delta, n_top=s.n_top or None,
                learning_rate=s.learning_rate, delta_std=s.delta_std, zero_policy=False,
                verbose=0, device="cpu")
    layer = model.policy.action_net[0]  # Sequential(Linear(n, p, bias=False))
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(-np.asarray(K0), dtype=layer.weight.dtype))
    # ARS perturbs its own copy of the parameters, taken when it was built
    model.weights = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()

    def gain() -> np.ndarray:
        return -layer.weight.detach().cpu().numpy().astype(float).reshape(oracle.p, oracle.n)

    class Report(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            callback(gain())

    try:
        model.learn(total_timesteps=oracle.budget, callback=Report())
    except BudgetExhausted:
        pass
    return gain()


SB3_ARS = MethodSpec("sb3-ars", "sb3-contrib ARS, linear policy, through the Gymnasium env",
                     sb3_ars, ARSSettings, requires="ars", uses_env=True,
                     available=lambda: installed("sb3_contrib"))
