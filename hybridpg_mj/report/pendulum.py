"""Figure 4's report: result files, figures and the printed table of a pendulum run.

``write_figures`` reads only the result tables and ``summary.json``, so ``hybridpg plot
DIR`` redraws the figures of a finished run without simulating.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridpg_mj.experiments import pendulum as pend
from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.files.fs import own_file, own_json
from hybridpg_mj.files.tables import field
from hybridpg_mj.report import figures
from hybridpg_mj.report.runs import (
    F64,
    I64,
    KEY,
    OUTCOME,
    RunTables,
    config_file_document,
    percent,
    write_run_files,
)

TABLES = RunTables(
    matrices=lambda p, n, n_x0: {"K_initial": (p, n), "K_final": (p, n)},
    columns=lambda flat: [field("spawn_key", KEY), *flat["K_initial"], *flat["K_final"],
                          *OUTCOME, field("eval_samples", I64),
                          field("samples_to_98pct", F64), field("spectral_radius_lin", F64)])
"""``runs.parquet`` and ``iterations.parquet`` of a pendulum run (:mod:`..runs`)."""


def write(res: pend.PendulumResult, d) -> dict:
    """Write every result file of ``res`` into an open
    :class:`~hybridpg_mj.files.outdir.ResultsDir` ``d``; return the summary."""
    summary = pend.summary(res)
    iterations = TABLES.iteration_table(res.methods, res.search, TABLES.identity(summary))
    config = config_file_document(config_document(pend.SPEC, res.config), d.out)
    write_run_files(d, tables=TABLES, config=config,
                    provenance=pend.provenance_record(res), records=pend.run_records(res),
                    iterations=iterations, summary=summary, timing=pend.timing(res))
    redraw(d.file("."))
    return summary


def redraw(dir_path: Path, traces: bool = False) -> list[Path]:
    """Figures 4a and 4b of the result directory ``dir_path`` (from its files).

    ``iterations.parquet`` is rectangular (one row per run × iteration): a failed run's
    ``frozen`` rows are kept, cost +inf, and count in the quantiles as in the first drawing.
    """

    import pyarrow.parquet as pq

    from hybridpg_mj.errors import InputError

    dir_path = Path(dir_path)
    if not (dir_path / "iterations.parquet").exists():
        raise InputError(f"{dir_path} has no iterations.parquet")
    summary = own_json(dir_path / "summary.json")
    it = pq.read_table(own_file(dir_path / "iterations.parquet"),
                       columns=["run", "m", "method", "cost", "samples"]).to_pydict()
    runs = pq.read_table(own_file(dir_path / "runs.parquet"), columns=["method", "improvement"])
    runs = runs.to_pydict()
    run = np.asarray(it["run"])
    R, M1 = run.max() + 1, np.asarray(it["m"]).max() + 1
    order = np.lexsort((np.asarray(it["m"]), run))
    cost = np.asarray(it["cost"], dtype=float)[order].reshape(R, M1)
    samples = np.asarray(it["samples"], dtype=float)[order].reshape(R, M1)
    methods = list(runs["method"])
    out = figures.learning_curves(dir_path / "fig4a_learning_curves", samples, cost, methods,
                                  summary["c_lin"], summary["c_star"], traces=traces)
    out += figures.improvement_histogram(dir_path / "fig4b_improvement_hist",
                                         np.asarray(runs["improvement"], dtype=float),
                                         methods, summary["available_improvement"])
    return out


def table(summary: dict, out: Path) -> str:
    """The short table printed at the end of ``hybridpg pendulum``."""
    avail = summary["available_improvement"]
    lines = [
        f"plant {summary['plant']}, preset {summary['preset']}, {summary['runs']} runs per "
        f"method, seed {summary['seed']}",
        f"C(K_lin) = {summary['c_lin']:.4f}   C(K*) = {summary['c_star']:.4f}   available "
        f"improvement {100 * avail:.2f}%   model-free init acceptance "
        f"{100 * summary['model_free_init_acceptance']:.3f}%",
        f"{'method':<11} {'stabilised':>10} {'certified':>9} {'improvement median [p10, p90]':>32}"
        f" {'of available':>12} {'samples to 98%':>15}  outcomes",
    ]
    for method, m in summary["methods"].items():
        s98 = m["samples_to_98pct_median"]
        s98 = f"{s98:,.0f}" if s98 is not None and np.isfinite(s98) else "never"
        med = m["improvement_median"]
        of_avail = med / avail if med is not None and np.isfinite(med) else None
        counts = ", ".join(f"{k} {v}" for k, v in m["outcomes"].items() if v)
        lines.append(
            f"{method:<11} {m['stabilised_rate']:>10.0%} {m['certified_rate']:>9.0%} "
            f"{percent(m['improvement_median']):>10} "
            f"[{percent(m['improvement_p10'])}, {percent(m['improvement_p90'])}] "
            f"{percent(of_avail):>12} {s98:>15}  {counts}"
        )
    lines += [f"results: {out}/", f"figures: {out}/fig4a_learning_curves.png, "
              f"{out}/fig4b_improvement_hist.png (and .pdf)"]
    if (out / "recording.rrd").exists():
        lines.append(f"recording: {out}/recording.rrd (open with: rerun {out}/recording.rrd)")
    return "\n".join(lines)
