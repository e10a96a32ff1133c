"""nevergrad's optimisers as baselines (the extra ``ng``): ``ngopt``, its algorithm
selector, and ``tbpsa``, its optimiser for noisy functions (test-based population-size
adaptation).

Each run asks and tells one candidate at a time (``num_workers=1``: the selector's choice
for a sequential budget) with the run's budget in evaluations (samples // T) as
nevergrad's ``budget``; the start gain is the parametrisation's initial value with a
mutation scale of ``sigma`` times each entry's magnitude (the rms entry for a zero entry),
as the CMA-ES baseline's.  nevergrad draws from the parametrisation's ``RandomState``,
seeded from the run's generator.  ``ngopt`` reports its incumbent at every improving
evaluation, as the other deterministic baselines do; ``tbpsa``, made for noise, reports
nevergrad's own recommendation (its population mean) whenever it changes.

nevergrad 1.0.12 with numpy 2.4: for budgets below about 700 evaluations of a 4- or 6-entry
gain NGOpt selects its ``MetaModel``, which raises ``TypeError: only 0-dimensional arrays can
be converted to Python scalars`` (``float`` of a 1-element array, nevergrad issue #1612);
such a run fails with that reason recorded.  At the leaderboard's budgets (960 evaluations)
it selects CMA-ES and runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.methods.baselines import Incumbent, scale
from hybridpg_mj.methods.protocol import (
    BudgetExhausted,
    MethodSpec,
    Oracle,
    installed,
    positive,
)


@dataclass(frozen=True)
class NevergradSettings:
    """nevergrad's optimiser on the flat gain; the defaults are the library's but for the
    mutation scale, which nevergrad leaves at 1 in absolute units."""

    sigma: float = 0.1
    """Mutation scale, a fraction of each entry's magnitude (as ``cma-es``)."""

    def validate(self) -> None:
        positive("sigma", self.sigma)


TOLD_MAX = 1e20
"""The largest cost told to nevergrad (it clips larger ones itself, with a warning): a
diverged rollout's and any larger sampled cost are told as this."""


def _optimizer(name: str, K0: np.ndarray, s: NevergradSettings, evaluations: int,
               rng: np.random.Generator):
    import nevergrad as ng

    k0 = np.ravel(K0).astype(float)
    p = ng.p.Array(init=k0).set_mutation(sigma=np.where(k0 != 0, np.abs(k0), scale(K0))
                                         * s.sigma)
    p.random_state = np.random.RandomState(int(rng.integers(2**32)))
    return ng.optimizers.registry[name](parametrization=p, budget=max(evaluations, 1),
                                        num_workers=1)


def ngopt(oracle: Oracle, K0: np.ndarray, s: NevergradSettings, rng: np.random.Generator,
          callback: Callable[[np.ndarray], None]) -> np.ndarray:
    opt = _optimizer("NGOpt", K0, s, oracle.budget // oracle.T, rng)
    inc = Incumbent(oracle, K0, callback)
    try:
        while True:
            cand = opt.ask()
            c = inc.costs(np.asarray(cand.value, float).reshape(1, oracle.p, oracle.n))
            opt.tell(cand, min(float(c[0]), TOLD_MAX))
    except BudgetExhausted:
        pass
    return inc.K


def tbpsa(oracle: Oracle, K0: np.ndarray, s: NevergradSettings, rng: np.random.Generator,
          callback: Callable[[np.ndarray], None]) -> np.ndarray:
    opt = _optimizer("TBPSA", K0, s, oracle.budget // oracle.T, rng)
    shape = (oracle.p, oracle.n)
    last = np.array(K0, dtype=float)
    try:
        while True:
            cand = opt.ask()
            c = float(oracle.cost(np.asarray(cand.value, float).reshape(shape)))
            opt.tell(cand, min(c, TOLD_MAX))
            rec = np.asarray(opt.provide_recommendation().value, float).reshape(shape)
            if not np.array_equal(rec, last):
                last = rec
                callback(rec)
    except BudgetExhausted:
        pass
    return last


def _available() -> bool:
    return installed("nevergrad")


NGOPT = MethodSpec("ngopt", "nevergrad NGOpt (its algorithm selector), sequential", ngopt,
                   NevergradSettings, requires="ng", available=_available)
TBPSA = MethodSpec("tbpsa", "nevergrad TBPSA (population-size adaptation for noise)", tbpsa,
                   NevergradSettings, requires="ng", available=_available)
