"""Stable-Baselines3's learners with a linear policy, through the task's Gymnasium
environment (the extra ``sb3``: it pulls torch): sb3-contrib's Augmented Random Search
(``sb3-ars``) and SB3's PPO (``sb3-ppo``).

The policy's mean is ``u = W x`` without bias, started at ``W = -K_0``; every transition
the learner steps counts against the run's budget (the oracle's environment charges each
step), so the numbers are comparable with the other methods'.  The environment has the
condition's initial distribution and noise, seeded from the run's rollout stream.  The
learners draw from torch's global generator, seeded from the run's
``numpy.random.Generator``: runs of these methods run one after another, never
concurrently.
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

UNBOUNDED = 1e6
"""The action bound SB3 is given for a user model whose actuator has no limits and whose
card names none (the task cards all have a finite box)."""


def finite_box(env):
    """``env`` with a finite action box (SB3 refuses an infinite one)."""
    import gymnasium as gym

    box = env.action_space
    if not (np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))):
        env.action_space = gym.spaces.Box(np.maximum(box.low, -UNBOUNDED),
                                          np.minimum(box.high, UNBOUNDED), dtype=box.dtype)
    return env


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


def sb3_ars(oracle: Oracle, K0: np.ndarray, s: ARSSettings, rng: np.random.Generator,
            callback: Callable[[np.ndarray], None]) -> np.ndarray:
    import torch
    from sb3_contrib import ARS

    torch.manual_seed(int(rng.integers(2**31)))
    env = finite_box(oracle.env())
    model = ARS("LinearPolicy", env, n_delta=s.n_delta, n_top=s.n_top or None,
                learning_rate=s.learning_rate, delta_std=s.delta_std, zero_policy=False,
                verbose=0, device="cpu")
    layer = model.policy.action_net[0]  # Sequential(Linear(n, p, bias=False))
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(-np.asarray(K0), dtype=layer.weight.dtype))
    # ARS perturbs its own copy of the parameters, taken when it was built
    model.weights = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()

    return learn(model, layer, oracle, callback)


@dataclass(frozen=True)
class PPOSettings:
    """SB3 ``PPO("MlpPolicy", ...)`` with a linear policy (``net_arch=dict(pi=[], vf=[64,
    64])``, the mean's bias held at 0); the defaults are the library's but for the initial
    log standard deviation of the actions."""

    n_steps: int = 2048
    """Transitions per update."""
    batch_size: int = 64
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    """Discount (the benchmark's cost is undiscounted over the horizon)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the actions (0: one N or N·m)."""

    def validate(self) -> None:
        positive("learning_rate", self.learning_rate)
        if not 0 < self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        if self.n_steps < 2 or not 1 <= self.batch_size <= self.n_steps or self.n_epochs < 1:
            raise ValueError(f"need n_steps >= 2, 1 <= batch_size <= n_steps, n_epochs >= 1, "
                             f"got {self.n_steps}, {self.batch_size}, {self.n_epochs}")
        if not -20 <= self.log_std_init <= 5:
            raise ValueError(f"log_std_init must be in [-20, 5], got {self.log_std_init}")


def sb3_ppo(oracle: Oracle, K0: np.ndarray, s: PPOSettings, rng: np.random.Generator,
            callback: Callable[[np.ndarray], None]) -> np.ndarray:
    import torch
    from stable_baselines3 import PPO

    torch.manual_seed(int(rng.integers(2**31)))
    env = finite_box(oracle.env())
    model = PPO("MlpPolicy", env, n_steps=s.n_steps, batch_size=s.batch_size,
                n_epochs=s.n_epochs, learning_rate=s.learning_rate, gamma=s.gamma,
                policy_kwargs={"net_arch": {"pi": [], "vf": [64, 64]},
                               "log_std_init": s.log_std_init},
                seed=None, verbose=0, device="cpu")
    layer = model.policy.action_net  # Linear(n, p)
    with torch.no_grad():
        layer.weight.copy_(torch.as_tensor(-np.asarray(K0), dtype=layer.weight.dtype))
        layer.bias.zero_()
    layer.bias.requires_grad_(False)  # u = W x: a gain, no offset

    return learn(model, layer, oracle, callback)


def learn(model, layer, oracle: Oracle, callback: Callable[[np.ndarray], None]) -> np.ndarray:
    """Run ``model.learn`` on the run's budget, reporting the gain ``K = −W`` of the linear
    ``layer`` at the end of every rollout; the gain when the budget ran out."""
    from stable_baselines3.common.callbacks import BaseCallback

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


def _available() -> bool:
    return installed("sb3_contrib") and installed("stable_baselines3")


SB3_ARS = MethodSpec("sb3-ars", "sb3-contrib ARS, linear policy, through the Gymnasium env",
                     sb3_ars, ARSSettings, requires="sb3", uses_env=True,
                     available=_available)
SB3_PPO = MethodSpec("sb3-ppo", "Stable-Baselines3 PPO, linear policy, through the Gymnasium "
                     "env", sb3_ppo, PPOSettings, requires="sb3", uses_env=True,
                     available=_available)
