"""Reports: a result or a finished results directory -> files, figures, tables, text.

Nothing here simulates.  Each experiment's report module has ``write(result, d) ->
summary`` (every file of a run into an open :class:`~hybridpg_mj.files.outdir.ResultsDir`),
``table(summary, out) -> str`` (what the command prints) and, where the run has figures,
``redraw(dir, traces) -> paths`` (``hybridpg plot``: from the directory's files alone).
"""

from __future__ import annotations

import importlib
from types import ModuleType

REPORTS: dict[str, str] = {
    "pendulum": "hybridpg_mj.report.pendulum",
    "synthetic": "hybridpg_mj.report.synthetic",
    "mismatch": "hybridpg_mj.report.mismatch",
    "landscape": "hybridpg_mj.report.landscape",
    "theory": "hybridpg_mj.report.theory",
    "benchmark": "hybridpg_mj.report.benchmark",
}
"""Experiment name -> its report module (imported when used: matplotlib is slow to load)."""


def load(name: str) -> ModuleType:
    """The report module of experiment ``name`` (imported with SIGINT and SIGTERM held back,
    so that a signal never leaves matplotlib half-imported)."""
    from hybridpg_mj.interrupts import deferred

    with deferred():
        return importlib.import_module(REPORTS[name])
