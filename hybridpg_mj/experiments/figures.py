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
    """Figure 4a, two panels against samples, median and 10–90 % band per method:
    C(K_m) / C(K_lin), and the gap still to go, (C(K_m) − C*) / (C(K_lin) − C*).

    A failed run's cost is +inf: it counts in the quantiles and is drawn at the top edge.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    labels = np.array(methods)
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
