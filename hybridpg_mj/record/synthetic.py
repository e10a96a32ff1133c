"""The synthetic sweep's Rerun recording (``hybridpg synthetic --rerun``).

Live (:class:`SyntheticRecorder` as the search callback) or after the fact
(:func:`synthetic_recording`).  Runs are grouped by method and ℓ:

* ``runs/{method}/ell{i}/cost``, ``grad_norm``, ``samples``, ``K/{r}_{c}`` (one series per
  repeat) and ``outcomes/{method}/ell{i}`` on ``iteration`` and ``samples`` (see
  :mod:`hybridpg_mj.record.live`), coloured by outcome;
* at the end, ``summary/{method}/improvement_{median,p25,p75}`` and ``.../stabilised_rate``
  against the ``ell_index`` timeline (one step per swept ℓ; the ℓ values are in the
  ``config`` property), on the second tab.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.record.common import finite_or_nan, outcome_of, send_series
from hybridpg_mj.record.live import LiveRecorder
from hybridpg_mj.record.pendulum import METHODS, replay
from hybridpg_mj.record.sinks import RerunSinks


def blueprint(n_ells: int) -> rrb.Blueprint:
    """Tab 1 (timeline ``iteration``): per-ℓ cost curves of each method; tab 2 (timeline
    ``ell_index``): improvement and stabilised rate against ℓ."""
    runs = rrb.Horizontal(*[
        rrb.Tabs(*[rrb.TimeSeriesView(origin=f"runs/{m}/ell{i}", contents="$origin/cost",
                                      name=f"C(K_m): {m}, ell #{i}") for i in range(n_ells)],
                 rrb.TimeSeriesView(origin="outcomes", contents=f"$origin/{m}/**",
                                    name=f"runs per outcome class: {m}"),
                 rrb.TextDocumentView(origin="legend", name="colours"), active_tab=0)
        for m in METHODS], name="runs (timeline: iteration or samples)")
    per_ell = rrb.Horizontal(*[
        rrb.TimeSeriesView(origin=f"summary/{m}", name=f"per ell: {m}") for m in METHODS],
        name="per ell (timeline: ell_index)")
    return rrb.Blueprint(rrb.Tabs(runs, per_ell, active_tab=0),
                         rrb.TimePanel(timeline="iteration", state="expanded"),
                         collapse_panels=False)


class SyntheticRecorder(LiveRecorder):
    """The live recording of one synthetic sweep (runs: hybrid then model-free, ℓ-major)."""

    def __init__(self, sinks: RerunSinks, config: dict, ell_index: np.ndarray, *,
                 preset: str, verdict: dict | None = None):
        ell_index = np.asarray(ell_index, dtype=int)
        groups = [f"{m}/ell{int(i)}" for m in METHODS for i in ell_index]
        S = len(ell_index)
        labels = [f"run {r}" for r in range(2 * S)]
        super().__init__(sinks, config, application_id=f"hybridpg_synthetic_{preset}",
                         groups=groups, verdict=verdict, run_labels=labels,
                         blueprint=blueprint(int(ell_index.max()) + 1),
                         recording_name=f"synthetic {preset}")

    @classmethod
    def for_config(cls, sinks: RerunSinks, config, verdict: dict | None = None):
        """From a ``SyntheticConfig`` (systems are ℓ-major: system s has ℓ index s // runs)."""
        ell_index = np.repeat(np.arange(len(config.ells)), config.runs)
        cfg = config_document("synthetic", config)
        return cls(sinks, cfg, ell_index, preset=config.preset, verdict=verdict)

    def finish(self, res, summary: dict, config: dict | None = None,
               records: list[dict] | None = None) -> None:
        """Log the per-ℓ summary and the outcome colours, re-send ``config``, and close."""
        if config is not None:
            self.send_config(config)
        sr = res.search
        replay(self, sr, records)
        if records is None:
            records = [{"run": r, "stabilised": bool(sr.stabilised[r])}
                       for r in range(sr.cost.shape[0])]
        p, n = sr.K.shape[2:]
        self.set_classes([outcome_of(r) for r in records], p, n)
        k = np.arange(len(summary["ells"]))
        for method, rows in summary["methods"].items():
            for key in ("improvement_median", "improvement_p25", "improvement_p75",
                        "stabilised_rate"):
                vals = np.array([np.nan if r[key] is None else r[key] for r in rows],
                                dtype=float)
                send_series(self.rec, f"summary/{method}/{key}", "ell_index", k,
                            finite_or_nan(vals))
        super().finish()


def synthetic_recording(res, summary: dict, config: dict, path: Path,
                        records: list[dict] | None = None) -> None:
    """Write the recording of a finished synthetic sweep to ``path``."""
    ell_index = res.systems.ell_index[res.run_system[: len(res.run_system) // 2]]
    recorder = SyntheticRecorder(RerunSinks(file=Path(path)), config, ell_index,
                                 preset=res.config.preset)
    recorder.finish(res, summary, config, records)
