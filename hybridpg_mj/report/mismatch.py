"""The files and the table of a mismatch experiment."""

from __future__ import annotations

import numpy as np

from hybridpg_mj.experiments.common import timing_record, versions
from hybridpg_mj.experiments.mismatch import SPEC, MismatchResult, summary
from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.report.runs import config_file_document


def write(res: MismatchResult, d) -> dict:
    """Write ``config.json``, ``summary.json``, ``provenance.json``, ``timing.json``."""
    s = summary(res)
    d.json("config.json", config_file_document(config_document(SPEC, res.config), d.out))
    d.json("summary.json", s)
    d.json("provenance.json", {"experiment": "mismatch", "plant_description": res.plant,
                               "versions": versions()})
    d.json("timing.json", timing_record(res.wall_time, res.search.samples[:, -1],
                                        res.search.eval_samples))
    return s


def _fmt(v, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "—"
    return f"{100 * v:.2f} %" if pct else f"{v:,.0f}"


def table(s: dict, out) -> str:
    """The printed table."""
    lines = [f"mismatch on {s['plant']}: C(K_lin fd) = {s['c_lin_fd']:.3f}, "
             f"C(K*) = {s['c_star']:.3f}",
             "| linear model | K_lin | stabilised | gap to K* (median) | samples (median) |",
             "|---|---|---|---|---|"]
    for p in s["points"]:
        name = (f"lstsq, {int(p['value'])} samples" if p["kind"] == "lstsq" else
                "fd (exact)" if p["parameter"] is None else f"{p['parameter']} x {p['value']:g}")
        h = p["hybrid"]
        lines.append(f"| {name} | {p['k_lin_outcome']} | {100 * h['stabilised_rate']:.0f} % | "
                     f"{_fmt(h['gap_to_k_star_median'], True)} | {_fmt(h['samples_median'])} |")
    mf = s["model_free"]
    lines.append(f"| model-free (box) | — | {100 * mf['stabilised_rate']:.0f} % | "
                 f"{_fmt(mf['gap_to_k_star_median'], True)} | {_fmt(mf['samples_median'])} |")
    for par, lim in s["k_lin_limits"].items():
        lines.append(f"K_lin stops stabilising at {par} x {lim['below']} (below) and x "
                     f"{lim['above']} (above)")
    lines.append(f"results: {out}/")
    return "\n".join(lines)
