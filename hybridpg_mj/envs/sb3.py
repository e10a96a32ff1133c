"""A Stable-Baselines3 ``VecEnv`` over the batched vector environment (the extra ``sb3``).

SB3 resets a copy in the step that ends its episode (the returned observation is the new
episode's first, the last one is ``infos[i]["terminal_observation"]``) and keeps
``TimeLimit.truncated``; Gymnasium 1.x's vector environments reset in the next step.  This
adapter runs :class:`~hybridpg_mj.envs.TaskVectorEnv` in SB3's convention, so that it
equals SB3's ``DummyVecEnv`` over the single environments with the same seeds, step for
step (``tests/envs/test_envs.py``), while all copies advance in one simulator::

    from stable_baselines3 import PPO
    from hybridpg_mj.envs import TaskVectorEnv
    from hybridpg_mj.envs.sb3 import SB3VecEnv

    venv = SB3VecEnv(TaskVectorEnv(16, "cartpole", condition="spread"))
    PPO("MlpPolicy", venv).learn(10_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from hybridpg_mj.envs import TaskVectorEnv


class SB3VecEnv(VecEnv):
    """``env``'s copies as an SB3 vector environment (same-step autoreset)."""

    def __init__(self, env: TaskVectorEnv):
        env = getattr(env, "unwrapped", env)
        if not isinstance(env, TaskVectorEnv):
            raise TypeError(f"SB3VecEnv needs a hybridpg_mj TaskVectorEnv, got "
                            f"{type(env).__name__}")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.env.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(
            self.env.action_space.shape)

    def step_wait(self):
        obs, reward, term, trunc, _ = self.env.step(self._actions)
        done = term | trunc
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": bool(trunc[i] and not term[i])}
                                       for i in range(self.num_envs)]
        ended = np.flatnonzero(done)
        if ended.size:
            for i in ended:
                infos[i]["terminal_observation"] = obs[i].copy()
            obs = self.env.restart(ended)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [getattr(self.env, method_name)(*args, **kwargs)
                for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        return [indices] if isinstance(indices, int) else list(indices)
