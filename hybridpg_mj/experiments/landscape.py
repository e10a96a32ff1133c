"""Cost landscapes of the paper's Examples 1 and 2 (Figures 1, 2 and 5).

Example 1 is the scalar plant ``x' = 0.5 x + u + 0.01 x / (1 + 0.9 sin x)``: its cost
``C(K)`` has many local minima, yet gradient descent from the LQR gain of the linear
part reaches the global one.  Example 2 is the 2-D plant with three "contracting
points": gains that park the state at one of them form a ring, and the finite-cost
gains inside it are an island cut off from the component holding K_lin and K*.

The cost of a gain is :func:`hybridpg_mj.rollout.evaluate`'s: a finite horizon ``T``,
and ``+inf`` unless ``‖x_T‖ ≤ 10⁻³ ‖x_0‖`` (a state parked at a contracting point has
infinite cost).  Convention: ``u = -K x``.

The compute functions (:func:`example1_landscape`, :func:`example2_landscape`,
:func:`example2_scaling`, :func:`run_landscape`) return results and never print, save or
plot; ``landscape_report`` writes ``summary.json``, ``details.json`` and the figures.
The plants are in :mod:`hybridpg_mj.plants.examples`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.example1 import (  # noqa: F401  (re-exported)
    DescentResult,
    Example1Config,
    Example1Result,
    example1_landscape,
    example1_step_sweep,
    gradient_descent,
    local_minima,
)
from hybridpg_mj.experiments.example2 import (  # noqa: F401  (re-exported)
    Example2Config,
    Example2Result,
    example2_landscape,
    example2_scaling,
    finite_components,
    state_at,
)
from hybridpg_mj.experiments.protocol import Experiment, Shortcut, Stage
from hybridpg_mj.plants.examples import (  # noqa: F401  (re-exported for the tests)
    EXAMPLE2_GAINS,
    EXAMPLE2_POINTS,
    EXAMPLE2_STRENGTHS,
    example1_plant,
    example2_matrices,
    example2_plant,
)

# --------------------------------------------------------------------------- the experiment

QUICK_EXAMPLE1 = Example1Config(n_grid=4601, T=400, max_iters=1500)
QUICK_EXAMPLE2 = Example2Config(n_grid=120)


@dataclass(frozen=True)
class LandscapeConfig:
    """Every setting of one landscape experiment (saved whole in ``config.json``)."""

    example: int = 1
    """The paper's Example 1 (Figure 1) or 2 (Figures 2 and 5)."""
    preset: str = "default"
    """Name of the preset the settings came from."""
    quick: bool = False
    """Coarse grids (``QUICK_EXAMPLE1`` / ``QUICK_EXAMPLE2``, no step sweep): for tests."""
    example1: Example1Config = Example1Config()
    """Grid, horizon and descent of Example 1."""
    example2: Example2Config = Example2Config()
    """Grid and horizon of Example 2."""
    scales: tuple[float, ...] = (0.5, 0.25)
    """Example 2: the scales s at which the disconnection is re-measured."""
    lrs: tuple[float, ...] = (1e-7, 1e-6)
    """Example 1: the descent steps of the step sweep in ``details.json``."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        if self.example not in (1, 2):
            raise InputError(f"example must be 1 or 2, got {self.example}")
        if not all(0 < s <= 1 for s in self.scales):
            raise InputError(f"scales must be in (0, 1], got {list(self.scales)}")
        if not all(lr > 0 for lr in self.lrs):
            raise InputError(f"lrs must be > 0, got {list(self.lrs)}")
        if not 3 <= self.example1.n_grid <= 10_000_000 or not 3 <= self.example2.n_grid <= 4000:
            raise InputError("example1.n_grid must be in [3, 1e7], example2.n_grid in [3, 4000]")
        if not all(math.isfinite(lr) for lr in self.lrs):
            raise InputError(f"lrs must be finite, got {list(self.lrs)}")
        self.example1.validate()
        self.example2.validate()

    @property
    def resolved(self) -> tuple[Example1Config, Example2Config, tuple[float, ...]]:
        """The example configs and steps actually used (``quick`` replaces them)."""
        if self.quick:
            return QUICK_EXAMPLE1, QUICK_EXAMPLE2, ()
        return self.example1, self.example2, self.lrs


@dataclass(frozen=True)
class LandscapeResult:
    """What one landscape run measured: the example's result and its extra checks."""

    config: LandscapeConfig
    result: Example1Result | Example2Result
    extra: dict
    """Example 1: the step sweep; example 2: the components at each scale."""


def run_landscape(config: LandscapeConfig, progress: Callable | None = None) -> LandscapeResult:
    """Compute the example's landscape and its extra checks (pure)."""
    config.validate()
    cfg1, cfg2, lrs = config.resolved
    report = progress or (lambda stage: None)
    report(Stage(0, "landscape"))
    if config.example == 1:
        r1 = example1_landscape(cfg1)
        report(Stage(1, "step sweep"))
        steps = example1_step_sweep(r1, lrs)
        report(Stage(2, "done"))
        return LandscapeResult(config, r1, {"descent_by_step": steps})
    r2 = example2_landscape(cfg2)
    report(Stage(1, "scaling"))
    scale_cfg = dataclasses.replace(cfg2, n_grid=min(cfg2.n_grid, 200), refine=False)
    scaling = {f"{s:g}": v for s, v in example2_scaling(config.scales, scale_cfg).items()}
    report(Stage(2, "done"))
    return LandscapeResult(config, r2, {"scaling": scaling})


def summary(res: LandscapeResult) -> dict:
    """The ``summary.json`` object (the example's summary keys)."""
    return res.result.summary()


def details(res: LandscapeResult) -> dict:
    """The ``details.json`` object: the example's config and extra checks."""
    r = res.result
    if res.config.example == 1:
        return {"config": dataclasses.asdict(r.config), "descent_outcomes": r.outcome_counts(),
                "descent_from_k_lin_end": r.lin_descent_k,
                "local_minima_k": r.k_grid[r.minima], **res.extra}
    return {"config": dataclasses.asdict(r.config),
            "n_enclosed_components": r.n_enclosed_components,
            "n_components_lower_bound": r.n_components_lower_bound, **res.extra}


SPEC = Experiment(
    name="landscape", smoke={"quick": True, "example": 1},
    config_type=LandscapeConfig, presets={"default": LandscapeConfig}, run=run_landscape,
    summarise=summary, out_name=lambda c: f"landscape-example{int(c.example)}",
    iterations=lambda c: 2,  # the landscape, then its extra checks (Stage)
    shortcuts=(Shortcut("--example", "example", "Example 1 or 2", choices=lambda: [1, 2]),
               Shortcut("--quick", "quick", "coarse grids (for tests)", switch=True)))
