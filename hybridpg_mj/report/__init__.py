"""Reports: a result or a finished results directory -> files, figures, tables, text.

Nothing here simulates.  Each experiment's report module has ``write(result, d) ->
summary`` (every file of a run into an open :class:`~hybridpg_mj.files.outdir.ResultsDir`),
``table(summary, out) -> str`` (what the command prints) and, where the run has figures,
``redraw(dir, traces) -> paths`` (``hybridpg plot``: from the directory's files alone) and,
where a sweep's figures show it other than by default, ``SWEEP`` (a :class:`SweepFace`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType


@dataclass(frozen=True)
class SweepFace:
    """How a sweep's report shows the points of one experiment (its report module's
    ``SWEEP``; this default where it has none)."""

    samples: str = "samples_to_98pct_median"
    """The ``summary.parquet`` metric that the sensitivity maps call samples."""
    panel: str = "improvement_median"
    """The metric of the second panel of each grid-axis figure."""
    over: str = ""
    """What a point's rows pool besides the sweep's other axes (" and ℓ"), for titles."""
    board: Callable[[list[dict]], str] | None = None
    """``board(summaries)``: one Markdown table of all the points' summaries, printed and
    written to ``figures/leaderboard.md`` instead of a line per point."""


def sweep_face(name: str) -> SweepFace:
    """The :class:`SweepFace` of experiment ``name`` (the default for one that is not
    registered any more: a sweep directory outlives the code that wrote it)."""
    from hybridpg_mj.experiments import EXPERIMENTS

    if name not in EXPERIMENTS:
        return SweepFace()
    return getattr(load(name), "SWEEP", None) or SweepFace()


def load(name: str) -> ModuleType:
    """The report module of experiment ``name`` (its entry's ``report``; imported with
    SIGINT and SIGTERM held back, so that a signal never leaves matplotlib half-imported)."""
    from hybridpg_mj.experiments import entry

    return module(entry(name).report)


def module(target: str) -> ModuleType:
    """The report module ``target`` names (a companion's ``report``)."""
    from hybridpg_mj.registry import load as load_target

    return load_target(target)
