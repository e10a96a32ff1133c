"""Run one experiment into one results directory.

:func:`run_experiment` takes a resolved config and an output path, runs the experiment's pure
``run`` with the callbacks it is given (progress, a live recording), and writes every file
through its report into a :class:`~hybridpg_mj.files.outdir.ResultsDir`, which appears at
``out`` whole or not at all.  A companion experiment (``synthetic --theory``) runs after it
into a subdirectory of the same results.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridpg_mj import experiments, report
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.protocol import Experiment, config_document
from hybridpg_mj.files.outdir import ResultsDir, check_out_dir
from hybridpg_mj.jobs.memo import optimum_memo
from hybridpg_mj.record.addresses import Recording
from hybridpg_mj.registry import load


class CallbackList:
    """Several search callbacks called in order with each iterate (as Stable-Baselines3's)."""

    def __init__(self, callbacks: Sequence[Callable[[Any], None]]):
        self.callbacks = [c for c in callbacks if c is not None]

    def __call__(self, it) -> None:
        for c in self.callbacks:
            c(it)


@dataclass(frozen=True)
class RunOutcome:
    """What a finished job returns: where the results are and their summaries."""

    out: Path
    summary: dict
    companion: dict | None = None
    """The companion's summary (``--theory``), or None."""
    web_url: str | None = None
    result: Any = None
    """What the experiment's ``run`` returned."""


def notice(line: str) -> None:
    """One line for the user on stderr (``hybridpg: notice: ...``)."""
    print(f"hybridpg: notice: {line}", file=sys.stderr, flush=True)


def run_experiment(exp: Experiment, config: Any, out: Path, *, force: bool = False,
                   progress: Callable[[Any], None] | None = None,
                   recording: Recording | None = None,
                   companion: bool = False, shortcuts: Mapping[str, Any] | None = None,
                   on_web_url: Callable[[str], None] | None = None,
                   cache: bool = True) -> RunOutcome:
    """Run ``config`` of ``exp`` into ``out``; returns the summaries.

    ``recording``: where to record it (None: nowhere); ``companion``: also run
    ``exp.companion``; ``shortcuts``: the flags the user gave (the companion's config may
    depend on them); ``cache``: keep and reuse reference optima in the user's cache
    (:mod:`hybridpg_mj.files.cache`).
    """
    check_out_dir(out, force)
    wants_recording = recording is not None and recording.wanted
    recorder_target = experiments.entry(exp.name).recorder
    if wants_recording and recorder_target is None:
        raise InputError(f"{exp.name} has no Rerun recording; drop --rerun/--rerun-connect/"
                         "--rerun-serve")
    side = None
    if companion:
        if exp.companion is None:
            raise InputError(f"{exp.name} has no companion experiment")
        make_config = load(exp.companion.config)
        side = (load(exp.companion.experiment),
                make_config(config, dict(shortcuts or {})))
    doc = config_document(exp, config)
    with ResultsDir(out, force) as d:
        recorder = None
        if wants_recording:
            from hybridpg_mj.interrupts import deferred

            with deferred():  # rerun loads whole or not at all
                from hybridpg_mj.record.recorders import open_recorder
                from hybridpg_mj.record.sinks import sinks_for

            recorder = open_recorder(recorder_target, sinks_for(recording, d.path), config)
            if recorder.web_url and on_web_url is not None:
                on_web_url(recorder.web_url)
        for line in (exp.notices(config) if exp.notices is not None else ()):
            notice(line)
        with optimum_memo(cache):  # K* kept between runs in the user's cache
            res = exp.run(config, CallbackList([progress, recorder]))
            side_res = side[0].run(side[1], None) if side is not None else None
        from hybridpg_mj.interrupts import deferred

        with deferred():  # a signal while the files are written is delivered after them
            summary = report.load(exp.name).write(res, d)
            side_summary = None
            if side_res is not None:
                side_summary = report.module(exp.companion.report).write(side_res,
                                                               d.sub(exp.companion.subdir))
        if recorder is not None:  # not held back: compacting a recording may take a while,
            recorder.finish(res, summary, doc)  # and a signal discards the partial directory
        for line in (recorder.notices if recorder is not None else ()):
            notice(line)
        for line in (exp.result_notices(summary) if exp.result_notices is not None else ()):
            notice(line)
    return RunOutcome(Path(out), summary, side_summary,
                      recorder.web_url if recorder is not None else None, res)
