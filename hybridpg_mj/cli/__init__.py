"""The ``hybridpg`` command line: flags only.

Each subcommand is named here with its one-line help and the ``"module:function"`` that adds
its flags; only the subcommand being run is imported (``hybridpg --version`` and ``hybridpg
pendulum --help`` load no simulator, plotting or recording library they do not need).  Bad
input prints one line ``hybridpg: error: ...`` on stderr and exits with status 2; nothing is
written.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

from hybridpg_mj.cli.flags import HelpFormatter, Parser
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments import EXPERIMENTS, entry
from hybridpg_mj.registry import load

TOOLS: dict[str, tuple[str, str]] = {
    "linearize": ("hybridpg_mj.cli.tools:register_linearize",
                  "(A, B) by finite differences, and the LQR gain"),
    "cost": ("hybridpg_mj.cli.tools:register_cost", "closed-loop cost of one gain u = -K x"),
    "plants": ("hybridpg_mj.cli.tools:register_plants",
               "the registered plants and their task cards"),
    "bench": ("hybridpg_mj.cli.tools:register_bench",
              "engine vs open-loop vs Python-loop env-steps/s"),
    "methods": ("hybridpg_mj.cli.methods:register",
                "the registered search methods and their settings"),
}
AFTER: dict[str, tuple[str, str]] = {
    "sweep": ("hybridpg_mj.cli.sweep:register",
              "grids of experiments as resumable units (local or Ray)"),
    "plot": ("hybridpg_mj.cli.plot:register",
             "redraw the figures of a finished results directory"),
}
def commands() -> dict[str, tuple[str, str]]:
    """Subcommand -> (``"module:function"`` that adds its parser, one-line help): the tools,
    every registered experiment (read now, so an entry registered at run time is a
    command), then the sweep and the plot."""
    return {**TOOLS,
            **{name: ("hybridpg_mj.cli.experiments:register", entry(name).help)
               for name in EXPERIMENTS},
            **AFTER}


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names (its first word that is not an option), or None."""
    for word in argv:
        if not word.startswith("-"):
            return word if word in commands() else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> Parser:
    """The parser, with the full flags of the subcommand ``argv`` names (every subcommand's
    when ``argv`` is None: for documentation and tests)."""
    from hybridpg_mj import __version__

    parser = Parser(prog="hybridpg", formatter_class=HelpFormatter,
                    description="A MuJoCo benchmark of LQR warm starts for model-free policy "
                                "search (Qu, Yu, Low & Wierman 2020).",
                    epilog="`hybridpg COMMAND --help` shows a command's flags.")
    parser.add_argument("--version", action="version", version=f"hybridpg {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    wanted = _command_of(argv) if argv is not None else None
    for name, (target, help) in commands().items():
        if argv is None or name == wanted:
            load(target)(sub, name, help)
        else:
            sub.add_parser(name, help=help, add_help=False)
    return parser


def _warnings_notice(warnings: list[str]) -> None:
    if warnings:
        print(f"hybridpg: notice: MuJoCo warned {len(warnings)} times (e.g. "
              f"{warnings[0].split('.')[0]!r}): simulations of failing gains, each counted as "
              f"diverged", file=sys.stderr)


def _interrupted(err: BaseException) -> int:
    """One line for Ctrl-C (130) or SIGTERM (143); exit status 0 when the run's results
    were already in place (the signal came after the last swap)."""
    from hybridpg_mj.interrupts import Terminated

    what = "terminated" if isinstance(err, Terminated) else "interrupted"
    outdir = sys.modules.get("hybridpg_mj.files.outdir")
    written = list(outdir.COMMITTED) if outdir is not None else []
    if written:
        print(f"hybridpg: {what} after the results were written to {written[-1]}",
              file=sys.stderr)
        return 0
    print(f"hybridpg: {what}", file=sys.stderr)
    return 143 if isinstance(err, Terminated) else 130


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hybridpg`` (through :mod:`hybridpg_mj.__main__`); returns the exit
    status.  Ctrl-C: one line, 130; SIGTERM: one line, 143; either way the results directory
    being written is removed and the lock on ``--out`` released."""
    from hybridpg_mj.interrupts import Terminated, deferred, report_interrupt, sigterm_raises

    argv = list(sys.argv[1:] if argv is None else argv)
    outdir = sys.modules.get("hybridpg_mj.files.outdir")
    if outdir is not None:  # an earlier call in this process (tests) put results in place
        outdir.COMMITTED.clear()
    try:
        with sigterm_raises():
            try:
                with deferred():  # the subcommand's modules load whole or not at all
                    parser = build_parser(argv)
                args = parser.parse_args(argv)
                if args.command is None:  # `hybridpg` alone: what it can do
                    parser.print_help()
                    return 0
                from hybridpg_mj.plants.mujoco_plant import collected_warnings

                with collected_warnings() as warnings:
                    try:
                        return int(args.func(args) or 0)
                    finally:
                        _warnings_notice(warnings)
            finally:  # a run that failed between its check of --out and its write
                outdir = sys.modules.get("hybridpg_mj.files.outdir")  # only if it wrote
                if outdir is not None:
                    outdir.release_out_locks()
    except InputError as err:
        message = " ".join(str(err).split())
        print(f"hybridpg: error: {message}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Terminated) as err:
        return _interrupted(err)
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as err:  # e.g. the disk filled up while writing results
        print(f"hybridpg: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
    except ImportError as err:  # a C extension's import cut short by Ctrl-C or SIGTERM
        return report_interrupt(err)


if __name__ == "__main__":
    sys.exit(main())
