"""One shape for every search method: a pure function of an oracle, a start gain, its
settings, a generator and a callback.

A method never sees the plant.  It sees an :class:`Oracle`: the sampled cost
``Ĉ(K) = Σ_{t=0}^{T} (x_tᵀ Q x_t + u_tᵀ R u_t)`` of gains ``u = -K x`` over the task's
search horizon ``T``, from initial states drawn from the task's distribution with the run's
own generator, ``+inf`` for a rollout that diverged.  Every rollout costs ``T`` samples
(state transitions) against the run's budget; a request that would exceed the budget raises
:class:`BudgetExhausted`, which ends the run (the method may let it propagate).  Methods
that learn from transitions rather than costs (sb3-contrib's ARS) step a Gymnasium
environment of the task whose transitions the same oracle counts (:meth:`Oracle.env`).

A method reports its current recommendation through ``callback(K)`` whenever it has one (a
generation, an iteration); the benchmark stamps each report with the samples spent so far
and judges the reported gains afterwards with the verdict, uncounted, the same way for every
method (:mod:`hybridpg_mj.experiments.benchmark`).  It returns its final recommendation.

    def my_method(oracle: Oracle, K0: np.ndarray, settings: MySettings,
                  rng: np.random.Generator, callback: Callable[[np.ndarray], None]
                  ) -> np.ndarray: ...

A :class:`MethodSpec` names the function, its frozen settings dataclass (every field with a
default and a docstring: ``hybridpg methods`` lists them) and its presets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class BudgetExhausted(Exception):
    """A method asked for more samples than its run's budget holds (the run ends there)."""


class MethodError(Exception):
    """A method broke the protocol (a wrong shape, a non-finite gain): its run fails with
    this message recorded; the other runs go on."""


def checked(K: Any, p: int, n: int) -> np.ndarray:
    """A reported gain as ``(p, n)`` floats, or :class:`MethodError`."""
    K = np.asarray(K, dtype=float)
    if K.shape != (p, n):
        raise MethodError(f"reported a gain of shape {K.shape}, not ({p}, {n})")
    if not np.all(np.isfinite(K)):
        raise MethodError("reported a gain that is not finite")
    return K.copy()


MAX_REFUSALS = 100
"""Requests beyond the budget after which a run fails (a method that ignores the end of
its budget would otherwise ask forever)."""
MAX_BATCH = 100_000
"""The most gains a method may ask the cost of in one call."""

Evaluate = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``evaluate(K: (b, p, n), x0: (b, n)) -> (b,)`` sampled costs over the horizon."""


class Oracle:
    """The sampled cost of gains for one run, counted against its sample budget.

    Attributes:
      p, n: inputs and states; gains are ``(p, n)``.
      T: transitions per rollout.
      budget: samples (transitions) the run may receive.
      used: samples received so far.
    """

    def __init__(self, evaluate: Evaluate, sample_x0: Callable[[int], np.ndarray], p: int,
                 n: int, T: int, budget: int, env_factory: Callable[[Oracle], Any] | None = None):
        self._evaluate, self._sample_x0 = evaluate, sample_x0
        self.p, self.n, self.T, self.budget = p, n, T, int(budget)
        self.used = 0
        self._refused = 0
        self._env_factory = env_factory

    @property
    def remaining(self) -> int:
        return self.budget - self.used

    def charge(self, samples: int) -> None:
        """Count ``samples`` transitions; :class:`BudgetExhausted` if they do not fit."""
        if self.used + samples > self.budget:
            self._refused += 1
            if self._refused > MAX_REFUSALS:  # it caught BudgetExhausted and asked again
                raise MethodError(f"asked for samples {self._refused} times beyond its budget "
                                  f"of {self.budget}")
            raise BudgetExhausted(f"{samples} more samples exceed the budget of {self.budget} "
                                  f"({self.used} used)")
        self.used += samples

    def cost(self, K: np.ndarray) -> np.ndarray:
        """``Ĉ`` of gains ``K: (b, p, n)`` -> ``(b,)`` (or ``(p, n)`` -> a float): one rollout
        each from a fresh draw of ``x0``, ``b · T`` samples, ``inf`` where one diverged."""
        K = np.asarray(K, dtype=float)
        single = K.ndim == 2
        K = K[None] if single else K
        if K.ndim != 3 or K.shape[1:] != (self.p, self.n):
            raise MethodError(f"asked for the cost of gains of shape {K.shape}; gains are "
                              f"(b, {self.p}, {self.n})")
        if not np.all(np.isfinite(K)):
            raise MethodError("asked for the cost of a gain that is not finite")
        if len(K) > MAX_BATCH:
            raise MethodError(f"asked for the cost of {len(K):,} gains at once (at most "
                              f"{MAX_BATCH:,})")
        self.charge(len(K) * self.T)
        c = np.asarray(self._evaluate(K, self._sample_x0(len(K))), dtype=float)
        return float(c[0]) if single else c

    def env(self):
        """A Gymnasium environment of this task whose every transition this oracle counts
        (for methods that learn from transitions)."""
        if self._env_factory is None:
            raise MethodError("this oracle has no environment")
        return self._env_factory(self)


Callback = Callable[[np.ndarray], None]
Solve = Callable[[Oracle, np.ndarray, Any, np.random.Generator, Callback], np.ndarray]


@dataclass(frozen=True)
class MethodSpec:
    """A registered method: its function, settings and where it comes from."""

    name: str
    help: str
    solve: Solve | None
    """The method on one run (None for a method that only runs ``batched``)."""
    settings_type: type
    """Frozen dataclass of the method's settings (defaults: its ``"default"`` preset)."""
    presets: Mapping[str, Callable[[], Any]] = field(default_factory=dict)
    """Named settings; ``"default"`` is ``settings_type()`` unless given."""
    batched: Callable | None = None
    """Optional: ``batched(problem, K0 (runs, p, n), budget, settings, rngs, callback) ->
    SearchResult``, a vectorised implementation over runs (the built-in policy search)."""
    requires: str | None = None
    """The extra to install when the method's library is absent (``pip install
    'hybridpg_mj[NAME]'``), or None."""
    available: Callable[[], bool] = lambda: True
    """Whether the method's library is installed."""
    uses_env: bool = False
    """The method steps :meth:`Oracle.env` (its runs go one after another, unbatched)."""
    card_preset: str | None = None
    """The search preset whose task-card settings apply under the user's (built-ins)."""
    rows: Callable[[Any, int], int] = lambda settings, d: 1
    """``rows(settings, d)``: the rollouts one run asks for at once with these settings, for
    gains of ``d`` entries (its batch: a population, a set of candidates); the benchmark's
    memory estimate refuses absurd ones before any work."""

    def settings(self, preset: str = "default", overrides: Mapping | None = None) -> Any:
        """The settings of ``preset`` with ``overrides`` (a nested dict) applied, validated."""
        from hybridpg_mj.config import from_dict
        from hybridpg_mj.errors import InputError

        presets = {"default": self.settings_type, **self.presets}
        if preset not in presets:
            raise InputError(f"method {self.name} has no preset {preset!r} (presets: "
                             f"{', '.join(presets)})")
        s = presets[preset]()
        if overrides:
            s = from_dict(self.settings_type, overrides, base=s)
        check = getattr(s, "validate", None)
        if check is not None:
            try:
                check()
            except ValueError as err:
                raise InputError(f"method {self.name}: {err}") from None
        return s


def positive(name: str, value: float) -> None:
    """``ValueError`` unless ``value`` is finite and > 0 (settings' ``validate``)."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")


def installed(module: str) -> bool:
    """Whether ``module`` can be imported (a method's optional library)."""
    from importlib.util import find_spec

    return find_spec(module) is not None
