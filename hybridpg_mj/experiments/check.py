"""``check_method``: what the author of a method runs before registering it, as Gymnasium's
``check_env`` is for an environment (``hybridpg methods --check NAME``).

It runs the method on a small benchmark task the way the leaderboard does — every sample
counted at the engine (a method cannot overrun its budget: the oracle refuses), every
reported gain judged afterwards — twice with the same seeds, and names every way the
method breaks the protocol (:mod:`hybridpg_mj.methods.protocol`): a run that raises,
reports a gain of the wrong shape or a non-finite one, asks on past its budget, or (run
isolated) hangs, dies or runs out of memory, and two calls with the same seeds that
differ.  It says nothing about how good the method is: that is the leaderboard's job.
"""

from __future__ import annotations

import numpy as np

from hybridpg_mj.config import from_dict
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.benchmark import (
    BenchmarkConfig,
    MethodChoice,
    TaskSetup,
    generators,
    method_settings,
    prepare_task,
    streams,
)
from hybridpg_mj.methods.isolate import Limits
from hybridpg_mj.methods.protocol import MethodSpec
from hybridpg_mj.methods.runs import Runs, batched_runs, protocol_runs
from hybridpg_mj.registry import load

CHECK_TASK = "cartpole-analytic"
"""The task a method is checked on (the paper's equations: fast, no MuJoCo model)."""
CHECK_ROLLOUTS = 40
"""Each run's budget, in rollouts of the task's horizon."""


def check_method(method: MethodSpec | str, *, task: str = CHECK_TASK,
                 seeds: tuple[int, ...] = (0, 1), rollouts: int = CHECK_ROLLOUTS,
                 limits: Limits = Limits()) -> list[str]:
    """The ways ``method`` breaks the protocol on ``task`` (empty: none found), one line
    each.  ``method``: a :class:`~hybridpg_mj.methods.protocol.MethodSpec`, run in this
    process, or the ``"module:attr"`` of one, run as the leaderboard runs a plug-in (in
    worker processes, within ``limits``; an :class:`InputError` if it does not import).
    Each of ``seeds`` runs once from ``K_lin`` and once from a box draw, with a budget of
    ``rollouts`` rollouts."""
    target = method if isinstance(method, str) else None
    try:
        spec = load(target) if target is not None else method
    except (ImportError, AttributeError, ValueError) as err:
        raise InputError(f"{target} does not load: {type(err).__name__}: {err}") from None
    if not isinstance(spec, MethodSpec):
        return [f"{target or method!r} is not a MethodSpec (got {type(spec).__name__})"]
    config = from_dict(BenchmarkConfig, {"tasks": [task], "seeds": list(seeds), "runs": 1})
    setup = prepare_task(config, task)
    try:
        settings = method_settings(spec, MethodChoice(spec.name), setup.T, task)
    except InputError as err:
        return [f"its default settings are refused: {err}"]
    budget = rollouts * setup.T
    first, again = (_runs(spec, setup, settings, budget, target, limits) for _ in range(2))
    problems = []
    for i, (start, seed) in enumerate(zip(setup.labels, setup.seeds, strict=True)):
        run = f"run {i} (from {start}, seed {seed})"
        if first.error[i]:
            problems.append(f"{run}: {first.error[i]}")
            continue
        same = (np.array_equal(first.K_final[i], again.K_final[i])
                and np.array_equal(first.samples[i], again.samples[i])
                and np.array_equal(first.cost[i], again.cost[i]))
        if not same:
            problems.append(f"{run}: a second call with the same seed gave other numbers "
                            f"(draw from the generator it is given, nothing else)")
    return problems


def _runs(spec: MethodSpec, setup: TaskSetup, settings, budget: int, target: str | None,
          limits: Limits) -> Runs:
    rngs = generators(setup.labels, setup.seeds, setup.index)
    if spec.batched is not None:
        return batched_runs(spec, setup.problem, setup.starts, budget, settings, rngs)
    return protocol_runs(spec, setup.problem, setup.starts, budget, settings, rngs, setup.T,
                         setup.task, streams(setup.labels, setup.seeds, setup.index),
                         target=target, limits=limits)
