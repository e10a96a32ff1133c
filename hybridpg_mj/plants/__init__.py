"""Plants: the registry of named plants (task cards) and the classes behind them.

``make_plant("cartpole")`` (the default, MuJoCo) and ``make_plant("cartpole-analytic")``
(the paper's equations, forward Euler) are the two cart-poles; the other cards
(:data:`TASKS`) are dm_control's and Gymnasium's pendulums and our double cart-pole.
``make_model_plant(path)`` takes any MJCF file; ``SyntheticPlant`` a user-supplied
``(A, B, f)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from pathlib import Path

from hybridpg_mj.plants.analytic import (
    CartPoleAnalytic,
    CartPoleParams,
    SyntheticPlant,
    paper_synthetic_f,
)
from hybridpg_mj.plants.base import Plant, Simulator
from hybridpg_mj.plants.model_error import ModelError
from hybridpg_mj.plants.mujoco_plant import MujocoPlant, load_model, model_path
from hybridpg_mj.plants.tasks import DEFAULT_TASK, TASKS, TaskCard, task, user_card


def make_plant(name: str = DEFAULT_TASK, **kwargs) -> Plant:
    """Build a registered plant by name; unknown names raise :class:`InputError`.

    Keyword arguments go to :meth:`TaskCard.build` (``path``, ``dt``, ``integrator``,
    ``model_error``, ``keyframe``)."""
    return task(name).build(**kwargs)


def make_model_plant(path: str | Path, **kwargs) -> Plant:
    """A plant of a user's MJCF file (every hinge and slide joint, every actuator)."""
    return user_card(path).build(**kwargs)


PLANTS: dict[str, Callable[..., Plant]] = {
    name: functools.partial(make_plant, name) for name in TASKS}
DEFAULT_PLANT = DEFAULT_TASK


__all__ = [
    "PLANTS",
    "DEFAULT_PLANT",
    "TASKS",
    "CartPoleAnalytic",
    "CartPoleParams",
    "ModelError",
    "MujocoPlant",
    "Plant",
    "Simulator",
    "SyntheticPlant",
    "TaskCard",
    "load_model",
    "make_model_plant",
    "make_plant",
    "model_path",
    "paper_synthetic_f",
    "task",
    "user_card",
]
