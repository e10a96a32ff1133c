"""The files, table and figure of a benchmark (the leaderboard).

- ``leaderboard.parquet`` / ``leaderboard.md``: one row per task, method and start (rates
  with Wilson 95 % intervals, medians with bootstrap 95 % intervals);
- ``runs.parquet``: one row per run (``outcome`` a categorical of the verdict's classes and
  ``error``; ``error`` null unless the method broke the protocol; ``K_final`` a list);
- ``profile.parquet`` and ``profile.png``/``.pdf``: the performance profile, the fraction
  of runs within ``profile_tolerance`` of C* against samples, one line per method;
- ``config.json``, ``summary.json``, ``timing.json``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from hybridpg_mj.experiments.benchmark import (
    ERROR,
    BenchmarkResult,
    leaderboard,
    profile,
    records,
    summary,
)
from hybridpg_mj.experiments.common import versions
from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.files.fs import own_json
from hybridpg_mj.files.tables import category, conform, declare, field, rows_to_columns, write_table
from hybridpg_mj.verdict import OUTCOMES

F64, I64, STR = pa.float64(), pa.int64(), pa.string()
STARTS = ("k_lin", "box")


def leaderboard_schema() -> pa.Schema:
    floats = ["stabilised_rate", "stabilised_lo", "stabilised_hi", "certified_rate",
              "certified_lo", "certified_hi", "reached_98pct_rate", "samples_to_98pct",
              "samples_to_98pct_lo", "samples_to_98pct_hi", "final_gap", "final_gap_lo",
              "final_gap_hi"]
    return declare([field("task", STR), field("method", STR), category("start", STARTS),
                    field("runs", I64), *[field(f, F64) for f in floats],
                    field("errors", I64)])


def runs_schema() -> pa.Schema:
    return declare([field("task", STR), field("method", STR), category("start", STARTS),
                    field("seed", I64), field("run", I64),
                    category("outcome", (*OUTCOMES, ERROR)), field("stabilised", pa.bool_()),
                    field("final_cost", F64), field("final_gap", F64), field("samples", I64),
                    field("samples_to_98pct", F64), field("error", STR, nullable=True),
                    field("K_final", pa.list_(pa.field("element", F64)))])


def profile_schema() -> pa.Schema:
    return declare([category("start", STARTS), field("method", STR), field("samples", I64),
                    field("fraction", F64)])


def _table(rows: list[dict], schema: pa.Schema) -> pa.Table:
    return conform(rows_to_columns(rows, schema.names), schema)


def write(res: BenchmarkResult, d) -> dict:
    """Every file of a benchmark into the open results directory ``d``."""
    from hybridpg_mj.experiments.benchmark import SPEC

    s = summary(res)
    d.json("config.json", config_document(SPEC, res.config))
    d.json("summary.json", s)
    d.json("timing.json", {**res.wall_time, "versions": versions()})
    write_table(d.file("leaderboard.parquet"), _table(leaderboard(res), leaderboard_schema()))
    write_table(d.file("runs.parquet"), _table(records(res), runs_schema()))
    prof = profile(res)
    write_table(d.file("profile.parquet"), _table(prof, profile_schema()))
    d.text("leaderboard.md", markdown(s) + "\n\n" + pivot(s["leaderboard"]) + "\n")
    draw_profile(Path(d.file("profile")), prof, s["profile_tolerance"])
    return s


def _num(v, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "∞" if isinstance(v, float) and v == np.inf else "—"
    if pct:
        return f"{100 * v:.1f}"
    return f"{v:,.0f}"


def md_cell(text: str) -> str:
    """``text`` as one Markdown table cell: ``|`` and ``\\`` escaped, line breaks as spaces
    (a label never adds a column)."""
    return " ".join(str(text).replace("\\", "\\\\").replace("|", "\\|").split())


def markdown(s: dict) -> str:
    """The leaderboard as a Markdown table."""
    lines = ["| task | method | start | runs | stabilised % [95 %] | certified % | reached 98 % "
             "| samples to 98 % [95 %] | final gap to C* [95 %] | errors |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in s["leaderboard"]:
        gap = (f"{r['final_gap']:.2e} [{r['final_gap_lo']:.1e}, {r['final_gap_hi']:.1e}]"
               if r["final_gap"] is not None and np.isfinite(r["final_gap"]) else "∞")
        lines.append(
            f"| {md_cell(r['task'])} | {md_cell(r['method'])} | {md_cell(r['start'])} | "
            f"{r['runs']} | "
            f"{_num(r['stabilised_rate'], True)} [{_num(r['stabilised_lo'], True)}, "
            f"{_num(r['stabilised_hi'], True)}] | {_num(r['certified_rate'], True)} | "
            f"{_num(r['reached_98pct_rate'], True)} | "
            f"{_num(r['samples_to_98pct'])} [{_num(r['samples_to_98pct_lo'])}, "
            f"{_num(r['samples_to_98pct_hi'])}] | {gap} | {r['errors']} |")
    return "\n".join(lines)


def pivot(rows: list[dict]) -> str:
    """Leaderboard rows as one Markdown table with a column per task: each cell is
    "stabilised · median samples to 98 % [95 %] · runs that reached 98 % / runs"."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    keys = list(dict.fromkeys((r["method"], r["start"]) for r in rows))
    cell = {(r["task"], r["method"], r["start"]): r for r in rows}
    lines = ["| method | start | " + " | ".join(md_cell(t) for t in tasks) + " |",
             "|---|---|" + "---|" * len(tasks)]
    for method, start in keys:
        cells = []
        for t in tasks:
            r = cell.get((t, method, start))
            if r is None:
                cells.append("")
                continue
            reached = round(r["reached_98pct_rate"] * r["runs"])
            cells.append(f"{100 * r['stabilised_rate']:.0f} % · {_count(r['samples_to_98pct'])}"
                         f" [{_count(r['samples_to_98pct_lo'])}, "
                         f"{_count(r['samples_to_98pct_hi'])}] · {reached}/{r['runs']}")
        lines.append(f"| {md_cell(method)} | {md_cell(start)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _count(v) -> str:
    """A sample count as the README writes it: 9,600; 230 k; ∞ (never, or null)."""
    if v is None or not np.isfinite(v):
        return "∞"
    return f"{v:,.0f}" if v < 10_000 else f"{v / 1000:,.0f} k"


def table(s: dict, out) -> str:
    """What ``hybridpg benchmark`` prints."""
    head = "; ".join(f"{t}: C(K_lin) = {v['c_lin']:.3f}, C* = {v['c_star']:.3f}, budget "
                     f"{v['budget']:,}" for t, v in s["tasks"].items())
    return f"{head}\n{markdown(s)}\nresults: {out}/"


def draw_profile(stem: Path, rows: list[dict], tol: float) -> list[Path]:
    """One panel per start: fraction of runs within ``tol`` of C* against samples."""
    from hybridpg_mj.report.figures import plt, save

    starts = list(dict.fromkeys(r["start"] for r in rows))
    fig, axes = plt.subplots(1, len(starts), figsize=(5.5 * len(starts), 4), squeeze=False,
                             sharey=True)
    for ax, start in zip(axes[0], starts, strict=True):
        for method in dict.fromkeys(r["method"] for r in rows):
            pts = [(r["samples"], r["fraction"]) for r in rows
                   if r["start"] == start and r["method"] == method]
            x, y = np.array(pts).T
            ax.step(x, 100 * y, where="post", label=method)
        ax.set_xscale("log")
        ax.set_xlabel("samples (transitions)")
        ax.set_title(f"start: {start}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"runs within {100 * tol:g} % of C* (%)")
    axes[0][-1].legend(fontsize=8)
    fig.tight_layout()
    return save(fig, stem)


def redraw(d: Path, traces: bool = False) -> list[Path]:
    """``hybridpg plot DIR``: the profile figure from ``profile.parquet`` and the summary."""

    from hybridpg_mj.files.tables import read_parquet

    s = own_json(Path(d) / "summary.json")
    rows = read_parquet(Path(d) / "profile.parquet")
    return draw_profile(Path(d) / "profile", rows, s["profile_tolerance"])
