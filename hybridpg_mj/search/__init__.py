"""Zeroth-order policy search over linear gains (the paper's Algorithms 1 and 2)."""

from hybridpg_mj.search.estimators import ESTIMATORS
from hybridpg_mj.search.policy_search import (
    Iteration,
    SearchConfig,
    SearchResult,
    policy_search,
)
from hybridpg_mj.search.problem import Problem
from hybridpg_mj.search.steps import STEP_RULES

__all__ = [
    "ESTIMATORS",
    "STEP_RULES",
    "Iteration",
    "Problem",
    "SearchConfig",
    "SearchResult",
    "policy_search",
]
