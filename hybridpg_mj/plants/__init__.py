"""Plants: the registry of named plants and the classes behind them.

``make_plant("cartpole")`` (the default, MuJoCo) and ``make_plant("cartpole-analytic")``
(the paper's equations, forward Euler) are the two cart-poles; ``SyntheticPlant`` takes a
user-supplied ``(A, B, f)``.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants.analytic import (
    CartPoleAnalytic,
    CartPoleParams,
    SyntheticPlant,
    paper_synthetic_f,
)
from hybridpg_mj.plants.base import Plant, Simulator
from hybridpg_mj.plants.mujoco_plant import MujocoPlant, load_model, model_path


def _mujoco_cartpole(path: str | None = None, dt: float | None = None) -> MujocoPlant:
    return MujocoPlant(
        path or model_path("cartpole.xml"),
        joints=("slider", "hinge"),
        actuators=("force",),
        dt=dt,
        name="cartpole",
    )


PLANTS: dict[str, Callable[..., Plant]] = {
    "cartpole": _mujoco_cartpole,
    "cartpole-analytic": functools.partial(CartPoleAnalytic, CartPoleParams()),
}
DEFAULT_PLANT = "cartpole"


def make_plant(name: str = DEFAULT_PLANT, **kwargs) -> Plant:
    """Build a registered plant by name; unknown names raise :class:`InputError`."""
    if name not in PLANTS:
        raise InputError(f"unknown plant {name!r}; choose one of {', '.join(PLANTS)}")
    return PLANTS[name](**kwargs)


__all__ = [
    "PLANTS",
    "DEFAULT_PLANT",
    "CartPoleAnalytic",
    "CartPoleParams",
    "MujocoPlant",
    "Plant",
    "Simulator",
    "SyntheticPlant",
    "load_model",
    "make_plant",
    "model_path",
    "paper_synthetic_f",
]
