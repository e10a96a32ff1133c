"""One recorder per recordable experiment (its entry's ``recorder``), behind one shape.

:func:`open_recorder` gives an object that is called with every search iterate (the live
part: learning curves as they come) and whose ``finish(result, summary, config)`` logs what
only the end knows and closes the recording; ``web_url`` is the served viewer's address or
``None``.  The jobs use it without knowing which experiment it records.
"""

from __future__ import annotations

from typing import Any

from hybridpg_mj.record.sinks import RerunSinks, compact


class PendulumRecording:
    def __init__(self, sinks: RerunSinks, config: Any):
        from hybridpg_mj.config import to_dict
        from hybridpg_mj.errors import InputError
        from hybridpg_mj.record.pendulum import PendulumRecorder

        if len(config.root_seeds) > 1:
            raise InputError("--rerun records one root seed; drop --seeds (or run each seed "
                             "with --seed S --rerun)")

        self.live = PendulumRecorder.for_config(sinks, config, verdict=to_dict(config.verdict))
        self.web_url = self.live.web_url
        self.sinks = sinks

    def __call__(self, it) -> None:
        self.live(it)

    @property
    def notices(self) -> list[str]:
        """Lines for the user after ``finish`` (a live stream that was cut)."""
        return list(self.live.notices)

    def finish(self, res, summary: dict, config: dict) -> None:
        from hybridpg_mj.experiments import pendulum as pend

        self.live.finish(res, pend.run_records(res), config)
        compact(self.sinks.file)


class SyntheticRecording(PendulumRecording):
    def __init__(self, sinks: RerunSinks, config: Any):
        from hybridpg_mj.config import to_dict
        from hybridpg_mj.record.synthetic import SyntheticRecorder

        self.live = SyntheticRecorder.for_config(sinks, config, verdict=to_dict(config.verdict))
        self.web_url = self.live.web_url
        self.sinks = sinks

    def finish(self, res, summary: dict, config: dict) -> None:
        from hybridpg_mj.experiments import synthetic as syn

        self.live.finish(res, summary, config, syn.run_records(res))
        compact(self.sinks.file)


class LandscapeRecording:
    """A landscape has no iterates: it is recorded after the fact, on every sink (a viewer
    to stream to is checked before the run)."""

    web_url = None
    notices: list[str] = []
    what = "landscape"

    def __init__(self, sinks: RerunSinks, config: Any):
        from hybridpg_mj.errors import InputError
        from hybridpg_mj.record.sinks import check_reachable

        if sinks.serve:
            raise InputError(f"{self.what} is recorded when it is done, not live: drop "
                             "--rerun-serve (--rerun writes the file, --rerun-connect streams "
                             "it to a running viewer)")
        if sinks.connect is not None:
            check_reachable(sinks.connect)
        self.sinks = sinks

    def __call__(self, it) -> None:
        pass

    def finish(self, res, summary: dict, config: dict) -> None:
        from hybridpg_mj.record.landscape import landscape_recording

        self.notices = landscape_recording(res.config.example, res.result, summary,
                                           self.sinks)
        compact(self.sinks.file)


class BenchmarkRecording(LandscapeRecording):
    """A leaderboard is recorded from its result when it is done (its learning curves)."""

    what = "benchmark"

    def finish(self, res, summary: dict, config: dict) -> None:
        from hybridpg_mj.record.benchmark import benchmark_recording

        self.notices = benchmark_recording(res, summary, config, self.sinks)
        compact(self.sinks.file)


def open_recorder(target: str, sinks: RerunSinks, config: Any):
    """The recorder ``target`` (``"module:class"``, an experiment entry's ``recorder``) on
    ``sinks``, for a run of ``config``."""
    from hybridpg_mj.registry import load

    return load(target)(sinks, config)
