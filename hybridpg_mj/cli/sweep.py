"""``hybridpg sweep FILE.toml --out DIR``: the flags of a sweep (see
:mod:`hybridpg_mj.jobs.sweep` for the file and the directory)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hybridpg_mj.cli import flags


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
    from hybridpg_mj.experiments.protocol import identifier
    from hybridpg_mj.jobs.sweep import format_plan, load_plan, run_sweep
    from hybridpg_mj.report.sweep import table

    plan = load_plan(args.file)
    if args.print_plan:
        print(format_plan(plan))
        return 0
    out = args.out or Path("results") / identifier(f"sweep-{args.file.stem}",
                                                   "the default output name (use --out)")
    done = run_sweep(plan, out, resume=args.resume, force=args.force, backend=args.backend,
                     workers=args.workers, local_pool=args.local_pool,
                     unit_threads=args.unit_threads, ray_address=args.ray_address,
                     cache=not args.no_cache, quiet=args.quiet)
    if not args.quiet:
        print(table(done.summary))
        print(f"sweep: {done.out}/summary.json ({done.ran} units run, "
              f"{done.resumed} resumed, {done.wall_s:.1f} s)")
    if done.mujoco_warnings:
        print(f"hybridpg: notice: MuJoCo warned {done.mujoco_warnings} times in the units' "
              f"workers: simulations of failing gains, each counted as diverged",
              file=sys.stderr)
    for p in done.failed:
        print(f"hybridpg: unit {p['unit']} ({p['name']}) failed: {p['error']}",
              file=sys.stderr)
    if done.failed:
        print(f"hybridpg: {len(done.failed)} of {len(plan.units)} units failed (exit status "
              f"3)", file=sys.stderr)
    return FAILED_UNITS if done.failed else 0


FAILED_UNITS = 3
"""The exit status of a sweep that finished with failed units (their reasons in
``summary.json`` and on stderr)."""
