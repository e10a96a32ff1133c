"""``hybridpg sweep FILE.toml --out DIR``: the flags of a sweep (see
:mod:`hybridpg_mj.jobs.sweep` for the file and the directory)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hybridpg_mj.cli import flags
from hybridpg_mj.errors import InputError


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    p.add_argument("file", type=Path, metavar="FILE", help="the sweep file (TOML; docs/sweeps.md)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="sweep directory (default: results/sweep-<file name>)")
    p.add_argument("--print-plan", action="store_true",
                   help="list the units and their sample budgets, and exit")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: run only the units without a file")
    p.add_argument("--force", action="store_true",
                   help="replace --out if it holds a sweep this tool wrote")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="where the units run: local processes or threads, or Ray")
    p.add_argument("--workers", type=flags.int_in(1, 4096), metavar="N", default=None,
                   help="units run at once (default: the machine's cores; Ray: the "
                        "cluster's CPUs)")
    p.add_argument("--local-pool", choices=("process", "thread"), default="process",
                   help="local backend: worker processes (default, measured faster) or "
                        "threads")
    p.add_argument("--unit-threads", type=flags.int_in(1, 4096), metavar="N", default=None,
                   help="rollout threads of a unit whose config leaves threads unset "
                        "(default: cores / workers locally, 1 on Ray)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="join this Ray cluster (default: start a local Ray instance)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--no-cache", action="store_true",
                   help="units compute their reference optima afresh (no user cache)")
    p.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    from hybridpg_mj import experiments
    from hybridpg_mj.experiments.protocol import identifier
    from hybridpg_mj.files.sweepdir import SweepDir
    from hybridpg_mj.jobs import backends
    from hybridpg_mj.jobs.progress import UnitProgress
    from hybridpg_mj.jobs.sweep import format_plan, load_plan
    from hybridpg_mj.report.sweep import table

    plan = load_plan(args.file)
    if args.print_plan:
        print(format_plan(plan))
        return 0
    if args.backend == "ray":
        backends.require_ray()
    elif args.ray_address is not None:
        raise InputError("--ray-address needs --backend ray")
    out = args.out or Path("results") / identifier(f"sweep-{args.file.stem}",
                                                   "the default output name (use --out)")
    d = SweepDir(out, plan, args.resume, args.force, tabulates=experiments.sweep_rows)
    try:
        todo = [u for u in plan.units if u.id not in d.done]
        if not args.quiet and d.done:
            print(f"resuming {d.out}: {len(d.done)} of {len(plan.units)} units done, "
                  f"{len(todo)} to run", file=sys.stderr)
        backend = backends.make_backend(args.backend, args.workers, args.local_pool,
                                        args.unit_threads, args.ray_address,
                                        cache=not args.no_cache)
        progress = UnitProgress(len(plan.units), len(d.done), args.quiet,
                                f"sweep {args.file.stem}")
        t0 = time.perf_counter()
        try:
            for unit, result in backend.run(todo):
                d.record(unit, result)
                progress.update(result["timing"]["samples"]
                                + (result["timing"]["eval_samples"] or 0))
        finally:
            progress.close()
        wall = time.perf_counter() - t0
        ran = [d.done[u.id]["timing"] for u in todo]
        summary = d.finish({
            "backend": args.backend, **backend.describe(), "wall_s": wall,
            "units_run": len(todo), "units_skipped": len(plan.units) - len(todo),
            "samples": sum(t["samples"] for t in ran),
            "eval_samples": sum(t["eval_samples"] or 0 for t in ran),
            "unit_wall_s_sum": sum(t["wall_s"] for t in ran)}, experiments.sweep_rows)
    finally:
        d.close()
    if not args.quiet:
        print(table(summary))
        print(f"sweep: {d.out}/summary.json ({len(todo)} units run, "
              f"{len(plan.units) - len(todo)} resumed, {wall:.1f} s)")
    failed = [p for p in summary["points"] if p["error"] is not None]
    for p in failed:
        print(f"hybridpg: unit {p['unit']} ({p['name']}) failed: {p['error']}",
              file=sys.stderr)
    if failed:
        print(f"hybridpg: {len(failed)} of {len(plan.units)} units failed (exit status 3)",
              file=sys.stderr)
    return FAILED_UNITS if failed else 0


FAILED_UNITS = 3
"""The exit status of a sweep that finished with failed units (their reasons in
``summary.json`` and on stderr)."""
