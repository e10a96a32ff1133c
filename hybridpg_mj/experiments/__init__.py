"""Experiments: the paper's figures as configs, pure runs and summaries (compute only).

Each experiment module ends with ``SPEC = Experiment(...)``
(:class:`~hybridpg_mj.experiments.protocol.Experiment`).  :data:`EXPERIMENTS` names each by
one :class:`ExperimentEntry`, every face of it a string, as Gymnasium's ``EnvSpec`` names an
environment's entry points: its spec, its report module, its recorder, its help.  Listing
the experiments imports nothing; :func:`load` imports one when it is used.
"""

from __future__ import annotations

from dataclasses import dataclass

from hybridpg_mj.registry import Entry, Registry


@dataclass(frozen=True)
class ExperimentEntry(Entry):
    """An experiment's faces: ``target`` its :class:`Experiment`, and by name the rest."""

    help: str = ""
    """One line, for listings that must not import it (``hybridpg --help``)."""
    report: str = ""
    """The module that writes its files and redraws its figures (``hybridpg_mj.report``)."""
    recorder: str | None = None
    """``"module:class"`` of its Rerun recorder (``None``: ``--rerun`` is refused)."""


EXPERIMENTS: Registry = Registry("experiment")
"""Experiment name -> its :class:`ExperimentEntry`."""

for _entry in (
    ExperimentEntry("pendulum", "hybridpg_mj.experiments.pendulum:SPEC",
                    help="Figure 4: hybrid vs model-free on a pendulum plant",
                    report="hybridpg_mj.report.pendulum",
                    recorder="hybridpg_mj.record.recorders:PendulumRecording"),
    ExperimentEntry("synthetic", "hybridpg_mj.experiments.synthetic:SPEC",
                    help="Figure 3: hybrid vs model-free over the scale of f",
                    report="hybridpg_mj.report.synthetic",
                    recorder="hybridpg_mj.record.recorders:SyntheticRecording"),
    ExperimentEntry("mismatch", "hybridpg_mj.experiments.mismatch:SPEC",
                    help="hybrid warm starts from wrong or identified models",
                    report="hybridpg_mj.report.mismatch"),
    ExperimentEntry("landscape", "hybridpg_mj.experiments.landscape:SPEC",
                    help="Figures 1, 2, 5: cost landscapes of Examples 1-2",
                    report="hybridpg_mj.report.landscape",
                    recorder="hybridpg_mj.record.recorders:LandscapeRecording"),
    ExperimentEntry("benchmark", "hybridpg_mj.experiments.benchmark:SPEC",
                    help="the leaderboard: tasks x methods x starts x seeds",
                    report="hybridpg_mj.report.benchmark",
                    recorder="hybridpg_mj.record.recorders:BenchmarkRecording"),
):
    EXPERIMENTS.register(_entry)


def load(name: str):
    """The :class:`Experiment` registered as ``name`` (imports its module)."""
    return EXPERIMENTS.get(name)


def entry(name: str) -> ExperimentEntry:
    """The :class:`ExperimentEntry` of ``name`` (imports nothing)."""
    return EXPERIMENTS.entry(name)


def sweep_rows(kind: str, summary: dict) -> list[dict]:
    """The ``summary.parquet`` rows of one sweep point of experiment ``kind`` (its
    ``Experiment.sweep.rows``)."""
    return load(kind).sweep.rows(summary)
