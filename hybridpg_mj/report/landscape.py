"""Figures 1, 2 and 5: the landscape report (figures, ``summary.json``, ``details.json``).

Every landscape marks ``K_lin`` (magenta) and ``K*`` (green); Figure 1 has a zoomed inset
around them, where the curve's two minima are too close to tell apart at full scale.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hybridpg_mj.experiments.landscape import (
    Example1Config,
    Example1Result,
    Example2Config,
    Example2Result,
    LandscapeConfig,
    LandscapeResult,
    details,
    run_landscape,
    summary,
)
from hybridpg_mj.files.fs import own_file, write_json
from hybridpg_mj.files.tables import write_table
from hybridpg_mj.report.figures import save


def write(res: LandscapeResult, d) -> dict:
    """Write ``config.json``, ``summary.json``, ``details.json`` and the figures into the
    open results directory ``d``; return the summary."""
    from hybridpg_mj.experiments.protocol import config_document

    return _write(res, d.path, config_document("landscape", res.config))


def _write(res: LandscapeResult, out_dir: Path, config: dict | None) -> dict:
    out_dir = Path(out_dir)
    s = summary(res)
    det = details(res)
    plot = plot_example1 if res.config.example == 1 else plot_example2
    det["figures"] = [p.name for p in plot(res.result, out_dir)]
    write_grid(res, out_dir / "grid.parquet")
    if config is not None:
        write_json(out_dir / "config.json", config)
    write_json(out_dir / "summary.json", s)
    write_json(out_dir / "details.json", det)
    return s


def write_landscape(
    example: int, out_dir: Path, *, quick: bool = False,
    config: Example1Config | Example2Config | None = None,
    scales: tuple[float, ...] = (0.5, 0.25), lrs: tuple[float, ...] | None = None,
) -> tuple[dict, Example1Result | Example2Result]:
    """Compute example 1 or 2 and write ``summary.json``, ``details.json`` and the figures
    into ``out_dir`` (a plain directory; the CLI goes through :func:`report`)."""
    kw = {}
    if config is not None:
        kw["example1" if example == 1 else "example2"] = config
    cfg = LandscapeConfig(example=example, quick=quick and config is None, scales=scales,
                          lrs=lrs if lrs is not None else (() if quick else (1e-7, 1e-6)), **kw)
    res = run_landscape(cfg)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return _write(res, out_dir, None), res.result


def write_grid(res: LandscapeResult, path: Path) -> None:
    """``grid.parquet``: the landscape itself (one row per grid gain), so ``hybridpg plot``
    redraws the figures; infinite costs stay ``inf``.  The parameters the figures need
    (K_lin, K*, the minima, the scale) are in its schema metadata as JSON."""
    import json

    import pyarrow as pa

    r = res.result
    if res.config.example == 1:
        cols = {"k": r.k_grid, "cost": r.costs}
        meta = {"example": 1, "k_lin": r.k_lin, "k_star": r.k_star, "c_lin": r.c_lin,
                "c_star": r.c_star, "minima": r.minima.tolist()}
    else:
        K1, K2 = np.meshgrid(r.k1, r.k2, indexing="ij")
        cols = {"k1": K1.ravel(), "k2": K2.ravel(), "cost": r.costs.ravel(),
                "limit_sq": r.limit_sq.ravel()}
        meta = {"example": 2, "k_lin": list(r.k_lin), "k_star": list(r.k_star),
                "n1": len(r.k1), "n2": len(r.k2), "scale": r.config.scale,
                "t_limit": r.config.t_limit, "n_finite_components": r.n_finite_components}
    table = pa.table({k: np.asarray(v, dtype=float) for k, v in cols.items()})
    write_table(path, table.replace_schema_metadata({"landscape": json.dumps(meta)}))


def redraw(dir_path: Path, traces: bool = False) -> list[Path]:
    """Redraw the figures of a landscape results directory from its ``grid.parquet``."""
    import json
    from types import SimpleNamespace

    import pyarrow.parquet as pq

    table = pq.read_table(own_file(Path(dir_path) / "grid.parquet"))
    meta = json.loads(table.schema.metadata[b"landscape"])
    c = {k: table.column(k).to_numpy() for k in table.column_names}
    if meta["example"] == 1:
        minima = np.asarray(meta["minima"], dtype=int)
        r = SimpleNamespace(k_grid=c["k"], costs=c["cost"], minima=minima,
                            n_local_minima=minima.size, k_lin=meta["k_lin"],
                            k_star=meta["k_star"], c_lin=meta["c_lin"], c_star=meta["c_star"])
        return plot_example1(r, dir_path)
    n1, n2 = meta["n1"], meta["n2"]
    r = SimpleNamespace(
        k1=c["k1"].reshape(n1, n2)[:, 0], k2=c["k2"].reshape(n1, n2)[0],
        costs=c["cost"].reshape(n1, n2), limit_sq=c["limit_sq"].reshape(n1, n2),
        k_lin=np.array(meta["k_lin"]), k_star=np.array(meta["k_star"]),
        n_finite_components=meta["n_finite_components"],
        config=SimpleNamespace(scale=meta["scale"], t_limit=meta["t_limit"]))
    return plot_example2(r, dir_path)


def table(s: dict, out: Path) -> str:
    """What ``hybridpg landscape`` prints: the summary and where it went."""
    from hybridpg_mj.jsonio import dumps

    return f"{dumps(s, indent=2)}\nresults: {out}/"


def plot_example1(r: Example1Result, out_dir: Path) -> list[Path]:
    """Figure 1: C(K) over the finite-cost range, the local minima, K_lin and K*, with an
    inset zoomed on K_lin and K*."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    fin = np.isfinite(r.costs)
    ax.semilogy(r.k_grid[fin], r.costs[fin], lw=0.7, color="tab:blue", label="C(K)")
    ax.plot(r.k_grid[r.minima], r.costs[r.minima], ".", ms=3, color="tab:orange",
            label=f"local minima ({r.n_local_minima})")
    for axis in (ax,):
        axis.axvline(r.k_lin, color="magenta", lw=1.0, label=f"$K_{{lin}}$ = {r.k_lin:.4f}")
        axis.axvline(r.k_star, color="green", lw=1.0, ls="--", label=f"$K^*$ = {r.k_star:.4f}")
    ax.set_xlabel("K")
    ax.set_ylabel("cost C(K)")
    ax.set_title("Example 1: cost landscape")
    ax.legend(fontsize=8, loc="upper left")
    # inset: the two gains are 0.01 apart, invisible at full scale
    lo, hi = sorted((r.k_lin, r.k_star))
    pad = max(hi - lo, 1e-3)
    zoom = fin & (r.k_grid >= lo - pad) & (r.k_grid <= hi + pad)
    if zoom.sum() >= 3:
        ins = ax.inset_axes([0.36, 0.55, 0.36, 0.38])
        ins.plot(r.k_grid[zoom], r.costs[zoom], lw=0.8, color="tab:blue")
        ins.axvline(r.k_lin, color="magenta", lw=1.0)
        ins.axvline(r.k_star, color="green", lw=1.0, ls="--")
        ins.plot([r.k_lin, r.k_star], [r.c_lin, r.c_star], "k.", ms=4)
        ins.tick_params(labelsize=6)
        ins.set_title("zoom on $K_{lin}$, $K^*$", fontsize=7)
        ax.indicate_inset_zoom(ins, edgecolor="0.5")
    fig.tight_layout()
    return save(fig, Path(out_dir) / "fig1_example1_cost")


def plot_example2(r: Example2Result, out_dir: Path) -> list[Path]:
    """Figure 2 (the finite-cost set, log C) and Figure 5 (‖x_t‖², where the state parks),
    both with K_lin and K* marked; infinite cells are white / grey as the colour bars say."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    extent = [r.k1[0], r.k1[-1], r.k2[0], r.k2[-1]]
    paths: list[Path] = []

    def mark(ax) -> None:
        ax.plot(*r.k_lin, "o", color="magenta", ms=6, mec="k", label="$K_{lin}$")
        ax.plot(*r.k_star, "*", color="lime", ms=10, mec="k", label="$K^*$")
        ax.set_xlabel("$K_1$")
        ax.set_ylabel("$K_2$")
        ax.legend(fontsize=8, loc="lower right")

    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    with np.errstate(divide="ignore"):
        logc = np.where(np.isfinite(r.costs), np.log10(r.costs), np.nan)
    im = ax.imshow(logc.T, origin="lower", extent=extent, aspect="auto", cmap="viridis")
    fig.colorbar(im, ax=ax, label="log10 C(K)  (white: infinite)")
    mark(ax)
    ax.set_title(f"Example 2 (s={r.config.scale:g}): {r.n_finite_components} finite components")
    fig.tight_layout()
    paths += save(fig, Path(out_dir) / "fig2_example2_finite_set")

    fig, ax = plt.subplots(figsize=(6.0, 5.0))
    cap = 40.0  # above every contracting point's ‖x_i‖² (9, 29.25, 26): diverging
    cmap = plt.get_cmap("magma").with_extremes(over="lightgrey", bad="lightgrey")
    shown = np.where(np.isfinite(r.limit_sq), r.limit_sq, np.nan)
    im = ax.imshow(shown.T, origin="lower", extent=extent, aspect="auto", cmap=cmap, vmin=0.0,
                   vmax=cap)
    fig.colorbar(im, ax=ax, extend="max", label=f"‖x_t‖²  (grey: > {cap:g}, diverging)")
    mark(ax)
    t = round(r.config.t_limit / r.config.scale)
    ax.set_title(f"Example 2: squared norm of $x_{{{t}}}$")
    fig.tight_layout()
    paths += save(fig, Path(out_dir) / "fig5_example2_limit_state")
    return paths
