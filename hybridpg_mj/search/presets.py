"""The search presets: named :class:`SearchConfig` settings (README, "Presets").

Every experiment on a plant and the built-in methods of the benchmark take their search
settings from here; a task card may adapt a preset to its plant
(:func:`hybridpg_mj.plants.tasks.card_overrides`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from hybridpg_mj.search.policy_search import SearchConfig


def paper_search() -> SearchConfig:
    """The paper's settings: one-point estimator, η = 0.01, r = 0.001, T = 2000, J = 3, M = 500."""
    return SearchConfig(estimator="one_point", step="fixed", eta=0.01, r=0.001, J=3, T=2000,
                        M=500)


def default_search() -> SearchConfig:
    """Our measured choice (README, "Presets"): two-point estimator on a random orthogonal
    frame (J = d = 4), heavy-ball momentum, a 0.1 trust region on each step, T = 600."""
    return SearchConfig(estimator="two_point", step="momentum", eta=1e-3, beta=0.9, r=0.01,
                        J=4, orthogonal=True, T=600, M=120, max_step=0.1)


def plain_search() -> SearchConfig:
    """Algorithm 1's plain fixed step with the default's estimator: the baseline step rule."""
    return SearchConfig(estimator="two_point", step="fixed", eta=2e-3, r=0.01, J=4,
                        orthogonal=True, T=600, M=300, max_step=0.05)


def budget_search() -> SearchConfig:
    """The default's search at the paper's horizon T = 2000 and budget (M = 187 iterations
    of 8 rollouts: 2.99 M samples per run, the paper's 500 x 3 x 2000 = 3 M)."""
    return dataclasses.replace(default_search(), T=2000, M=187)


def natural_search() -> SearchConfig:
    """Model-informed (issue 12): the default's two-point frame (J = d = 4, T = 600) with the
    linear model as control variate and the model's Gauss–Newton step (size 1/2)."""
    return SearchConfig(estimator="model_cv", step="natural", eta=1e-3, r=0.01, J=4,
                        orthogonal=True, T=600, M=30)


def natural_finite_search() -> SearchConfig:
    """``natural`` with the Gauss–Newton metric summed over the rollout horizon (t ≤ T)."""
    return dataclasses.replace(natural_search(), gn_finite=True)


PRESETS: dict[str, Callable[[], SearchConfig]] = {
    "paper": paper_search, "default": default_search, "plain": plain_search,
    "budget": budget_search, "natural": natural_search,
    "natural-finite": natural_finite_search}
