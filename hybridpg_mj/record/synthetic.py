"""The synthetic sweep's Rerun recording (``hybridpg synthetic --rerun``).

* ``config``: every setting and version;
* ``runs/{method}/ell{k}/{repeat}/K`` (p·n series) and ``.../cost`` on ``iteration``;
* ``summary/{method}/improvement_{median,p25,p75}`` and ``.../stabilised_rate`` against
  the ``ell_index`` timeline (one step per swept ℓ; the ℓ values are in ``config``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun.blueprint as rrb

from hybridpg_mj.record.common import finite_or_nan, log_config, open_recording, send_series


def synthetic_recording(res, summary: dict, config: dict, path: Path) -> None:
    """Write the recording of a finished synthetic sweep to ``path``."""
    rec = open_recording(f"hybridpg_synthetic_{res.config.preset}", path)
    rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
        rrb.Vertical(rrb.TimeSeriesView(origin="summary", name="per ℓ: improvement, stabilised"),
                     rrb.TextDocumentView(origin="config")),
        rrb.Tabs(rrb.TimeSeriesView(origin="runs/hybrid", name="hybrid runs"),
                 rrb.TimeSeriesView(origin="runs/model_free", name="model-free runs")))))
    log_config(rec, config)
    sr = res.search
    M1 = sr.cost.shape[1]
    it = np.arange(M1)
    p, n = sr.K.shape[2:]
    names = [f"K[{i},{j}]" for i in range(p) for j in range(n)]
    sys_ = res.systems
    for i, method in enumerate(res.methods):
        s = res.run_system[i]
        base = f"runs/{method}/ell{int(sys_.ell_index[s])}/{int(sys_.repeat[s])}"
        send_series(rec, f"{base}/K", "iteration", it, sr.K[i].reshape(M1, p * n), names)
        send_series(rec, f"{base}/cost", "iteration", it, finite_or_nan(sr.cost[i]))
    k = np.arange(len(summary["ells"]))
    for method, rows in summary["methods"].items():
        for key in ("improvement_median", "improvement_p25", "improvement_p75",
                    "stabilised_rate"):
            vals = np.array([np.nan if r[key] is None else r[key] for r in rows], dtype=float)
            send_series(rec, f"summary/{method}/{key}", "ell_index", k, finite_or_nan(vals))
    rec.flush()
    rec.disconnect()
