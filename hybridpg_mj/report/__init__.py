"""Reports: a result or a finished results directory -> files, figures, tables, text.

Nothing here simulates.  Each experiment's report module has ``write(result, d) ->
summary`` (every file of a run into an open :class:`~hybridpg_mj.files.outdir.ResultsDir`),
``table(summary, out) -> str`` (what the command prints) and, where the run has figures,
``redraw(dir, traces) -> paths`` (``hybridpg plot``: from the directory's files alone).
"""

from __future__ import annotations

from types import ModuleType


def load(name: str) -> ModuleType:
    """The report module of experiment ``name`` (its entry's ``report``; imported with
    SIGINT and SIGTERM held back, so that a signal never leaves matplotlib half-imported)."""
    from hybridpg_mj.experiments import entry

    return module(entry(name).report)


def module(target: str) -> ModuleType:
    """The report module ``target`` names (a companion's ``report``)."""
    from hybridpg_mj.registry import load as load_target

    return load_target(target)
