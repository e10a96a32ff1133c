"""The files, tables and figures of a benchmark (the leaderboard).

- ``leaderboard.parquet`` / ``leaderboard.md``: one row per task, method and start (rates
  with Wilson 95 % intervals; samples to 98 % as a median with its order-statistic interval
  and COCO's expected running time; the share of runs that reached each target); the
  Markdown file adds the aggregates across tasks (IQM, probability of improvement), every
  method's settings per task and every failed run's reason;
- ``runs.parquet``: one row per run (``outcome`` a categorical of the verdict's classes and
  ``error``; samples to each target, ``inf`` where never reached; ``K_final`` a list);
- ``curves.parquet``: every judged report of every run (samples, ``C(K)``, progress) — the
  anytime curves every statistic here is computed from;
- ``rld.parquet`` and ``rld.png``/``.pdf``: run-length distributions (ECDFs of samples to
  each target, per task and pooled); ``progress.png``/``.pdf``: each task's median progress
  against samples with its interquartile band;
- ``config.json``, ``summary.json``, ``timing.json``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa

from hybridpg_mj.experiments import statistics as st
from hybridpg_mj.experiments.benchmark import (
    ERROR,
    STARTS,
    BenchmarkResult,
    curves,
    records,
    run_lengths,
    summary,
    target_key,
)
from hybridpg_mj.experiments.common import versions
from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.files.fs import own_file, own_json
from hybridpg_mj.files.tables import category, conform, declare, field, rows_to_columns, write_table
from hybridpg_mj.report import SweepFace
from hybridpg_mj.verdict import OUTCOMES

F64, I64, STR = pa.float64(), pa.int64(), pa.string()
TARGET_COLUMNS = [target_key(q) for q in st.TARGETS]


def leaderboard_schema() -> pa.Schema:
    floats = ["stabilised_rate", "stabilised_lo", "stabilised_hi", "certified_rate",
              "certified_lo", "certified_hi",
              *[f"reached_{k[11:]}_rate" for k in TARGET_COLUMNS],
              "samples_to_98pct", "samples_to_98pct_lo", "samples_to_98pct_hi",
              "samples_to_98pct_coverage", "ert_98pct", "final_gap", "final_gap_lo",
              "final_gap_hi"]
    return declare([field("task", STR), field("condition", STR), field("method", STR),
                    category("start", STARTS), field("runs", I64),
                    *[field(f, F64) for f in floats], field("errors", I64),
                    field("error", STR, nullable=True)])


def runs_schema() -> pa.Schema:
    return declare([field("task", STR), field("condition", STR), field("method", STR),
                    category("start", STARTS), field("seed", I64), field("run", I64),
                    category("outcome", (*OUTCOMES, ERROR)), field("stabilised", pa.bool_()),
                    field("final_cost", F64), field("final_gap", F64),
                    field("final_progress", F64), field("samples", I64),
                    *[field(k, F64) for k in TARGET_COLUMNS],
                    field("error", STR, nullable=True),
                    field("K_final", pa.list_(pa.field("element", F64)))])


def curves_schema() -> pa.Schema:
    return declare([field("task", STR), field("condition", STR), field("method", STR),
                    category("start", STARTS), field("seed", I64), field("run", I64),
                    field("report", I64), field("samples", I64), field("cost", F64),
                    field("progress", F64)])


def rld_schema() -> pa.Schema:
    return declare([field("task", STR), field("condition", STR), category("start", STARTS),
                    field("method", STR), field("target", STR), field("samples", I64),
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
    write_table(d.file("leaderboard.parquet"), _table(s["leaderboard"], leaderboard_schema()))
    write_table(d.file("runs.parquet"), _table(records(res), runs_schema()))
    write_table(d.file("curves.parquet"), _table(curves(res), curves_schema()))
    rld = run_lengths(res)
    write_table(d.file("rld.parquet"), _table(rld, rld_schema()))
    d.text("leaderboard.md", document(s) + "\n")
    redraw(Path(d.file(".")))
    return s


# ----------------------------------------------------------------------------- Markdown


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
    lines = ["| task | method | start | runs | stabilised % [95 %] | certified % "
             "| reached 50/90/98/99.9 % | samples to 98 % [95 %] | ERT 98 % "
             "| final gap to C* [95 %] | errors |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in s["leaderboard"]:
        gap = (f"{r['final_gap']:.2e} [{r['final_gap_lo']:.1e}, {r['final_gap_hi']:.1e}]"
               if r["final_gap"] is not None and np.isfinite(r["final_gap"]) else "∞")
        reached = "/".join(f"{round(r[f'reached_{k[11:]}_rate'] * r['runs'])}"
                           for k in TARGET_COLUMNS)
        lines.append(
            f"| {md_cell(r['task'])} | {md_cell(r['method'])} | {md_cell(r['start'])} | "
            f"{r['runs']} | "
            f"{_num(r['stabilised_rate'], True)} [{_num(r['stabilised_lo'], True)}, "
            f"{_num(r['stabilised_hi'], True)}] | {_num(r['certified_rate'], True)} | "
            f"{reached} | "
            f"{_count(r['samples_to_98pct'])} [{_count(r['samples_to_98pct_lo'])}, "
            f"{_count(r['samples_to_98pct_hi'])}] | {_count(r['ert_98pct'])} | {gap} | "
            f"{r['errors']} |")
    return "\n".join(lines)


def samples_cell(r: dict) -> str:
    """"stabilised · median samples to 98 % [95 %] · runs that reached 98 % / runs"."""
    reached = round(r["reached_98pct_rate"] * r["runs"])
    return (f"{100 * r['stabilised_rate']:.0f} % · {_count(r['samples_to_98pct'])} "
            f"[{_count(r['samples_to_98pct_lo'])}, {_count(r['samples_to_98pct_hi'])}] · "
            f"{reached}/{r['runs']}")


def reach_cell(r: dict) -> str:
    """"runs that reached 50 / 90 / 98 % of the available improvement, of runs" and, where
    the row carries it, " · IQM of the final progress [95 %]"."""
    cell = "/".join(str(round(r[f"reached_{q}pct_rate"] * r["runs"])) for q in (50, 90, 98))
    cell += f" of {r['runs']}"
    if r.get("iqm") is not None:
        cell += f" · {r['iqm']:.2f} [{r['iqm_lo']:.2f}, {r['iqm_hi']:.2f}]"
    return cell


def pivot(rows: list[dict], cell: Callable[[dict], str] = samples_cell) -> str:
    """Leaderboard rows as one Markdown table with a column per task, a row per method and
    start, each cell ``cell(row)`` (default :func:`samples_cell`)."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    keys = list(dict.fromkeys((r["method"], r["start"]) for r in rows))
    by = {(r["task"], r["method"], r["start"]): r for r in rows}
    lines = ["| method | start | " + " | ".join(md_cell(t) for t in tasks) + " |",
             "|---|---|" + "---|" * len(tasks)]
    for method, start in keys:
        cells = [cell(by[t, method, start]) if (t, method, start) in by else ""
                 for t in tasks]
        lines.append(f"| {md_cell(method)} | {md_cell(start)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def aggregates_markdown(s: dict) -> str:
    """The aggregates across tasks: IQM of the scores with its interval, and the
    probability that each method improves on each other (row over column)."""
    lines = []
    for start in s["starts"]:
        rows = [a for a in s["aggregates"] if a["start"] == start]
        names = [a["method"] for a in rows]
        lines += [f"start `{start}`: IQM of the final progress (clipped to [−1, 1]) with a "
                  "stratified-bootstrap 95 % interval; P(row > column)", "",
                  "| method | IQM [95 %] | " + " | ".join(md_cell(n) for n in names) + " |",
                  "|---|---|" + "---|" * len(names)]
        for a in rows:
            cells = ["" if o == a["method"] else f"{a['improves_on'][o][0]:.2f}"
                     for o in names]
            lines.append(f"| {md_cell(a['method'])} | {a['iqm']:.3f} [{a['iqm_lo']:.3f}, "
                         f"{a['iqm_hi']:.3f}] | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines).rstrip()


def settings_markdown(s: dict) -> str:
    """Each method's settings on each task (what it ran with)."""
    lines = ["| task | method | settings |", "|---|---|---|"]
    for task, t in s["tasks"].items():
        for method, settings in t["settings"].items():
            text = ", ".join(f"{k}={v}" for k, v in _flat(settings))
            lines.append(f"| {md_cell(task)} | {md_cell(method)} | {md_cell(text)} |")
    return "\n".join(lines)


def _flat(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def errors_markdown(s: dict) -> str:
    """Every failed run's reason, or a line saying there were none."""
    if not s["errors"]:
        return "No run failed."
    lines = ["| task | method | start | seed | run | error |", "|---|---|---|---|---|---|"]
    lines += [f"| {md_cell(e['task'])} | {md_cell(e['method'])} | {e['start']} | {e['seed']} "
              f"| {e['run']} | {md_cell(e['error'])} |" for e in s["errors"]]
    return "\n".join(lines)


def document(s: dict) -> str:
    """``leaderboard.md``: the condition, the references, the leaderboard, the pivot, the
    aggregates, the settings and the errors."""
    c = s["condition"]
    refs = "\n".join(
        f"- {md_cell(t)}: C(K_lin) = {v['c_lin']:.6g}, C* = {v['c_star']:.6g} (available "
        f"improvement {100 * v['available_improvement']:.2f} %), budget {v['budget']:,} "
        f"samples, T = {v['T']}, {len(v['evaluation_states'])} evaluation states, model "
        f"{v['model']['kind']}" for t, v in s["tasks"].items())
    return "\n\n".join([
        f"# Leaderboard, condition `{c['name']}`", refs, "## Runs", markdown(s),
        "## By task (stabilised · samples to 98 % [95 %] · reached 98 %)",
        pivot(s["leaderboard"]), "## Across tasks", aggregates_markdown(s),
        "## Settings", settings_markdown(s), "## Failed runs", errors_markdown(s)])


def sweep_board(summaries: list[dict]) -> str:
    """A sweep's benchmark points (their summaries) as one leaderboard in Markdown, a
    section per condition: each task's references, the counts pooled over the tasks
    (:func:`pooled`), then two tables with a column per task — stabilised · samples to 98 %
    · reached 98 %, and the runs that reached 50 / 90 / 98 % with the IQM of the final
    progress (a unit of one task: that task's).  Each task's C* is its own unit's."""
    by: dict[str, list[dict]] = {}
    for s in summaries:
        by.setdefault(s["condition"]["name"], []).append(s)
    parts = []
    for condition, sums in by.items():
        rows, refs = [], []
        for s in sums:
            iqm = {(a["method"], a["start"]): a for a in s["aggregates"]} \
                if len(s["tasks"]) == 1 else {}
            rows += [{**r, **{k: iqm[r["method"], r["start"]][k] for k in
                              ("iqm", "iqm_lo", "iqm_hi") if (r["method"], r["start"]) in iqm}}
                     for r in s["leaderboard"]]
            refs += [f"{t}: C(K_lin) = {v['c_lin']:.6g}, C* = {v['c_star']:.6g}, "
                     f"{100 * v['available_improvement']:.2f} % available, model "
                     f"{v['model']['kind']}" for t, v in s["tasks"].items()]
        parts += [f"## Condition `{condition}`", "; ".join(refs),
                  "pooled over the tasks: runs stabilised · runs that reached 50 / 90 / 98 % "
                  "of each task's available improvement (of all runs)", pooled(rows),
                  "stabilised · median samples to 98 % [95 %] · runs that reached 98 %",
                  pivot(rows),
                  "runs that reached 50 / 90 / 98 % of the available improvement · IQM of "
                  "the final progress (clipped to [−1, 1]) [95 %, stratified bootstrap]",
                  pivot(rows, reach_cell)]
        by[condition] = rows
    if len(by) > 1:
        parts += ["## The conditions side by side",
                  f"pooled over the tasks of each condition ({'; '.join(_tasks_of(summaries))}):"
                  " runs stabilised · runs that reached 50/90/98 % of each task's available "
                  "improvement, of N runs", side_by_side(by)]
    return "\n\n".join(parts)


def _tasks_of(summaries: list[dict]) -> list[str]:
    out: dict[str, set[str]] = {}
    for s in summaries:
        out.setdefault(s["condition"]["name"], set()).update(s["tasks"])
    return [f"`{c}`: {', '.join(sorted(t))}" for c, t in out.items()]


COUNTED = ("stabilised_rate", "reached_50pct_rate", "reached_90pct_rate",
           "reached_98pct_rate")


def run_counts(rows: list[dict]) -> tuple[list[int], int]:
    """Leaderboard rows pooled: the runs that stabilised and reached 50 / 90 / 98 %
    (:data:`COUNTED`), and the runs (counts, so tasks of different sizes add up)."""
    return ([sum(round(r[k] * r["runs"]) for r in rows) for k in COUNTED],
            sum(r["runs"] for r in rows))


def _counts(rows: list[dict]) -> str:
    (stab, r50, r90, r98), runs = run_counts(rows)
    return f"{stab} · {r50}/{r90}/{r98} of {runs}"


def side_by_side(by: dict[str, list[dict]]) -> str:
    """A table per start: a row per method, a column per condition, each cell the pooled
    counts of :func:`_counts` (``by``: condition -> its leaderboard rows)."""
    starts = list(dict.fromkeys(r["start"] for rows in by.values() for r in rows))
    out = []
    for start in starts:
        methods = list(dict.fromkeys(r["method"] for rows in by.values() for r in rows
                                     if r["start"] == start))
        lines = [f"start `{start}`", "",
                 "| method | " + " | ".join(f"`{c}`" for c in by) + " |",
                 "|---|" + "---|" * len(by)]
        for m in methods:
            cells = []
            for rows in by.values():
                mine = [r for r in rows if (r["method"], r["start"]) == (m, start)]
                cells.append(_counts(mine) if mine else "—")
            lines.append(f"| {md_cell(m)} | " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out)


def pooled(rows: list[dict]) -> str:
    """Leaderboard rows summed over their tasks, a row per method and start: how many runs
    stabilised and reached each target (counts, so tasks of different sizes add up)."""
    keys = list(dict.fromkeys((r["method"], r["start"]) for r in rows))
    lines = ["| method | start | stabilised | reached 50 % | reached 90 % | reached 98 % |",
             "|---|---|---|---|---|---|"]
    for method, start in keys:
        counts, runs = run_counts([r for r in rows
                                   if (r["method"], r["start"]) == (method, start)])
        cells = [f"{c}/{runs}" for c in counts]
        lines.append(f"| {md_cell(method)} | {md_cell(start)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


SWEEP = SweepFace(panel="samples_to_98pct_median", board=sweep_board)
"""A sweep shows its benchmark points as one leaderboard, samples to 98 % on its figures."""


def _count(v) -> str:
    """A sample count as the README writes it: 9,600; 230 k; ∞ (never, or null)."""
    if v is None or not np.isfinite(v):
        return "∞"
    return f"{v:,.0f}" if v < 10_000 else f"{v / 1000:,.0f} k"


def table(s: dict, out) -> str:
    """What ``hybridpg benchmark`` prints: the references, the leaderboard and one line per
    method whose runs failed."""
    head = "; ".join(f"{t}: C(K_lin) = {v['c_lin']:.3f}, C* = {v['c_star']:.3f}, budget "
                     f"{v['budget']:,}" for t, v in s["tasks"].items())
    lines = [f"condition {s['condition']['name']}", head, markdown(s)]
    lines += error_lines(s)
    return "\n".join(lines) + f"\nresults: {out}/"


def error_lines(s: dict) -> list[str]:
    """One line per method with failed runs: how many, and the first reason."""
    by: dict[str, list[dict]] = {}
    for e in s["errors"]:
        by.setdefault(e["method"], []).append(e)
    return [f"{m}: {len(es)} run(s) failed, e.g. {es[0]['task']} {es[0]['start']} seed "
            f"{es[0]['seed']}: {es[0]['error']}" for m, es in by.items()]


# ----------------------------------------------------------------------------- figures


def draw_rld(stem: Path, rows: list[dict], tasks: list[str]) -> list[Path]:
    """Run-length distributions, targets pooled: one panel per task and one for all tasks
    (columns), one row per start; a line per method."""
    from hybridpg_mj.report.figures import plt, save

    starts = list(dict.fromkeys(r["start"] for r in rows))
    cols = [*tasks, "all"] if len(tasks) > 1 else tasks
    fig, axes = plt.subplots(len(starts), len(cols), figsize=(3.6 * len(cols),
                                                               3.2 * len(starts)),
                             squeeze=False, sharey=True)
    for i, start in enumerate(starts):
        for j, task in enumerate(cols):
            ax = axes[i][j]
            for method in dict.fromkeys(r["method"] for r in rows):
                pts = [(r["samples"], r["fraction"]) for r in rows
                       if r["start"] == start and r["method"] == method and r["task"] == task
                       and r["target"] == "all"]
                if pts:
                    x, y = np.array(pts).T
                    ax.step(x, 100 * y, where="post", label=method)
            ax.set_xscale("log")
            ax.set_title(f"{task} · {start}", fontsize=9)
            ax.grid(alpha=0.3)
            if i == len(starts) - 1:
                ax.set_xlabel("samples (transitions)")
        axes[i][0].set_ylabel("(run, target) pairs reached (%)")
    axes[0][-1].legend(fontsize=7)
    fig.suptitle("run-length distributions over the targets "
                 + ", ".join(f"{100 * q:g} %" for q in st.TARGETS), fontsize=10)
    fig.tight_layout()
    return save(fig, stem)


def draw_progress(stem: Path, curve: dict, tasks: list[str], grid: np.ndarray) -> list[Path]:
    """Each task's median progress against samples with the interquartile band over its
    runs, one panel per task (columns) and start (rows)."""
    from hybridpg_mj.report.figures import plt, save

    task, start, method = (np.asarray(curve[k]) for k in ("task", "start", "method"))
    key = np.char.add(np.char.add(np.asarray(curve["seed"]).astype(str), "/"),
                      np.asarray(curve["run"]).astype(str))
    samples, prog = np.asarray(curve["samples"]), np.asarray(curve["progress"], dtype=float)
    starts = list(dict.fromkeys(start))
    fig, axes = plt.subplots(len(starts), len(tasks), figsize=(3.8 * len(tasks),
                                                                3.2 * len(starts)),
                             squeeze=False, sharey=True)
    for i, s in enumerate(starts):
        for j, t in enumerate(tasks):
            ax = axes[i][j]
            for m in dict.fromkeys(method):
                sel = (task == t) & (start == s) & (method == m)
                runs = [np.flatnonzero(sel & (key == k)) for k in dict.fromkeys(key[sel])]
                if not runs:
                    continue
                at = np.array([st.at_samples(samples[r], prog[r], grid) for r in runs])
                lo, med, hi = np.nanpercentile(np.clip(at, -1, 1), [25, 50, 75], axis=0)
                line, = ax.plot(grid, 100 * med, label=m)
                ax.fill_between(grid, 100 * lo, 100 * hi, color=line.get_color(), alpha=0.15)
            ax.set_xscale("log")
            ax.set_ylim(-100, 105)
            ax.set_title(f"{t} · {s}", fontsize=9)
            ax.grid(alpha=0.3)
            if i == len(starts) - 1:
                ax.set_xlabel("samples (transitions)")
        axes[i][0].set_ylabel("progress to C* (%)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, stem)


def redraw(d: Path, traces: bool = False) -> list[Path]:
    """``hybridpg plot DIR``: the figures from ``rld.parquet``, ``curves.parquet`` and the
    summary."""
    import pyarrow.parquet as pq

    from hybridpg_mj.files.tables import read_parquet

    d = Path(d)
    s = own_json(d / "summary.json")
    tasks = list(s["tasks"])
    out = draw_rld(d / "rld", read_parquet(d / "rld.parquet"), tasks)
    curve = pq.read_table(own_file(d / "curves.parquet")).to_pydict()
    grid = np.asarray(sorted({r["samples"] for r in read_parquet(d / "rld.parquet")}))
    return out + draw_progress(d / "progress", curve, tasks, grid)
