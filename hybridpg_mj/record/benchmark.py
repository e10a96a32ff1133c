"""The leaderboard's Rerun recording (``hybridpg benchmark --rerun``), written when the
benchmark is done from its result (nothing here simulates).

Per task, start and method, every run's learning curve on the ``samples`` timeline:

* ``benchmark/{task}/{start}/{method}/seed{s}_run{j}/progress``: the fraction of the
  available improvement ``C(K_lin) − C*`` its judged reports reached (1 at ``C*``; a gain
  judged failed is a gap in the line), one colour per method;
* ``benchmark/{task}/{start}/{method}/seed{s}_run{j}/cost``: ``C(K)`` of the same reports;
* one tab per task with a view per start; the references ``C(K_lin)``, ``C*``, the
  leaderboard rows and the config as recording properties (``summary``, ``config``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.experiments import statistics as st
from hybridpg_mj.record.common import finite_or_nan, send_series, versions
from hybridpg_mj.record.properties import send_properties
from hybridpg_mj.record.sinks import RerunSinks, open_stream

METHOD_COLOURS = ([0, 114, 178], [213, 94, 0], [0, 158, 115], [230, 159, 0],
                  [204, 121, 167], [86, 180, 233], [240, 228, 66], [0, 0, 0],
                  [150, 150, 150], [120, 60, 160])
"""Okabe–Ito's eight colours, then grey and purple; method ``i`` takes colour ``i mod 10``."""


def blueprint(tasks: list[str], starts: list[str]) -> rrb.Blueprint:
    """A tab per task, a progress view per start side by side."""
    tabs = [rrb.Horizontal(*[
        rrb.TimeSeriesView(origin=f"benchmark/{t}/{s}", contents="$origin/**/progress",
                           name=f"{t} from {s}: progress against samples")
        for s in starts], name=t) for t in tasks]
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0),
                         rrb.TimePanel(timeline="samples", state="expanded"),
                         collapse_panels=False)


def benchmark_recording(res, summary: dict, config: dict, sinks: RerunSinks | Path
                        ) -> list[str]:
    """Record a finished benchmark ``res`` (a ``BenchmarkResult``) on ``sinks`` (a path:
    that file only); returns the notices of a live stream that was cut."""
    if not isinstance(sinks, RerunSinks):
        sinks = RerunSinks(file=Path(sinks))
    rec = open_stream(f"hybridpg_benchmark_{res.config.preset}", sinks)
    starts = list(res.config.starts)
    rec.send_blueprint(blueprint([t.task for t in res.tasks], starts))
    for t in res.tasks:
        for m, r in enumerate(t.runs):
            colour = METHOD_COLOURS[m % len(METHOD_COLOURS)]
            for i in range(len(r.start)):
                path = (f"benchmark/{t.task}/{r.start[i]}/{r.method}/"
                        f"seed{int(r.seed[i])}_run{int(r.run[i])}")
                samples = np.asarray(r.samples[i], dtype=np.int64)
                cost = np.asarray(r.cost[i], dtype=float)
                rec.log(f"{path}/progress", rr.SeriesLines(colors=[colour], names=[r.method]),
                        static=True)
                send_series(rec, f"{path}/progress", "samples", samples,
                            finite_or_nan(st.progress(cost, t.c_lin, t.c_star)))
                send_series(rec, f"{path}/cost", "samples", samples, finite_or_nan(cost))
    rec.send_recording_name(f"benchmark {res.config.preset}, {res.config.condition.name}")
    send_properties(rec, {"config": config, "summary": summary, "versions": versions()})
    rec.flush()
    rec.disconnect()
    return rec.lost()
