"""Step rules: from a gradient estimate ``ĝ: (p, n)`` to the change ``Δ`` of ``K`` (the search
sets ``K ← K − Δ``, after clipping ``|Δ|`` to ``max_step``).

* ``fixed``: ``Δ = η ĝ``;
* ``normalized``: ``Δ = η ĝ / |ĝ|`` (zero for ``ĝ = 0``);
* ``momentum`` (heavy ball): ``v ← β v + ĝ``, ``Δ = η v``;
* ``adam``: Adam's moments with ``adam_betas`` and bias correction at iteration ``m``;
* ``natural``: the model's Gauss–Newton step (:func:`~hybridpg_mj.search.model_informed.
  natural_step`), or ``η ĝ`` where the model is unstable at ``K``.

Each rule has the signature ``delta(g, |g|, m, config, v, s, natural) -> Δ``: ``v``, ``s``
``(p, n)`` are the run's first and second moments (updated in place), ``natural()`` the
model's step (None where it has none).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def fixed(g, gn, m, c, v, s, natural) -> np.ndarray:
    return c.eta * g


def normalized(g, gn, m, c, v, s, natural) -> np.ndarray:
    return c.eta * g / gn if gn > 0 else 0.0 * g


def momentum(g, gn, m, c, v, s, natural) -> np.ndarray:
    v[...] = c.beta * v + g
    return c.eta * v


def adam(g, gn, m, c, v, s, natural) -> np.ndarray:
    b1, b2 = c.adam_betas
    v[...] = b1 * v + (1 - b1) * g
    s[...] = b2 * s + (1 - b2) * g * g
    mhat, vhat = v / (1 - b1**m), s / (1 - b2**m)
    return c.eta * mhat / (np.sqrt(vhat) + 1e-12)


def natural_or_fixed(g, gn, m, c, v, s, natural) -> np.ndarray:
    step = natural()
    return c.eta * g if step is None else step


@dataclass(frozen=True)
class StepRule:
    """A step rule by name (``SearchConfig.step``)."""

    name: str
    uses_model: bool
    """Needs the model (its ``natural()`` step)."""
    delta: Callable[..., Any]
    """``delta(g, |g|, m, config, v, s, natural) -> Δ (p, n)`` (module docstring)."""


STEP_RULES: dict[str, StepRule] = {r.name: r for r in (
    StepRule("fixed", False, fixed),
    StepRule("normalized", False, normalized),
    StepRule("momentum", False, momentum),
    StepRule("adam", False, adam),
    StepRule("natural", True, natural_or_fixed),
)}
"""Every step rule by name; a new one is one entry here."""
