"""The built-in methods: the paper's zeroth-order policy search (Algorithm 1,
:func:`hybridpg_mj.search.policy_search`) with the settings of a search preset.

Its number of iterations comes from the budget: ``M = budget // (rollouts per iteration ·
T)``, with ``T`` the task's search horizon.  A task card's settings for the preset (a step
size the plant needs) apply under the user's.  The search is vectorised over runs
(``batched``), and judges every iterate itself, so its numbers are exactly those of
``hybridpg pendulum`` for the same seeds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.methods.protocol import MethodSpec
from hybridpg_mj.search import Problem, SearchConfig, SearchResult, policy_search
from hybridpg_mj.search.presets import PRESETS


def iterations(settings: SearchConfig, budget: int) -> int:
    """Iterations ``M`` that fit in ``budget`` samples."""
    return budget // (settings.rollouts_per_iteration * settings.T)


def batched(problem: Problem, K0: np.ndarray, budget: int, settings: SearchConfig,
            rngs: Sequence[np.random.Generator], callback: Callable | None = None
            ) -> SearchResult:
    """Algorithm 1 from ``K0: (runs, p, n)`` for as many iterations as ``budget`` holds."""
    M = iterations(settings, budget)
    if M < 1:
        raise InputError(f"a budget of {budget} samples is less than one iteration "
                         f"({settings.rollouts_per_iteration} rollouts of T = {settings.T})")
    return policy_search(problem, K0, dataclasses.replace(settings, M=M), rngs, callback)


def _rows(settings: SearchConfig, d: int) -> int:
    """A run's rollouts per iteration and its verdict slots (the default depth at most)."""
    return settings.rollouts_per_iteration + 16


def _spec(name: str, preset: str, help: str) -> MethodSpec:
    return MethodSpec(name=name, help=help, solve=None, settings_type=SearchConfig,
                      presets={"default": PRESETS[preset]}, batched=batched,
                      card_preset=preset, rows=_rows)


ZO = _spec("zo", "default", "zeroth-order policy search, the default preset (two-point, "
           "orthogonal frame, heavy ball, trust region)")
ZO_PLAIN = _spec("zo-plain", "plain", "zeroth-order policy search, Algorithm 1's plain fixed "
                 "step")
ZO_NATURAL = _spec("zo-natural", "natural", "zeroth-order policy search with the linear "
                   "model's control variate and Gauss-Newton step (model-informed)")
