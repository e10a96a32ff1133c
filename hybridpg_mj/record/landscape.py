"""Rerun recordings of the landscapes (``hybridpg landscape --example N --rerun``).

Example 1: ``landscape/cost`` is the curve (K, log10 C(K)) over the finite-cost gains in a
2-D view, with ``landscape/k_lin`` (magenta) and ``landscape/k_star`` (green) marked and the
local minima as small points.

Example 2, over the (K1, K2) grid (image rows are K2, largest on top; columns K1):
``landscape/finite`` the finite-cost set (white finite, black infinite);
``landscape/log_cost`` log10 C(K) in the viridis colour map over the finite cells, the
infinite-cost cells fully **transparent** (alpha 0: no colour is drawn there, so they cannot
pass for cheap gains); ``landscape/limit_state`` Figure 5's log10 ‖x_t‖², masked the same
way where it diverged; ``.../values`` beside each, the raw float tensor with NaN in the
masked cells; K_lin and K* marked in cell coordinates.  ``landscape/legend`` states this.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.record.common import GREEN, MAGENTA, versions
from hybridpg_mj.record.properties import send_properties
from hybridpg_mj.record.sinks import RerunSinks, TeeStream, open_stream


def masked_rgba(values: np.ndarray, cmap: str = "viridis") -> tuple[np.ndarray, float, float]:
    """``values: (H, W)`` in a colour map as RGBA uint8, alpha 0 where not finite; and the
    (lo, hi) range mapped."""
    from matplotlib import colormaps

    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values)
    lo, hi = (float(values[ok].min()), float(values[ok].max())) if ok.any() else (0.0, 1.0)
    scaled = np.where(ok, (values - lo) / (hi - lo if hi > lo else 1.0), 0.0)
    rgba = (colormaps[cmap](scaled) * 255).round().astype(np.uint8)
    rgba[~ok] = 0
    return rgba, lo, hi


def _log10_or_nan(values: np.ndarray, floor: float = 0.0) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    ok = np.isfinite(values)
    return np.where(ok, np.log10(floor + np.where(ok, values, 1.0)), np.nan)


def _example1(rec: TeeStream, r) -> None:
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
    rec.log("landscape/legend", rr.TextDocument(
        "log10 C(K) against K over the gains with finite cost; gains with infinite cost "
        f"({int((~ok).sum())} of {ok.size} grid points) are left out of the curve.\n\n"
        "magenta: K_lin, green: K*, red: local minima.", media_type=rr.MediaType.MARKDOWN),
        static=True)


def _cell(axis: np.ndarray, value: float) -> float:
    return float(np.interp(value, axis, np.arange(len(axis))))


def _masked_map(rec: TeeStream, path: str, values: np.ndarray) -> tuple[float, float]:
    """``values`` already in image layout; logs ``path`` (RGBA) and ``path/values``."""
    rgba, lo, hi = masked_rgba(values)
    rec.log(path, rr.Image(rgba, color_model="RGBA"), static=True)
    rec.log(f"{path}/values", rr.Tensor(values.astype(np.float32), dim_names=["K2", "K1"]),
            static=True)
    return lo, hi


def _example2(rec: TeeStream, r) -> None:
    # image rows are K2 (top = largest), columns K1
    finite = np.isfinite(r.costs).T[::-1]
    rec.log("landscape/finite", rr.Image((finite * 255).astype(np.uint8)), static=True)
    lo_c, hi_c = _masked_map(rec, "landscape/log_cost", _log10_or_nan(r.costs).T[::-1])
    lo_x, hi_x = _masked_map(rec, "landscape/limit_state",
                             _log10_or_nan(r.limit_sq, 1e-12).T[::-1])
    n = len(r.k2)
    for name, K, color in (("k_lin", r.k_lin, MAGENTA), ("k_star", r.k_star, GREEN)):
        K = np.ravel(K)
        xy = [_cell(r.k1, K[0]), n - 1 - _cell(r.k2, K[1])]
        rec.log(f"landscape/{name}", rr.Points2D([xy], radii=2.0, colors=[color],
                                                 labels=[f"{name} = ({K[0]:.3f}, {K[1]:.3f})"]),
                static=True)
    inf = int((~finite).sum())
    rec.log("landscape/legend", rr.TextDocument(
        f"Grid {r.costs.shape[0]} × {r.costs.shape[1]} over (K1, K2); rows are K2 (largest "
        "on top), columns K1.\n\n"
        f"* **finite**: white = finite cost, black = infinite ({inf} cells).\n"
        f"* **log10 C(K)**: viridis from {lo_c:.3f} (dark) to {hi_c:.3f} (yellow); "
        "**transparent = infinite cost** (not stabilising), never coloured.\n"
        f"* **Figure 5, log10 |x_t|^2**: viridis from {lo_x:.3f} to {hi_x:.3f}; "
        "transparent = diverged.\n"
        "* `.../values`: the raw values, NaN where masked.\n\n"
        "magenta: K_lin, green: K*.", media_type=rr.MediaType.MARKDOWN), static=True)


def _marks(*paths: str) -> list[str]:
    return [f"+ landscape/{p}" for p in paths] + ["+ landscape/k_lin", "+ landscape/k_star"]


def landscape_recording(example: int, result, summary: dict, sinks: RerunSinks | Path
                        ) -> list[str]:
    """Record one landscape on ``sinks`` (a path: that file only); returns the notices of
    a live stream that was cut."""
    if not isinstance(sinks, RerunSinks):
        sinks = RerunSinks(file=Path(sinks))
    rec = open_stream(f"hybridpg_landscape_example{example}", sinks)
    legend = rrb.TextDocumentView(origin="landscape/legend", name="legend")
    if example == 1:
        rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial2DView(origin="landscape", name="Example 1: log10 C(K) against K",
                              contents=["+ $origin/**", "- $origin/legend"]),
            legend, column_shares=[3, 1]), rrb.TimePanel(state="collapsed")))
        _example1(rec, result)
    else:
        rec.send_blueprint(rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial2DView(origin="landscape", name="Example 2: log10 C(K) over (K1, K2)",
                              contents=_marks("log_cost")),
            rrb.Tabs(
                rrb.Spatial2DView(origin="landscape", name="finite-cost set",
                                  contents=_marks("finite")),
                rrb.Spatial2DView(origin="landscape", name="Figure 5: log10 |x_t|^2",
                                  contents=_marks("limit_state")),
                active_tab=0),
            legend, column_shares=[2, 2, 1]), rrb.TimePanel(state="collapsed")))
        _example2(rec, result)
    rec.send_recording_name(f"landscape example {example}")
    config = {"experiment": "landscape", "example": example,
              "config": dataclasses.asdict(result.config)}
    send_properties(rec, {"config": config, "summary": summary, "versions": versions()})
    rec.flush()
    rec.disconnect()
    return rec.lost()
