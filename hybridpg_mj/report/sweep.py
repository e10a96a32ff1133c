"""Figures of a finished sweep directory: one per grid axis (``hybridpg plot DIR``) and the
sensitivity maps (``runners/sensitivity.py``).  Nothing here simulates.

**Per grid axis** (:func:`redraw`, from ``DIR/summary.parquet``; from ``summary.json`` for a
sweep written before that table existed): for every experiment of the sweep (its ``name``)
and every key of its grid, ``DIR/figures/<name>_vs_<key>.png`` (non-alphanumerics of both
as ``_``), written whole or not at all (:func:`~hybridpg_mj.report.figures.save`).
The x axis is the key's values, sorted, evenly spaced (so a log-spaced η reads well); each
method (a leaderboard's method × start) has one series in two panels: the stabilised rate,
the mean over the experiment's other grid axes (and over ℓ for the synthetic family), and
the median improvement over LQR in %, the median over the same points of the points'
``improvement_median`` (a gap where that is −∞: the median run failed); for a leaderboard,
the median samples to 98 % instead (log axis).  Points whose unit failed to run are left
out.  A sweep with leaderboard points also gets ``DIR/figures/leaderboard.md``: their rows
in one table, a column per task.

**Sensitivity maps** (:func:`sensitivity_maps`): reads ``DIR/summary.json`` and each unit's
full config (``DIR/units/*.json``).  Per plant (the experiment names' prefix, e.g.
``cartpole/one_point``):

* ``<plant>_<estimator>_eta_r.png``: for the points of experiment ``<plant>/<estimator>``,
  heat maps over (η, r) of the stabilised rate and of the median samples to 98 % of the
  available improvement (blank: the median run never gets there), hybrid and model-free side
  by side; the paper's setting is circled in red, the ``default`` preset's boxed in black;
* ``<plant>_J_T.png``: the same two numbers against J and T (experiments ``<plant>/J`` and
  ``<plant>/T``, plus the two-point map's point at the default η and r).

A synthetic cell is one ℓ (the sweep file's); with several ℓ the stabilised rate is their
mean and the samples the median of their medians.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hybridpg_mj.errors import InputError  # noqa: E402
from hybridpg_mj.files import fs  # noqa: E402
from hybridpg_mj.files.fs import own_file, own_json, read_own_json  # noqa: E402
from hybridpg_mj.files.outdir import add_to_marker  # noqa: E402
from hybridpg_mj.jsonio import dumps  # noqa: E402
from hybridpg_mj.report.figures import COLORS, save  # noqa: E402

METHODS = ("hybrid", "model_free")
TITLES = {"hybrid": "hybrid (K_0 = K_lin)", "model_free": "model-free"}


def cell_metrics(kind: str, summary: dict | None) -> dict[str, tuple[float, float]]:
    """``{method: (stabilised rate, median samples to 98 %)}`` over a point's rows (several
    per method where the experiment has them, e.g. one per ℓ: the mean rate and the median
    of the samples); samples ``inf`` = never, ``nan`` for a unit that failed to run."""
    if summary is None:
        return {m: (math.nan, math.nan) for m in METHODS}
    from hybridpg_mj import experiments, report

    key = report.sweep_face(kind).samples
    rows = experiments.sweep_rows(kind, summary)
    out = {}
    for m in METHODS:
        mine = [r for r in rows if r["method"] == m]
        if not mine:  # the point has no row of this method
            out[m] = (math.nan, math.nan)
            continue
        rate = float(np.mean([r["stabilised_rate"] for r in mine]))
        samples = float(np.median([math.inf if r.get(key) is None else r[key]
                                   for r in mine]))
        out[m] = (rate, samples)
    return out


def load_points(sweep_dir: Path) -> list[dict]:
    """The summary's points, each with its unit's full config (``"config"``)."""
    sweep_dir = Path(sweep_dir)
    summary = own_json(sweep_dir / "summary.json")
    points = []
    for p in summary["points"]:
        unit = own_json(sweep_dir / "units" / f"{p['unit']}.json")
        points.append({**p, "config": unit["config"],
                       "metrics": cell_metrics(p["kind"], p["summary"])})
    return points


def _presets(kind: str) -> tuple[dict, dict]:
    from hybridpg_mj import experiments
    from hybridpg_mj.config import to_dict

    exp = experiments.load(kind)
    return (to_dict(exp.presets["paper"]().search), to_dict(exp.presets["default"]().search))


def sensitivity_maps(sweep_dir: Path, out_dir: Path) -> list[Path]:
    """Draw every map and J/T figure the sweep's experiment names allow; returns the PNGs."""
    points = load_points(sweep_dir)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)  # a directory the runner names
    groups: dict[str, list[dict]] = defaultdict(list)
    for p in points:
        groups[p["name"]].append(p)
    paths: list[Path] = []
    plants = sorted({name.split("/")[0] for name in groups if "/" in name})
    for plant in plants:
        for est in ("one_point", "two_point"):
            if f"{plant}/{est}" in groups:
                paths += _eta_r_map(groups[f"{plant}/{est}"], plant, est, out_dir)
        if f"{plant}/J" in groups or f"{plant}/T" in groups:
            paths += _j_t_lines(groups, plant, out_dir)
    return paths


def _eta_r_map(points: list[dict], plant: str, est: str, out_dir: Path) -> list[Path]:
    kind = points[0]["kind"]
    etas = sorted({p["config"]["search"]["eta"] for p in points})
    rs = sorted({p["config"]["search"]["r"] for p in points})
    grid = {m: np.full((2, len(rs), len(etas)), np.nan) for m in METHODS}
    for p in points:
        i = rs.index(p["config"]["search"]["r"])
        j = etas.index(p["config"]["search"]["eta"])
        for m in METHODS:
            grid[m][:, i, j] = p["metrics"][m]
    paper, default = _presets(kind)
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.6), constrained_layout=True)
    finite = np.concatenate([g[1][np.isfinite(g[1])] for g in grid.values()])
    s_lo, s_hi = (max(finite.min(), 1.0), finite.max()) if finite.size else (1.0, 10.0)
    for col, m in enumerate(METHODS):
        rate, samples = grid[m]
        im0 = axes[0, col].imshow(rate, origin="lower", vmin=0, vmax=1, cmap="viridis",
                                  aspect="auto")
        axes[0, col].set_title(f"{TITLES[m]}: stabilised rate")
        shown = np.where(np.isfinite(samples), np.maximum(samples, 1.0), np.nan)
        im1 = axes[1, col].imshow(np.log10(shown), origin="lower", cmap="magma_r",
                                  vmin=math.log10(max(s_lo, 1)), vmax=math.log10(max(s_hi, 10)),
                                  aspect="auto")
        axes[1, col].set_title(f"{TITLES[m]}: median samples to 98 %")
        for i in range(len(rs)):
            for j in range(len(etas)):
                axes[0, col].text(j, i, _pct(rate[i, j]), ha="center", va="center",
                                  color="w" if rate[i, j] < 0.6 else "k", fontsize=9)
                axes[1, col].text(j, i, _count(samples[i, j]), ha="center", va="center",
                                  fontsize=8, color="tab:cyan")
        for ax in axes[:, col]:
            ax.set_xticks(range(len(etas)), [f"{e:g}" for e in etas])
            ax.set_yticks(range(len(rs)), [f"{r:g}" for r in rs])
            ax.set_xlabel("η (step size)")
            ax.set_ylabel("r (smoothing radius)")
            _mark(ax, etas, rs, paper, est, "paper", dict(marker="o", s=700, facecolors="none",
                                                          edgecolors="red", linewidths=2))
            _mark(ax, etas, rs, default, est, "default",
                  dict(marker="s", s=900, facecolors="none", edgecolors="k", linewidths=1.5))
    fig.colorbar(im0, ax=axes[0, :], shrink=0.8, label="stabilised rate")
    fig.colorbar(im1, ax=axes[1, :], shrink=0.8, label="log10 samples (blank: never)")
    s = points[0]["config"]["search"]
    fig.suptitle(f"{plant}, {est}: {s['step']} step, J = {s['J']}, T = {s['T']}, "
                 f"M = {s['M']}, {points[0]['config']['runs']} runs per method "
                 f"(red circle: paper's η, r; black box: default preset's)", fontsize=9)
    return [p for p in save(fig, out_dir / f"{plant.replace('-', '_')}_{est}_eta_r",
                            formats=("png",))]


def _mark(ax, etas, rs, search: dict, est: str, label: str, style: dict) -> None:
    if search["estimator"] != est or search["eta"] not in etas or search["r"] not in rs:
        return
    ax.scatter([etas.index(search["eta"])], [rs.index(search["r"])], label=label, **style)


def _pct(v: float) -> str:
    return "—" if math.isnan(v) else f"{v:.0%}"


def _count(v: float) -> str:
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "never"
    return f"{v / 1e3:.0f}k" if v < 1e6 else f"{v / 1e6:.2g}M"


def _j_t_lines(groups: dict[str, list[dict]], plant: str, out_dir: Path) -> list[Path]:
    base = groups.get(f"{plant}/two_point", [])
    kind = (groups.get(f"{plant}/J") or groups.get(f"{plant}/T"))[0]["kind"]
    paper, default = _presets(kind)
    at_default = [p for p in base if p["config"]["search"]["eta"] == default["eta"]
                  and p["config"]["search"]["r"] == default["r"]]
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), constrained_layout=True)
    for col, key in enumerate(("J", "T")):
        pts = sorted(groups.get(f"{plant}/{key}", []) + at_default,
                     key=lambda p: p["config"]["search"][key])
        xs = [p["config"]["search"][key] for p in pts]
        for m in METHODS:
            rate = [p["metrics"][m][0] for p in pts]
            samples = [p["metrics"][m][1] for p in pts]
            axes[0, col].plot(xs, rate, "o-", color=COLORS[m], label=TITLES[m])
            axes[1, col].plot(xs, [s if math.isfinite(s) else np.nan for s in samples], "o-",
                              color=COLORS[m], label=TITLES[m])
        for ax in axes[:, col]:
            ax.axvline(default[key], color="k", ls=":", lw=1, label=f"default {key}")
            if paper[key] <= max(xs, default=0) * 1.5:
                ax.axvline(paper[key], color="red", ls="--", lw=1, label=f"paper's {key}")
            ax.set_xlabel(key)
        axes[0, col].set_ylim(-0.05, 1.05)
        axes[0, col].set_ylabel("stabilised rate")
        axes[1, col].set_ylabel("median samples to 98 % (gap: never)")
        axes[1, col].set_ylim(bottom=0)
        axes[0, col].set_title(f"{plant}: two-point, default η and r, vs {key}"
                               + ("" if paper[key] <= max(xs, default=0) * 1.5
                                  else f" (paper's {key} = {paper[key]})"))
    axes[0, 0].legend(fontsize=8)
    return save(fig, out_dir / f"{plant.replace('-', '_')}_J_T", formats=("png",))


def table(summary: dict) -> str:
    """A short text table: per point, each row's stabilised rate; the points of an
    experiment with a board (the leaderboard) in one board of them, :func:`boards`."""
    from hybridpg_mj import experiments, report

    lines = []
    for p in summary["points"]:
        grid = " ".join(f"{k}={dumps(v)}" for k, v in p["grid"].items())
        if p["error"] is not None:
            lines.append(f"{p['name']:<16} {grid}  error: {p['error']}")
            continue
        if report.sweep_face(p["kind"]).board is not None:
            continue
        rates: dict[str, list[float]] = defaultdict(list)
        for r in experiments.sweep_rows(p["kind"], p["summary"]):
            rates[r["method"]].append(r["stabilised_rate"])
        lines.append(f"{p['name']:<16} {grid}  " + ", ".join(
            f"{m} stabilised {sum(v) / len(v):.0%}" for m, v in rates.items()))
    board = boards(summary)
    return "\n".join(lines + ([board] if board else []))


def boards(summary: dict) -> str:
    """The boards of the sweep's points (``SweepFace.board``: the leaderboard of its
    benchmark points), one per experiment that has one, of the points that ran; empty if
    none has."""
    from hybridpg_mj import report

    by: dict[str, list[dict]] = {}
    for p in summary["points"]:
        kind = p.get("kind")
        if isinstance(kind, str) and p.get("summary"):
            by.setdefault(kind, []).append(p["summary"])
    parts = [report.sweep_face(k).board(sums) for k, sums in by.items()
             if report.sweep_face(k).board is not None]
    return "\n\n".join(part for part in parts if part)


# ----------------------------------------------------------------------- figures per grid axis

FIXED_COLUMNS = ("schema", "unit", "experiment", "point", "kind", "name", "preset", "error",
                 "method", "ell", "task", "start", "stabilised_rate", "certified_rate",
                 "improvement_median", "samples_median", "samples_to_98pct_median",
                 "final_gap_median")
"""The columns of ``summary.parquet`` that are not grid keys."""


def summary_rows(sweep_dir: Path) -> list[dict]:
    """The rows of ``DIR/summary.parquet`` (built from ``summary.json`` if the table is
    missing: a sweep written before it existed)."""
    import pyarrow.parquet as pq

    from hybridpg_mj.files.sweepdir import SUMMARY_TABLE, summary_table

    sweep_dir = Path(sweep_dir)
    if (sweep_dir / SUMMARY_TABLE).exists():
        return pq.read_table(own_file(sweep_dir / SUMMARY_TABLE)).to_pylist()
    from hybridpg_mj import experiments

    return summary_table(_summary(sweep_dir),
                         experiments.sweep_rows).to_pylist()


def redraw(sweep_dir: Path, traces: bool = False) -> list[Path]:
    """``hybridpg plot DIR`` of a complete sweep directory: the figures per grid axis (see
    the module docstring) in ``DIR/figures``; returns their paths.  ``traces`` is ignored."""
    sweep_dir = Path(sweep_dir)
    manifest = read_own_json(sweep_dir / "manifest.json")
    if not isinstance(manifest, dict):
        raise InputError(f"{sweep_dir} is not a sweep directory (no readable manifest.json)")
    if manifest.get("status") != "complete":
        raise InputError(f"{sweep_dir}: the sweep is {manifest.get('status', 'unknown')}, not "
                         f"complete; finish it with hybridpg sweep FILE --out {sweep_dir} "
                         f"--resume, then plot")
    if not (sweep_dir / "summary.json").is_file():
        raise InputError(f"{sweep_dir}: the sweep's manifest says complete but its "
                         f"summary.json is missing; run it again with hybridpg sweep FILE "
                         f"--out {sweep_dir} --resume")
    rows = summary_rows(sweep_dir)
    out_dir = sweep_dir / "figures"
    by_name: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by_name[r["name"]].append(r)
    plots = []
    for name, group in by_name.items():
        axes = [k for k in group[0] if k not in FIXED_COLUMNS
                and any(r[k] is not None for r in group)]
        plots += [(group, name, axis, [a for a in axes if a != axis],
                   f"{_slug(name)}_vs_{_slug(axis)}.png") for axis in axes]
    board = boards(_summary(sweep_dir))
    names = [p[-1] for p in plots] + (["leaderboard.md"] if board else [])
    # the marker lists every figure before it is written (a later --force knows them)
    add_to_marker(sweep_dir, [out_dir.name, *(f"{out_dir.name}/{n}" for n in names)])
    fs.make_dir(out_dir)  # a planted link at figures/ is refused, never followed
    paths = [_axis_figure(*p[:-1], out_dir / p[-1]) for p in plots]
    if board:
        fs.write_bytes(out_dir / "leaderboard.md", board + "\n")
        paths.append(out_dir / "leaderboard.md")
    return paths


def partial_leaderboard(sweep_dir: Path) -> str:
    """The boards (:func:`boards`: the leaderboard) of the units a sweep has finished so
    far, read without its lock (each unit file is written aside and renamed in whole), with
    a first line saying how many of its units that is."""
    from hybridpg_mj.files.sweepdir import MANIFEST, UNITS

    sweep_dir = Path(sweep_dir)
    manifest = read_own_json(sweep_dir / MANIFEST)
    if not isinstance(manifest, dict) or not isinstance(manifest.get("plan"), list):
        raise InputError(f"{sweep_dir}: {MANIFEST} is not a sweep's manifest")
    points = []
    for entry in manifest["plan"]:
        unit = entry.get("unit") if isinstance(entry, dict) else None
        if not isinstance(unit, str) or not re.fullmatch(r"[A-Za-z0-9_-]+", unit):
            raise InputError(f"{sweep_dir}: {MANIFEST} names a unit {unit!r}"[:200])
        path = sweep_dir / UNITS / f"{unit}.json"
        rec = read_own_json(path) if path.is_file() and not path.is_symlink() else None
        if isinstance(rec, dict) and isinstance(rec.get("summary"), dict):
            points.append({"kind": rec.get("kind"), "summary": rec["summary"]})
    head = (f"{len(points)} of {len(manifest['plan'])} units finished "
            f"({manifest.get('status', '?')} sweep {manifest.get('sweep_file', '?')})")
    return head + "\n\n" + (boards({"points": points}) or "(no benchmark unit yet)")


def _summary(sweep_dir: Path) -> dict:
    """The sweep's ``summary.json`` (a file the tool wrote, read with a size cap)."""
    summary = read_own_json(Path(sweep_dir) / "summary.json")
    if not isinstance(summary, dict) or not isinstance(summary.get("points"), list):
        raise InputError(f"{sweep_dir}: summary.json is not a sweep's summary")
    return summary


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", str(text)).strip("_") or "_"


def _label(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    return v if isinstance(v, str) else dumps(v)


def _axis_figure(rows: list[dict], name: str, axis: str, others: list[str],
                 path: Path) -> Path:
    ok = [r for r in rows if r["error"] is None and r["method"] is not None]
    values = sorted({_key(r[axis]) for r in rows if r[axis] is not None})
    xs = np.arange(len(values))
    from hybridpg_mj import report

    kind = rows[0]["kind"]
    face = report.sweep_face(kind)
    metric = face.panel
    board = metric.startswith("samples")  # samples on a log axis, not improvement in %
    series = list(dict.fromkeys((r["method"], r["start"]) for r in ok))
    fig, (ax_rate, ax_imp) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for k, (m, start) in enumerate(series):
        rate, imp = [], []
        for v in values:
            sel = [r for r in ok if (r["method"], r["start"]) == (m, start)
                   and _key(r[axis]) == v]
            r_ = [r["stabilised_rate"] for r in sel if r["stabilised_rate"] is not None]
            i_ = [r[metric] for r in sel if r[metric] is not None]
            rate.append(np.mean(r_) if r_ else np.nan)
            med = np.median(i_) if i_ else np.nan
            imp.append((med if board else 100 * med) if np.isfinite(med) else np.nan)
        label = TITLES.get(m, m) + ("" if start is None else f" from {start}")
        style = {"color": COLORS.get(m, f"C{k % 10}"),
                 "ls": "--" if start == "box" else "-"}
        ax_rate.plot(xs, rate, "o", label=label, **style)
        ax_imp.plot(xs, imp, "o", label=label, **style)
    labels = [_label(v[1]) for v in values]
    for ax in (ax_rate, ax_imp):
        ax.set_xticks(xs, labels)
        ax.set_xlabel(axis)
    ax_rate.set_ylim(-0.05, 1.05)
    ax_rate.set_ylabel("stabilised rate" + (" (mean over the other axes)" if others else ""))
    if board:
        ax_imp.set_yscale("log")
        ax_imp.set_ylabel("median samples to 98 % of the improvement (gap: never)")
    else:
        ax_imp.axhline(0.0, color="k", lw=0.8, ls=":")
        ax_imp.set_ylabel("median improvement over LQR [%] (gap: −∞)")
    ax_rate.legend(fontsize=7 if len(series) > 4 else 8)
    errors = sum(1 for r in rows if r["error"] is not None)
    over = f"; mean / median over {', '.join(others)}" if others else ""
    over += face.over
    fig.suptitle(f"{name} ({kind}) vs {axis}{over}"
                 + (f"; {errors} failed units left out" if errors else ""), fontsize=9)
    return save(fig, path.with_suffix(""), formats=("png",))[0]


def _key(v) -> tuple:
    """A sort key for a grid value: numbers by value, anything else by its JSON text."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return (1, v if isinstance(v, str) else dumps(v))
    return (0, v)
