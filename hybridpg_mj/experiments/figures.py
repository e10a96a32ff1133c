"""PNG figures of the experiments (matplotlib, Agg backend: headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {"hybrid": "tab:blue", "model_free": "tab:orange"}
LABELS = {"hybrid": "hybrid (K_0 = K_lin)", "model_free": "model-free (K_0 from box)"}


def _band(values: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, ...]:
    """Per-column median and quantiles without interpolation (inf stays inf)."""
    q = lambda p: np.quantile(values, p, axis=0, method="inverted_cdf")  # noqa: E731
    return q(0.5), q(lo), q(hi)


def learning_curves(path: Path, samples: np.ndarray, cost: np.ndarray, methods: list[str],
                    c_lin: float, c_star: float, band: tuple[float, float] = (0.1, 0.9)) -> None:
    """Figure 4a: C(K_m) / C(K_lin) against samples, median and 10–90 % band per method.

    A failed run's cost is +inf: it counts in the quantiles and is drawn at the top edge.
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    labels = np.array(methods)
    top = 2.0
    for method in dict.fromkeys(methods):
        sel = labels == method
        rel = np.minimum(cost[sel] / c_lin, top)
        x = np.median(samples[sel], axis=0)
        med, lo, hi = _band(rel, *band)
        failed = int(np.sum(~np.isfinite(cost[sel, -1])))
        ax.plot(x, med, color=COLORS.get(method), label=f"{LABELS.get(method, method)}, "
                f"{failed}/{sel.sum()} failed")
        ax.fill_between(x, lo, hi, color=COLORS.get(method), alpha=0.25, linewidth=0)
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="LQR (K_lin)")
    ax.axhline(c_star / c_lin, color="tab:green", lw=0.8, ls="--", label="K* (reference)")
    ax.set_yscale("log")
    ax.set_ylim(0.9 * c_star / c_lin, top * 1.05)
    ax.set_xlabel("samples (state transitions) per run")
    ax.set_ylabel("C(K_m) / C(K_lin)   (failed runs at the top)")
    ax.set_title(f"learning curves: median and {band[0]:.0%}-{band[1]:.0%} band")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def improvement_histogram(path: Path, improvement: np.ndarray, methods: list[str],
                          available: float) -> None:
    """Figure 4b: histogram of the final improvement over LQR; failures are counted aside."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    labels = np.array(methods)
    finite = improvement[np.isfinite(improvement)]
    lo = min(finite.min(), 0.0) if finite.size else -0.01
    bins = np.linspace(lo, max(available, finite.max() if finite.size else 0) * 1.05, 40)
    for method in dict.fromkeys(methods):
        vals = improvement[labels == method]
        ok = np.isfinite(vals)
        ax.hist(100 * vals[ok], bins=100 * bins, alpha=0.6, color=COLORS.get(method),
                label=f"{LABELS.get(method, method)}: {int((~ok).sum())}/{len(vals)} failed (−∞)")
    ax.axvline(100 * available, color="tab:green", ls="--", lw=0.8, label="K* (available)")
    ax.set_xlabel("improvement over LQR, (C(K_lin) − C(K_M)) / C(K_lin)  [%]")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
