"""Figure 3's report: the figures and the printed table of a synthetic summary.

Everything here reads only ``summary.json``'s object, so ``hybridpg plot DIR`` can redraw
the figures of a finished run without simulating.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hybridpg_mj.experiments import synthetic as syn
from hybridpg_mj.experiments.common import METHODS
from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.files.fs import own_json
from hybridpg_mj.files.tables import field
from hybridpg_mj.jsonio import dumps
from hybridpg_mj.report import SweepFace
from hybridpg_mj.report.runs import (
    F64,
    I64,
    KEY,
    OUTCOME,
    RunTables,
    percent,
    write_run_files,
)

TABLES = RunTables(
    matrices=lambda p, n, n_x0: {"A": (n, n), "B": (n, p), "x0s": (n_x0, n), "K_lin": (p, n),
                                 "K_initial": (p, n), "K_final": (p, n), "K_ref": (p, n)},
    columns=lambda flat: [
        field("system", I64), field("ell", F64), field("ell_index", I64),
        field("repeat", I64), field("spawn_key", KEY), field("system_spawn_key", KEY),
        *flat["A"], *flat["B"], *flat["x0s"], *flat["K_lin"], *flat["K_initial"],
        *flat["K_final"], *flat["K_ref"], field("c_lin", F64), field("c_ref", F64),
        *OUTCOME, field("samples_to_converge", F64), field("spectral_radius_lin", F64)],
    iteration_columns=(field("system", I64), field("ell", F64)),
    plant="synthetic")
"""``runs.parquet`` and ``iterations.parquet`` of the synthetic family (:mod:`..runs`)."""
SWEEP = SweepFace(samples="samples_median", over=" and ℓ")
"""A sweep's cell is a point's rows over ℓ: samples are each ℓ's median."""


def write_figures(s: dict, dir_path: Path, formats: tuple[str, ...] = ("png", "pdf")
                  ) -> list[Path]:
    """``fig3a_improvement_vs_ell`` and ``fig3b_samples_vs_ell`` of a summary ``s``, in
    ``dir_path``, one file per format.

    Median lines with 25–75 % bands.  −∞ improvements (failed runs) are drawn at the bottom
    edge, ∞ samples at the top edge; the samples axis is log above 10³ (symlog, so that a
    hybrid run that needs 0 samples is drawn at 0).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hybridpg_mj.report.figures import COLORS, save

    labels = {"hybrid": "hybrid (K_0 = K_lin)", "model_free": "model-free (K_0 = 0)"}
    dir_path = Path(dir_path)
    ells = np.array(s["ells"])
    out = []

    def series(method: str, key: str) -> np.ndarray:
        # summary.json's null: an improvement of -inf, a sample count of inf ("never")
        null = -np.inf if key.startswith("improvement") else np.inf
        return np.array([null if row[key] is None else row[key]
                         for row in s["methods"][method]], dtype=float)

    def col(method: str, prefix: str) -> tuple[np.ndarray, ...]:
        return tuple(series(method, f"{prefix}_{q}") for q in ("median", "p25", "p75"))

    # (a) improvement, percent
    imp = {m: [100 * v for v in col(m, "improvement")] for m in METHODS}
    avail = np.array([100 * (np.nan if r["available_improvement_median"] is None
                             else r["available_improvement_median"]) for r in s["systems"]])
    finite = np.concatenate([v[np.isfinite(v)] for m in METHODS for v in imp[m]]
                            + [avail[np.isfinite(avail)], [0.0]])
    lo, hi = finite.min(), finite.max()
    pad = 0.08 * (hi - lo or 1.0)
    bottom, top = lo - pad, hi + pad
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for m in METHODS:
        med, p25, p75 = (np.clip(v, bottom, top) for v in imp[m])
        failed = [round(100 * (1 - r["stabilised_rate"])) for r in s["methods"][m]]
        ax.plot(ells, med, "o-", color=COLORS[m],
                label=f"{labels[m]}; failed {min(failed)}-{max(failed)} %")
        ax.fill_between(ells, p25, p75, color=COLORS[m], alpha=0.25, linewidth=0)
    ax.plot(ells, np.clip(avail, bottom, top), "--", color="tab:green", lw=0.9,
            label="available (C_lin − C_ref) / C_lin, median")
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    ax.set_ylim(bottom, top)
    ax.set_xlabel("ℓ  (f(x) = ℓ x / (1 − 0.9 sin x))")
    ax.set_ylabel("improvement over LQR [%]  (−∞ at the bottom)")
    ax.set_title(f"final cost vs ℓ ({s['runs']} systems per ℓ, preset {s['preset']})")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out += save(fig, dir_path / "fig3a_improvement_vs_ell", formats)

    # (b) samples to converge
    smp = {m: col(m, "samples") for m in METHODS}
    finite = np.concatenate([v[np.isfinite(v)] for m in METHODS for v in smp[m]] + [[1e3]])
    top = 10 ** np.ceil(np.log10(max(finite.max(), s["sample_budget"]) * 1.5))
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for m in METHODS:
        med, p25, p75 = (np.where(np.isfinite(v), v, top) for v in smp[m])
        ax.plot(ells, med, "o-", color=COLORS[m], label=labels[m])
        ax.fill_between(ells, p25, p75, color=COLORS[m], alpha=0.25, linewidth=0)
    ax.axhline(s["sample_budget"], color="k", lw=0.8, ls=":", label="budget (M iterations)")
    ax.set_yscale("symlog", linthresh=1e3, linscale=0.3)
    ax.set_ylim(0, top * 1.05)
    ax.set_yticks([0] + [10.0**k for k in range(3, int(np.log10(top)) + 1)])
    ax.set_xlabel("ℓ")
    ax.set_ylabel(f"samples to {100 * s['converge_fraction']:g} % of C_lin − C_ref  "
                  "(∞ at the top)")
    ax.set_title("sample complexity: median and 25–75 % band")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out += save(fig, dir_path / "fig3b_samples_vs_ell", formats)
    return out


def write(res: syn.SyntheticResult, d) -> dict:
    """Write every result file of ``res`` into an open
    :class:`~hybridpg_mj.files.outdir.ResultsDir` ``d``; return the summary."""
    s = syn.summary(res)
    iterations = TABLES.iteration_table(
        res.methods, res.search, TABLES.identity(s),
        {"system": res.run_system, "ell": res.systems.ell[res.run_system]})
    write_run_files(d, tables=TABLES, config=config_document(syn.SPEC, res.config),
                    provenance=syn.provenance_record(res), records=syn.run_records(res),
                    iterations=iterations, summary=s, timing=syn.timing(res))
    write_figures(json.loads(dumps(s)), d.file("."))  # as redraw sees it: the same bytes
    return s


def redraw(dir_path: Path, traces: bool = False) -> list[Path]:
    """Figures 3a and 3b of a finished results directory, from its ``summary.json``."""
    return write_figures(own_json(Path(dir_path) / "summary.json"),
                         Path(dir_path))


def table(s: dict, out: Path) -> str:
    """What ``hybridpg synthetic`` prints: the table and where the files went."""
    return (f"{summary_table(s)}\nresults: {out}/  figures: {out}/fig3a_improvement_vs_ell.png, "
            f"{out}/fig3b_samples_vs_ell.png (and .pdf)")


def summary_table(s: dict) -> str:
    """A short text table of a summary (what the CLI prints)."""

    def num(x) -> str:
        return "    inf" if x is None or not np.isfinite(x) else f"{x:7.0f}"

    lines = [f"synthetic, preset {s['preset']}, {s['runs']} systems per ell, seed {s['seed']}, "
             f"converged = {100 * s['converge_fraction']:g} % of C_lin - C_ref reached",
             f"{'ell':>7} {'avail':>7} | " + " | ".join(
                 f"{m:^37}" for m in METHODS),
             f"{'':>7} {'':>7} | " + " | ".join(
                 f"{'impr med [p25, p75]':>26} {'stab':>4} {'samp':>7}" for _ in METHODS)]
    for k, ell in enumerate(s["ells"]):
        row = f"{ell:7.4f} {percent(s['systems'][k]['available_improvement_median'])} | "
        row += " | ".join(
            f"{percent(r['improvement_median'])} [{percent(r['improvement_p25'])}, "
            f"{percent(r['improvement_p75'])}] {r['stabilised_rate']:4.0%} "
            f"{num(r['samples_median'])}"
            for r in (s["methods"][m][k] for m in METHODS))
        lines.append(row)
    return "\n".join(lines)
