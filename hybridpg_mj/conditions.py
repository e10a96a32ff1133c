"""Conditions of a task, a setting orthogonal to its card: where the initial states come
from, which model the model-informed methods get, and what noise the sampled rollouts see.

The paper's theory assumes an initial distribution ``D`` with ``E[x0 x0ᵀ] ⪰ σ I`` and
Algorithm 1 draws ``x0 ~ D`` for every rollout; the paper's experiment (and ``paper``
here) uses one state, the exact model and noise-free rollouts.  A condition has three axes:

* ``initial``: ``dirac`` (the card's ``x0``), ``box`` (uniform, ``x0 ± spread`` per state)
  or ``gaussian`` (``N(x0, spread²)`` per state), around the card's ``x0`` or the
  equilibrium.  The task's **evaluation set** is ``states`` states drawn once from ``D``
  with a constant generator (the same for every method and seed, stored in the results):
  ``C(K)`` is the mean cost over it, the verdict judges every state and takes the worst
  class, ``K*`` is the optimum of that mean.  The methods' rollouts draw a fresh ``x0 ~ D``
  each;
* ``model``: ``exact`` (the true plant's finite-difference linearisation), ``identified``
  (least squares on ``samples`` transitions with measurement noise) or ``wrong`` (the
  linearisation of the MJCF with physical parameters scaled, ``errors``).  ``K_lin`` is the
  LQR gain of that model and every model-informed method gets that model; the verdict always
  uses the true plant's;
* ``noise``: ``sensor`` (the controller sees ``x + v``, ``v ~ N(0, sensor²)`` per state) and
  ``process`` (a random generalised force ``N(0, process²)`` on every degree of freedom at
  every step, N or N·m).  Only the methods' rollouts are noisy: ``C(K)``, ``K*`` and the
  verdict are not, so noise changes only what a method can learn from its samples.

Conditions are named and compose with ``+``: ``paper`` (all defaults), ``spread`` (a box
around ``x0`` with the card's spread), ``origin`` (a box around the equilibrium),
``gaussian``, ``wrong`` (the card's wrong model), ``identified``, ``noisy`` (the card's
noise); ``spread+wrong`` is a box and a wrong model.  A config takes the name
(``--set condition=spread+noisy``) or the table; a later ``--set
condition.noise.sensor=0.02`` changes one field of it.

Common random numbers: the ``k``-th rollout of run ``j`` of one seed and start sees the
same ``x0`` and noise draws whatever the method (its own stream,
:func:`rollout_stream`), so two methods' results on it are paired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hybridpg_mj.config import identifier
from hybridpg_mj.errors import InputError
from hybridpg_mj.plants.model_error import ModelError

INITIAL_KINDS = ("dirac", "box", "gaussian")
CENTERS = ("x0", "equilibrium")
MODEL_KINDS = ("exact", "identified", "wrong")


@dataclass(frozen=True)
class InitialConfig:
    """Where the initial states come from."""

    kind: str = "dirac"
    """"dirac" (the card's x0 alone), "box" (uniform in center ± spread) or "gaussian"
    (normal around the center, spread the standard deviation per state)."""
    center: str = "x0"
    """"x0" (the card's initial state) or "equilibrium" (the origin)."""
    spread: tuple[float, ...] | None = None
    """Per state: the box's half-width or the Gaussian's standard deviation (m, rad, m/s,
    rad/s); null: the card's default spread."""
    states: int = 8
    """Size of the evaluation set drawn from D (1 for a Dirac: its state)."""

    def validate(self) -> None:
        if self.kind not in INITIAL_KINDS:
            raise InputError(f"condition.initial.kind must be one of "
                             f"{', '.join(INITIAL_KINDS)}, got {self.kind!r}")
        if self.center not in CENTERS:
            raise InputError(f"condition.initial.center must be one of {', '.join(CENTERS)}, "
                             f"got {self.center!r}")
        if self.spread is not None and not all(math.isfinite(s) and s >= 0
                                               for s in self.spread):
            raise InputError(f"condition.initial.spread must be finite and >= 0, got "
                             f"{list(self.spread)}")
        if not 1 <= self.states <= 4096:
            raise InputError(f"condition.initial.states must be in [1, 4096], got "
                             f"{self.states}")


@dataclass(frozen=True)
class ModelConfig:
    """The model ``K_lin`` and the model-informed methods come from."""

    kind: str = "exact"
    """"exact" (the true plant's linearisation), "identified" (least squares) or "wrong"
    (the MJCF with its physical parameters scaled by ``errors``)."""
    errors: ModelError | None = None
    """The wrong model's factors; null: the card's default wrong model."""
    samples: int = 200
    """Identified: one-step transitions near the equilibrium."""
    scale: float = 1e-3
    """Identified: standard deviation of the excitation (states and inputs)."""
    noise: float = 1e-5
    """Identified: standard deviation of the noise on each measured next state."""

    def validate(self) -> None:
        if self.kind not in MODEL_KINDS:
            raise InputError(f"condition.model.kind must be one of {', '.join(MODEL_KINDS)}, "
                             f"got {self.kind!r}")
        if self.errors is not None:
            try:
                self.errors.validate()
            except InputError as err:
                raise InputError(str(err).replace("model_error.", "condition.model.errors."))\
                    from None
        if not 1 <= self.samples <= 10_000_000:
            raise InputError(f"condition.model.samples must be in [1, 1e7], got {self.samples}")
        for name in ("scale", "noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name == "scale" and v == 0):
                raise InputError(f"condition.model.{name} must be finite and "
                                 f"{'> 0' if name == 'scale' else '>= 0'}, got {v}")


@dataclass(frozen=True)
class NoiseConfig:
    """Noise of the methods' rollouts (never of C(K), K* or the verdict)."""

    sensor: float = 0.0
    """Standard deviation of the noise on each state the controller sees."""
    process: float = 0.0
    """Standard deviation of a random generalised force on every degree of freedom at
    every step (N or N·m; MuJoCo plants)."""

    def validate(self) -> None:
        for name in ("sensor", "process"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 1e3):
                raise InputError(f"condition.noise.{name} must be finite and in [0, 1000], "
                                 f"got {v}")

    @property
    def any(self) -> bool:
        return self.sensor > 0 or self.process > 0

    def scaled(self, scale: float) -> NoiseConfig:
        """The noise on a task card whose ``noise_scale`` is ``scale``."""
        return NoiseConfig(sensor=self.sensor * scale, process=self.process * scale)


@dataclass(frozen=True)
class ConditionConfig:
    """A task's condition (module docstring); ``name`` is what the results call it."""

    name: str = "paper"
    """The condition's name in the results (the preset it came from, or your own)."""
    initial: InitialConfig = field(default_factory=InitialConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)

    @staticmethod
    def from_name(name: str) -> dict:
        """The whole table of a named condition (``spread+noisy``; :func:`named`): a name
        replaces every field, so a later setting of one field changes only that one."""
        from hybridpg_mj.config import from_dict, to_dict

        return to_dict(from_dict(ConditionConfig, named(name)))

    def validate(self) -> None:
        identifier(self.name, "condition.name")
        self.initial.validate()
        self.model.validate()
        self.noise.validate()
        if self.name == "paper" and not self.is_paper:
            raise InputError("condition.name is 'paper', but the condition is not the paper's "
                             "(one state, the exact model, no noise): name it "
                             "(condition.name=...) or start from a named one "
                             "(condition=spread+noisy)")

    @property
    def is_paper(self) -> bool:
        """The paper's setting: one state, the exact model, no noise."""
        return (self.initial.kind == "dirac" and self.initial.center == "x0"
                and self.model.kind == "exact" and not self.noise.any)


def _presets() -> dict[str, dict]:
    return {
        "paper": {},
        "spread": {"initial": {"kind": "box", "center": "x0"}},
        "origin": {"initial": {"kind": "box", "center": "equilibrium"}},
        "gaussian": {"initial": {"kind": "gaussian", "center": "x0"}},
        "wrong": {"model": {"kind": "wrong"}},
        "identified": {"model": {"kind": "identified"}},
        "noisy": {"noise": {"sensor": DEFAULT_SENSOR, "process": DEFAULT_PROCESS}},
    }


DEFAULT_SENSOR = 0.01
"""The ``noisy`` condition's sensor noise (m, rad, m/s, rad/s)."""
DEFAULT_PROCESS = 0.05
"""The ``noisy`` condition's process noise (N or N·m per step)."""


def condition_names() -> list[str]:
    """The named conditions (each composes with the others by ``+``)."""
    return list(_presets())


def named(name: str) -> dict:
    """The table of the condition ``name`` (``a+b``: ``b``'s axes over ``a``'s); an
    :class:`InputError` for an unknown part."""
    if not isinstance(name, str) or len(name) > 200:
        raise InputError(f"condition must be a name or a table, got {name!r}"[:120])
    presets = _presets()
    out: dict = {"name": name.replace("+", "-")}
    for part in name.split("+"):
        if part not in presets:
            raise InputError(f"unknown condition {part!r}; choose from "
                             f"{', '.join(presets)} (joined by +, e.g. spread+noisy)")
        for axis, table in presets[part].items():
            out[axis] = {**out.get(axis, {}), **table}
    return out


# ----------------------------------------------------------------------------- instances


@dataclass(frozen=True)
class Initial:
    """A resolved initial distribution: center ``(n,)``, spread ``(n,)`` and kind."""

    kind: str
    center: np.ndarray
    spread: np.ndarray

    def draw(self, rng: np.random.Generator, k: int) -> np.ndarray:
        """``(k, n)`` states from D (the center itself for a Dirac: no draw)."""
        if self.kind == "dirac":
            return np.repeat(self.center[None], k, axis=0)
        n = len(self.center)
        if self.kind == "box":
            return self.center + self.spread * rng.uniform(-1.0, 1.0, (k, n))
        return self.center + self.spread * rng.standard_normal((k, n))


def initial_of(cond: ConditionConfig, x0: np.ndarray, card_spread: np.ndarray) -> Initial:
    """The condition's distribution for a task whose ``x0`` and default spread these are."""
    ini = cond.initial
    x0 = np.asarray(x0, float)
    if ini.kind == "dirac":
        return Initial("dirac", x0 if ini.center == "x0" else np.zeros_like(x0),
                       np.zeros_like(x0))
    spread = np.asarray(ini.spread if ini.spread is not None else card_spread, float)
    if spread.shape != x0.shape:
        raise InputError(f"condition.initial.spread has {spread.size} entries; the plant has "
                         f"n = {x0.size} states")
    center = x0 if ini.center == "x0" else np.zeros_like(x0)
    return Initial(ini.kind, center, spread)


EVALUATION_SET_KEY = 6
"""``SeedSequence(0, spawn_key=(6,))``: the evaluation sets' generator (a constant of the
benchmark, like the verdict's directions)."""


def evaluation_set(initial: Initial, states: int) -> np.ndarray:
    """``(m, n)`` the task's fixed evaluation states: its state for a Dirac, else ``states``
    drawn from D by a constant generator (the same for every method, seed and run)."""
    if initial.kind == "dirac":
        return initial.center[None].copy()
    rng = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(EVALUATION_SET_KEY,)))
    return initial.draw(rng, states)


def rollout_stream(seed: int, start: str, run: int) -> np.random.Generator:
    """The generator of the ``x0`` and noise draws of run ``run`` of ``seed`` and ``start``:
    the same for every method (common random numbers), apart from the method's own."""
    return np.random.default_rng(np.random.SeedSequence(
        seed, spawn_key=(7, ("k_lin", "box").index(start), run)))
