"""The experiment subcommands (``hybridpg pendulum``, ``synthetic``, ``mismatch``,
``landscape``): one generic path from flags to a results directory.

Every flag is derived from the experiment's SPEC: the config flags, the shortcuts (typed by
the config fields they set), the recording flags if it is recordable, its companion's flag.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hybridpg_mj.cli import flags


def register(sub, name: str, help: str) -> None:
    """Add the subcommand of experiment ``name`` (imports its module)."""
    from hybridpg_mj import experiments

    exp = experiments.load(name)
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    flags.add_config_flags(p, list(exp.presets))
    default = exp.presets["default"]()
    if exp.shortcuts:
        g = p.add_argument_group("shortcuts (each sets one config key)")
        for s in exp.shortcuts:
            flags.add_shortcut(g, s, exp.config_type, default)
    if exp.companion is not None:
        p.add_argument(exp.companion.flag, dest="companion", action="store_true",
                       help=exp.companion.help)
    g = p.add_argument_group("output")
    g.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help=f"results directory (default: results/{exp.out_name(default)} for "
                        f"the default config)")
    g.add_argument("--force", action="store_true",
                   help="replace --out if it holds results this tool wrote")
    g.add_argument("--quiet", action="store_true", help="no progress, no table")
    g.add_argument("--no-cache", action="store_true",
                   help="compute the reference optimum K* afresh, without the user's cache "
                        "(~/.cache/hybridpg_mj; HYBRIDPG_CACHE_DIR to move it)")
    if experiments.entry(name).recorder is not None:
        flags.add_rerun_flags(p)
    p.set_defaults(func=lambda args: cmd_experiment(name, args))


def shortcut_values(exp, args: argparse.Namespace) -> dict:
    """Dotted config key -> the value its shortcut flag was given (None: not given)."""
    return {s.key: getattr(args, flags.dest(s.flag)) for s in exp.shortcuts}


def cmd_experiment(name: str, args: argparse.Namespace) -> int:
    from hybridpg_mj.interrupts import deferred

    with deferred():  # a signal during these imports is delivered after them
        from hybridpg_mj import experiments, report
        from hybridpg_mj.experiments.protocol import (
            config_document,
            default_out,
            resolve_config,
        )
        from hybridpg_mj.jobs.progress import Progress
        from hybridpg_mj.jobs.run import run_experiment
        from hybridpg_mj.jsonio import dumps

    exp = experiments.load(name)
    shortcuts = shortcut_values(exp, args)
    config = resolve_config(exp, args.preset, args.config, shortcuts, args.set)
    if args.print_config:
        print(dumps(config_document(exp, config), indent=2))
        return 0
    out = args.out or default_out(exp, config)
    total = exp.iterations(config)
    progress = Progress(total, args.quiet or total == 0, f"{exp.name} {config.preset}")

    def show_url(url: str) -> None:
        if not args.quiet:
            print(f"rerun web viewer: {url}", flush=True)

    recordable = experiments.entry(name).recorder is not None
    try:
        outcome = run_experiment(exp, config, out, force=args.force, progress=progress,
                                 recording=flags.recording(args) if recordable else None,
                                 companion=bool(getattr(args, "companion", False)),
                                 shortcuts=shortcuts, on_web_url=show_url,
                                 cache=not args.no_cache)
    finally:
        progress.close()
    if not args.quiet:
        print(report.load(name).table(outcome.summary, out))
        if outcome.companion is not None:
            print(report.module(exp.companion.report).table(outcome.companion, out))
    failed = exp.failed_runs(outcome.summary) if exp.failed_runs is not None else 0
    if failed:
        import sys

        from hybridpg_mj.experiments.protocol import FAILED_RUNS

        print(f"hybridpg {name}: {failed} run(s) failed, their reasons recorded in {out}/ "
              f"(exit status {FAILED_RUNS})", file=sys.stderr)
        return FAILED_RUNS
    return 0
