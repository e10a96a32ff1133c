"""Experiments: the paper's figures as configs, pure runs and summaries (compute only).

Each experiment module ends with ``SPEC = Experiment(...)``
(:class:`~hybridpg_mj.experiments.protocol.Experiment`).  The registry below names them by
``"module:SPEC"`` strings, as Gymnasium's ``entry_point``: listing the experiments imports
nothing, and :func:`load` imports one when it is used.
"""

from __future__ import annotations

import importlib

from hybridpg_mj.errors import InputError

EXPERIMENTS: dict[str, str] = {
    "pendulum": "hybridpg_mj.experiments.pendulum:SPEC",
    "synthetic": "hybridpg_mj.experiments.synthetic:SPEC",
    "mismatch": "hybridpg_mj.experiments.mismatch:SPEC",
    "landscape": "hybridpg_mj.experiments.landscape:SPEC",
    "benchmark": "hybridpg_mj.experiments.benchmark:SPEC",
}
"""Experiment name -> ``"module:attribute"`` of its :class:`Experiment`."""

HELP: dict[str, str] = {
    "pendulum": "Figure 4: hybrid vs model-free on a pendulum plant",
    "synthetic": "Figure 3: hybrid vs model-free over the scale of f",
    "mismatch": "hybrid warm starts from wrong or identified models",
    "landscape": "Figures 1, 2, 5: cost landscapes of Examples 1-2",
    "benchmark": "the leaderboard: tasks x methods x starts x seeds",
}
"""One line per experiment, for listings that must not import it (``hybridpg --help``)."""


def load(name: str):
    """The :class:`Experiment` registered as ``name`` (imports its module)."""
    if name not in EXPERIMENTS:
        raise InputError(f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}")
    return load_entry_point(EXPERIMENTS[name])


def load_entry_point(entry_point: str):
    """The object an ``"module:attribute"`` string names (a companion's SPEC)."""
    from hybridpg_mj.interrupts import deferred

    module, _, attr = entry_point.partition(":")
    with deferred():  # a signal never leaves numpy or MuJoCo half-imported
        return getattr(importlib.import_module(module), attr)


def sweep_rows(kind: str, summary: dict) -> list[dict]:
    """The ``summary.parquet`` rows of one sweep point of experiment ``kind`` (its
    ``Experiment.sweep.rows``)."""
    return load(kind).sweep.rows(summary)
