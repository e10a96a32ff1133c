"""Figure 4 of the pendulum experiment (matplotlib, Agg backend: headless).

The functions take plain arrays (what ``runs.parquet`` / ``iterations.parquet`` and
``summary.json`` hold), so ``hybridpg plot DIR`` redraws them without simulating.  Every
figure is saved once per format (PNG and PDF by default).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

COLORS = {"hybrid": "tab:blue", "model_free": "tab:orange"}
LABELS = {"hybrid": "hybrid (K_0 = K_lin)", "model_free": "model-free (K_0 from box)"}
FORMATS = ("png", "pdf")


def save(fig, stem: Path, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Save ``fig`` as ``stem.<format>`` for each format (PDFs without a creation date, so
    the same figure gives the same bytes); close it; return the paths.

    Each file is written beside its name and renamed over it, with SIGINT and SIGTERM held
    back: a figure is whole or absent, and a link at its name is replaced, never followed.
    """
    from hybridpg_mj.files import fs

    paths = []
    try:
        for fmt in formats:
            path = Path(f"{stem}.{fmt}")
            meta = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
            fs.write_aside(path, lambda fh, fmt=fmt, meta=meta: fig.savefig(
                fh, format=fmt, dpi=120, metadata=meta))
            paths.append(path)
    finally:
        plt.close(fig)
    return paths


def _band(values: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, ...]:
    """Per-column median and quantiles without interpolation (inf stays inf)."""
    q = lambda p: np.quantile(values, p, axis=0, method="inverted_cdf")  # noqa: E731
    return q(0.5), q(lo), q(hi)


def learning_curves(stem: Path, samples: np.ndarray, cost: np.ndarray, methods: list[str],
                    c_lin: float, c_star: float, band: tuple[float, float] = (0.1, 0.9),
                    traces: bool = False, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Figure 4a, two panels against samples, median and 10–90 % band per method:
    C(K_m) / C(K_lin), and the gap still to go, (C(K_m) − C*) / (C(K_lin) − C*).

    ``samples``, ``cost``: ``(runs, M + 1)``.  A failed run's cost is +inf: it counts in
    the quantiles and is drawn at the top edge.  ``traces`` adds every run as a thin line.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    labels = np.array(methods)
    with np.errstate(invalid="ignore"):
        curves = {"rel": cost / c_lin, "gap": (cost - c_star) / (c_lin - c_star)}
    for ax, key in zip(axes, ("rel", "gap"), strict=True):
        values = curves[key]
        finite = values[np.isfinite(values)]
        top = float(min(1e3, 1.5 * finite.max())) if finite.size else 2.0
        for method in dict.fromkeys(methods):
            sel = labels == method
            x = np.median(samples[sel], axis=0)
            med, lo, hi = _band(np.minimum(values[sel], top), *band)
            failed = int(np.sum(~np.isfinite(cost[sel, -1])))
            if traces:
                for row_x, row in zip(samples[sel], np.minimum(values[sel], top), strict=True):
                    ax.plot(row_x, row, color=COLORS.get(method), lw=0.3, alpha=0.35)
            ax.plot(x, med, color=COLORS.get(method),
                    label=f"{LABELS.get(method, method)}, {failed}/{sel.sum()} failed")
            ax.fill_between(x, lo, hi, color=COLORS.get(method), alpha=0.25, linewidth=0)
        ax.set_yscale("log")
        ax.set_xlabel("samples (state transitions) per run")
        ax.set_ylim(top=top * 1.1)
        if key == "rel":
            ax.axhline(1.0, color="k", lw=0.8, ls=":", label="LQR (K_lin)")
            ax.axhline(c_star / c_lin, color="tab:green", lw=0.8, ls="--", label="K* (reference)")
            ax.set_ylim(bottom=0.9 * c_star / c_lin)
            ax.set_ylabel("C(K_m) / C(K_lin)   (failed runs at the top)")
        else:
            ax.axhline(0.02, color="tab:green", lw=0.8, ls="--", label="98 % of the improvement")
            ax.set_ylim(bottom=1e-4)
            ax.set_ylabel("(C(K_m) − C*) / (C(K_lin) − C*)")
        ax.legend(fontsize=8)
    fig.suptitle(f"learning curves: median and {band[0]:.0%}-{band[1]:.0%} band")
    fig.tight_layout()
    return save(fig, stem, formats)


def improvement_histogram(stem: Path, improvement: np.ndarray, methods: list[str],
                          available: float, formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Figure 4b: histogram of the final improvement over LQR, with the failed runs (−∞) as
    a separate bar on the left, so every run is drawn; integer run counts."""
    fig, (ax_f, ax) = plt.subplots(1, 2, figsize=(7.4, 4.2), sharey=True,
                                   gridspec_kw={"width_ratios": [1, 6], "wspace": 0.05})
    labels = np.array(methods)
    finite = improvement[np.isfinite(improvement)]
    lo = min(finite.min(), 0.0) if finite.size else -0.01
    hi = max(available, finite.max() if finite.size else 0.0) * 1.05 or 0.01
    bins = np.linspace(lo, hi, 40)
    order = list(dict.fromkeys(methods))
    width = 0.8 / max(len(order), 1)
    for k, method in enumerate(order):
        vals = improvement[labels == method]
        ok = np.isfinite(vals)
        ax.hist(100 * vals[ok], bins=100 * bins, alpha=0.6, color=COLORS.get(method),
                label=f"{LABELS.get(method, method)}: {int(ok.sum())} of {len(vals)} runs")
        ax_f.bar(k * width, int((~ok).sum()), width=width, color=COLORS.get(method),
                 alpha=0.6)
    ax_f.set_xticks([width * (len(order) - 1) / 2], ["failed\n(−∞)"])
    ax_f.set_xlim(-width, width * len(order))
    ax.axvline(100 * available, color="tab:green", ls="--", lw=0.8, label="K* (available)")
    ax.set_xlabel("improvement over LQR, (C(K_lin) − C(K_M)) / C(K_lin)  [%]")
    ax_f.set_ylabel("runs")
    ax_f.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.13, top=0.96)
    return save(fig, stem, formats)
