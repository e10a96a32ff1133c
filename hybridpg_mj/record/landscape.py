"""Rerun recordings of the landscapes (``hybridpg landscape --example N --rerun``).

Example 1: ``landscape/cost`` is the curve (K, log10 C(K)) in a 2-D view, with
``landscape/k_lin`` (magenta) and ``landscape/k_star`` (green) marked and the local minima
as small points.  Example 2: ``landscape/finite`` is the finite-cost set as an image over
the (K1, K2) grid (``landscape/log_cost`` the log-cost, ``landscape/limit_state`` Figure 5's
``‖x_100‖²``), with K_lin and K* marked in grid-cell coordinates.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.record.common import log_config, open_recording

MAGENTA, GREEN = [255, 0, 255], [0, 200, 0]


def _example1(rec: rr.RecordingStream, r) -> None:
    ok = np.isfinite(r.costs)
    pts = np.stack([r.k_grid[ok], np.log10(r.costs[ok])], axis=1)
    rec.log("landscape/cost", rr.LineStrips2D([pts], colors=[[30, 30, 30]], radii=0.0005),
            static=True)
    mins = r.minima
    rec.log("landscape/local_minima",
            rr.Points2D(np.stack([r.k_grid[mins], np.log10(r.costs[mins])], 1), radii=0.001,
                        colors=[[200, 60, 60]]), static=True)
    for name, k, c, color in (("k_lin", r.k_lin, r.c_lin, MAGENTA),
                              ("k_star", r.k_star, r.c_star, GREEN)):
        rec.log(f"landscape/{name}", rr.Points2D([[k, np.log10(c)]], radii=0.004, colors=[color],
                                                 labels=[name]), static=True)


def _cell(axis: np.ndarray, value: float) -> float:
    return float(np.interp(value, axis, np.arange(len(axis))))


def _example2(rec: rr.RecordingStream, r) -> None:
    # image rows are K2 (top = largest), columns K1
    finite = np.isfinite(r.costs).T[::-1]
    rec.log("landscape/finite", rr.Image((finite * 255).astype(np.uint8)), static=True)
    logc = np.where(np.isfinite(r.costs), np.log10(np.where(np.isfinite(r.costs), r.costs, 1)),
                    np.nan).T[::-1]
    rec.log("landscape/log_cost", rr.DepthImage(np.nan_to_num(logc, nan=0.0).astype(np.float32)),
            static=True)
    lim = np.log10(1e-12 + np.where(np.isfinite(r.limit_sq), r.limit_sq, np.nan)).T[::-1]
    rec.log("landscape/limit_state",
            rr.DepthImage(np.nan_to_num(lim, nan=0.0).astype(np.float32)), static=True)
    n = len(r.k2)
    for name, K, color in (("k_lin", r.k_lin, MAGENTA), ("k_star", r.k_star, GREEN)):
        K = np.ravel(K)
        xy = [_cell(r.k1, K[0]), n - 1 - _cell(r.k2, K[1])]
        rec.log(f"landscape/{name}", rr.Points2D([xy], radii=2.0, colors=[color],
                                                 labels=[f"{name} = ({K[0]:.3f}, {K[1]:.3f})"]),
                static=True)


def landscape_recording(example: int, result, summary: dict, path: Path) -> None:
    """Write the recording of one landscape to ``path``."""
    rec = open_recording(f"hybridpg_landscape_example{example}", path)
    if example == 1:
        rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial2DView(origin="landscape", name="Example 1: log10 C(K) against K"),
            rrb.TextDocumentView(origin="config"), column_shares=[3, 1])))
        _example1(rec, result)
    else:
        rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial2DView(origin="landscape", name="Example 2: finite-cost set (K1, K2)",
                              contents=["+ landscape/finite", "+ landscape/k_lin",
                                        "+ landscape/k_star"]),
            rrb.Spatial2DView(origin="landscape", name="Figure 5: log10 |x_100|^2",
                              contents=["+ landscape/limit_state", "+ landscape/k_lin",
                                        "+ landscape/k_star"]),
            rrb.TextDocumentView(origin="config"), column_shares=[2, 2, 1])))
        _example2(rec, result)
    import dataclasses

    log_config(rec, {"example": example, "config": dataclasses.asdict(result.config),
                     "summary": summary})
    rec.flush()
    rec.disconnect()
