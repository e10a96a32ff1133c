"""Baselines from well-kept libraries, on the same oracle and budget as the policy search.

* ``cma-es``: CMA-ES (``cma``, ask/tell), the incumbent is the best gain evaluated;
* ``nelder-mead``, ``powell``: scipy's derivative-free ``minimize``;
* ``random-search``: plain (1+λ) random search with a fixed step.

Every method sees ``Ĉ(K)`` over the task's horizon; a diverged rollout (``inf``) is given
the cost :data:`FAILED_COST`, so that every method ranks it last without arithmetic on
infinities.  Each reports its incumbent, the gain with the lowest sampled cost so far.
With ``repeats = r > 1`` an evaluation is the mean of ``r`` rollouts, each from its own
draw of ``x0`` and noise (under a distribution one rollout ranks the luck of its ``x0``);
the default 1 is the library's own use, one rollout per evaluation.
Step sizes are relative to the start gain's root-mean-square entry, so one setting serves
plants whose gains differ in scale.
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

FAILED_COST = 1e30
"""The cost a method sees for a rollout that diverged."""


class Incumbent:
    """The best gain evaluated so far and its sampled cost (what every baseline reports,
    at every evaluation that improves it: the benchmark resolves each sample)."""

    def __init__(self, oracle: Oracle, K0: np.ndarray, callback: Callable[[np.ndarray], None],
                 repeats: int = 1):
        self.oracle, self.callback, self.repeats = oracle, callback, repeats
        self.K = np.array(K0, dtype=float)
        self.cost = np.inf

    def costs(self, K: np.ndarray) -> np.ndarray:
        """Finite sampled costs ``(b,)`` of ``K: (b, p, n)`` (each the mean of ``repeats``
        rollouts); keeps and reports the best."""
        if self.repeats == 1:
            c = np.asarray(self.oracle.cost(K), dtype=float)
            c = np.where(np.isfinite(c), c, FAILED_COST)
        else:
            c = np.asarray(self.oracle.cost(np.repeat(K, self.repeats, axis=0)), dtype=float)
            c = np.where(np.isfinite(c), c, FAILED_COST).reshape(len(K), self.repeats)
            c = c.mean(axis=1)
        best = int(np.argmin(c))
        if c[best] < self.cost:
            self.K, self.cost = np.array(K[best]), float(c[best])
            self.callback(self.K)
        return c

    def flat(self, k: np.ndarray) -> float:
        """The cost of one flat gain ``(p·n,)`` (for scipy)."""
        return float(self.costs(np.asarray(k, float).reshape(1, self.oracle.p, self.oracle.n))[0])


def check_repeats(repeats: int) -> None:
    if not 1 <= repeats <= 10_000:
        raise ValueError(f"repeats must be in [1, 10000], got {repeats}")


def scale(K0: np.ndarray) -> float:
    """Root-mean-square entry of ``K0`` (1 for a zero gain)."""
    s = float(np.sqrt(np.mean(np.square(K0))))
    return s if s > 0 else 1.0


@dataclass(frozen=True)
class CMASettings:
    """CMA-ES (Hansen's ``cma``)."""

    sigma: float = 0.1
    """Initial step size: a fraction of each entry of the start gain (``CMA_stds = |K0|``;
    a zero entry gets the rms entry), or of the rms entry when ``scales="isotropic"``."""
    scales: str = "per-coordinate"
    """``"per-coordinate"`` (each entry's own scale) or ``"isotropic"`` (one scale)."""
    popsize: int = 0
    """Candidates per generation (0: cma's default 4 + 3 ln d)."""
    repeats: int = 1
    """Rollouts per evaluation, averaged (each its own x0 and noise draw; 1: one rollout, as
    the library is used)."""

    def validate(self) -> None:
        positive("sigma", self.sigma)
        check_repeats(self.repeats)
        if self.scales not in ("per-coordinate", "isotropic"):
            raise ValueError(f"scales must be 'per-coordinate' or 'isotropic', got "
                             f"{self.scales!r}")
        if self.popsize < 0 or self.popsize == 1:
            raise ValueError(f"popsize must be 0 (default) or >= 2, got {self.popsize}")


def cma_es(oracle: Oracle, K0: np.ndarray, s: CMASettings, rng: np.random.Generator,
           callback: Callable[[np.ndarray], None]) -> np.ndarray:
    import cma

    inc = Incumbent(oracle, K0, callback, s.repeats)
    opts = {"randn": lambda *shape: rng.standard_normal(shape), "seed": float("nan"),
            "verbose": -9, "verb_log": 0, "verb_disp": 0, "maxfevals": np.inf,
            "tolfun": 0.0, "tolfunhist": 0.0, "tolx": 1e-14}
    if s.popsize:
        opts["popsize"] = s.popsize
    k0 = np.ravel(K0).astype(float)
    if s.scales == "per-coordinate":
        opts["CMA_stds"] = np.where(k0 != 0, np.abs(k0), scale(K0))
        es = cma.CMAEvolutionStrategy(k0, s.sigma, opts)
    else:
        es = cma.CMAEvolutionStrategy(k0, s.sigma * scale(K0), opts)
    try:
        while not es.stop():
            X = np.array(es.ask())
            es.tell(list(X), list(inc.costs(X.reshape(-1, oracle.p, oracle.n))))
    except BudgetExhausted:
        pass
    return inc.K


@dataclass(frozen=True)
class SimplexSettings:
    """scipy's Nelder–Mead (``nelder-mead``: scipy's defaults; ``nelder-mead-adaptive``:
    Gao and Han's coefficients)."""

    step: float | None = None
    """Initial simplex: each entry moved by this fraction of itself, the rms entry times it
    for a zero entry (null: scipy's own simplex, 5 % of each entry, 0.00025 for a zero)."""
    adaptive: bool = False
    """Gao and Han's dimension-adapted coefficients (scipy's ``adaptive``)."""
    repeats: int = 1
    """Rollouts per evaluation, averaged (each its own x0 and noise draw; 1: one rollout, as
    the library is used)."""

    def validate(self) -> None:
        check_repeats(self.repeats)
        if self.step is not None:
            positive("step", self.step)


def nelder_mead(oracle: Oracle, K0: np.ndarray, s: SimplexSettings, rng: np.random.Generator,
                callback: Callable[[np.ndarray], None]) -> np.ndarray:
    from scipy.optimize import minimize

    inc = Incumbent(oracle, K0, callback, s.repeats)
    k0 = np.ravel(K0).astype(float)
    options = {"adaptive": s.adaptive, "maxfev": 10**12, "maxiter": 10**12, "xatol": 1e-12,
               "fatol": 0.0}
    if s.step is not None:
        options["initial_simplex"] = np.vstack(
            [k0] + [k0 + np.eye(k0.size)[i] * (s.step * k0[i] if k0[i] else s.step * scale(K0))
                    for i in range(k0.size)])
    try:
        minimize(inc.flat, k0, method="Nelder-Mead", options=options)
    except BudgetExhausted:
        pass
    return inc.K


@dataclass(frozen=True)
class PowellSettings:
    """scipy's Powell (coordinate line searches by Brent's method)."""

    xtol: float = 1e-6
    """Line-search tolerance on the gain entries, relative to the start's rms entry."""
    repeats: int = 1
    """Rollouts per evaluation, averaged (each its own x0 and noise draw; 1: one rollout, as
    the library is used)."""

    def validate(self) -> None:
        positive("xtol", self.xtol)
        check_repeats(self.repeats)


def powell(oracle: Oracle, K0: np.ndarray, s: PowellSettings, rng: np.random.Generator,
           callback: Callable[[np.ndarray], None]) -> np.ndarray:
    from scipy.optimize import minimize

    inc = Incumbent(oracle, K0, callback, s.repeats)
    try:
        minimize(inc.flat, np.ravel(K0).astype(float), method="Powell",
                 options={"maxfev": 10**12, "maxiter": 10**12, "ftol": 0.0,
                          "xtol": s.xtol * scale(K0)})
    except BudgetExhausted:
        pass
    return inc.K


@dataclass(frozen=True)
class RandomSearchSettings:
    """(1+λ) random search: λ Gaussian perturbations of the incumbent, keep the best."""

    sigma: float = 0.02
    """Standard deviation of each entry's perturbation, relative to the start's rms entry."""
    candidates: int = 8
    """λ, perturbations per iteration (one batch)."""
    repeats: int = 1
    """Rollouts per evaluation, averaged (each its own x0 and noise draw; 1: one rollout, as
    the library is used)."""

    def validate(self) -> None:
        positive("sigma", self.sigma)
        check_repeats(self.repeats)
        if self.candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {self.candidates}")


def random_search(oracle: Oracle, K0: np.ndarray, s: RandomSearchSettings,
                  rng: np.random.Generator, callback: Callable[[np.ndarray], None]
                  ) -> np.ndarray:
    inc = Incumbent(oracle, K0, callback, s.repeats)
    step = s.sigma * scale(K0)
    try:
        inc.costs(np.asarray(K0, float)[None])
        while True:
            cand = inc.K[None] + step * rng.standard_normal((s.candidates, *inc.K.shape))
            inc.costs(cand)
    except BudgetExhausted:
        pass
    return inc.K


def cma_popsize(s: CMASettings, d: int) -> int:
    """Candidates per generation: ``popsize``, or cma's default ``4 + ⌊3 ln d⌋``."""
    import math

    return s.popsize or 4 + int(3 * math.log(d))


CMA_ES = MethodSpec("cma-es", "CMA-ES (the cma package), ask/tell", cma_es, CMASettings,
                    available=lambda: installed("cma"),
                    rows=lambda s, d: cma_popsize(s, d) * s.repeats)
NELDER_MEAD = MethodSpec("nelder-mead", "scipy.optimize.minimize, Nelder-Mead (defaults)",
                         nelder_mead, SimplexSettings, rows=lambda s, d: s.repeats)
NELDER_MEAD_ADAPTIVE = MethodSpec(
    "nelder-mead-adaptive", "scipy.optimize.minimize, Nelder-Mead, adaptive=True", nelder_mead,
    SimplexSettings, presets={"default": lambda: SimplexSettings(adaptive=True)},
    rows=lambda s, d: s.repeats)
POWELL = MethodSpec("powell", "scipy.optimize.minimize, Powell", powell, PowellSettings,
                    rows=lambda s, d: s.repeats)
RANDOM_SEARCH = MethodSpec("random-search", "plain (1+lambda) random search, fixed step",
                           random_search, RandomSearchSettings,
                           rows=lambda s, d: s.candidates * s.repeats)
