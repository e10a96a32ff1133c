"""Model errors: the *nominal* model a linear model is taken from, when it differs from
the true plant (``--linear-model nominal``, ``--set model_error.pole_mass=1.3``).

Each field is a factor on one group of physical parameters of the model only (the plant
that is simulated is never changed):

* ``pole_mass``: mass and rotational inertia of every body moved by a hinge (the poles);
* ``pole_length``: centre-of-mass offset and child-body position of every pole body
  scaled by the factor, its inertia by the factor squared (a uniform rod);
* ``cart_mass``: mass and inertia of every body moved by a slide joint (the cart);
* ``friction``: viscous damping of every joint.

For the paper's analytic cart-pole the same factors act on ``m`` (and ``I``), ``l`` (and
``I``), ``M`` and ``b``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hybridpg_mj.errors import InputError

FACTORS = ("pole_mass", "pole_length", "cart_mass", "friction")


@dataclass(frozen=True)
class ModelError:
    """Factors (1 = exact) on the nominal model's parameters."""

    pole_mass: float = 1.0
    """Factor on the poles' masses and inertias."""
    pole_length: float = 1.0
    """Factor on the poles' lengths (inertia by its square)."""
    cart_mass: float = 1.0
    """Factor on the cart's mass and inertia."""
    friction: float = 1.0
    """Factor on every joint's viscous damping."""

    def validate(self) -> None:
        for name in FACTORS:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"model_error.{name} must be finite and > 0, got {v}")

    @property
    def exact(self) -> bool:
        return all(getattr(self, f) == 1.0 for f in FACTORS)


def edit_mjcf(error: ModelError):
    """``edit(model)``: apply ``error`` to a compiled MjModel in place (see the module)."""

    def edit(m: mujoco.MjModel) -> None:
        hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
        kinds: dict[int, set[int]] = {}
        for j in range(m.njnt):
            kinds.setdefault(int(m.jnt_bodyid[j]), set()).add(int(m.jnt_type[j]))
        poles = [b for b, k in kinds.items() if hinge in k]
        carts = [b for b, k in kinds.items() if slide in k and hinge not in k]
        for b in poles:
            m.body_mass[b] *= error.pole_mass
            m.body_inertia[b] *= error.pole_mass * error.pole_length**2
            m.body_ipos[b] *= error.pole_length
        for b in range(m.nbody):
            if int(m.body_parentid[b]) in poles:  # attached to a pole: moves with its length
                m.body_pos[b] *= error.pole_length
        for b in carts:
            m.body_mass[b] *= error.cart_mass
            m.body_inertia[b] *= error.cart_mass
        m.dof_damping[:] *= error.friction
        mujoco.mj_setConst(m, mujoco.MjData(m))

    return edit


def edit_params(params, error: ModelError):
    """The analytic cart-pole's ``CartPoleParams`` under ``error``."""
    return dataclasses.replace(
        params, m=params.m * error.pole_mass, l=params.l * error.pole_length,
        I=params.I * error.pole_mass * error.pole_length**2, M=params.M * error.cart_mass,
        b=params.b * error.friction)


def relative(error: ModelError) -> np.ndarray:
    """The factors as an array, in :data:`FACTORS` order."""
    return np.array([getattr(error, f) for f in FACTORS])
