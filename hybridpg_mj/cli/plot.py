"""``hybridpg plot DIR``: redraw the figures of a finished results directory from its files."""

from __future__ import annotations

import argparse
from pathlib import Path

from hybridpg_mj.cli import flags


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    p.add_argument("dir", type=Path, metavar="DIR",
                   help="a directory written by pendulum, synthetic, landscape or sweep "
                        "(a sweep: one figure per grid axis in DIR/figures/)")
    p.add_argument("--traces", action="store_true",
                   help="pendulum: draw every run's learning curve too")
    p.add_argument("--partial", action="store_true",
                   help="a sweep, finished or not (also while it runs): print the leaderboard "
                        "of its finished units; writes nothing")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    """Redraw from ``config.json``, ``summary.json`` and the Parquet tables only; a sweep
    directory (``manifest.json`` of kind ``sweep``) from its ``summary.parquet``."""
    from hybridpg_mj import report
    from hybridpg_mj.errors import InputError
    from hybridpg_mj.files.fs import read_own_json
    from hybridpg_mj.files.outdir import add_to_marker, updating

    d = Path(args.dir)
    if args.partial:
        if not _is_sweep(d):
            raise InputError(f"{d}: --partial reads a sweep directory (with manifest.json)")
        from hybridpg_mj.report import sweep

        print(sweep.partial_leaderboard(d))
        return 0
    if _is_sweep(d):
        from hybridpg_mj.report import sweep

        with updating(d) as root:  # the sweep's lock and marker, as for a run's directory
            try:
                paths = sweep.redraw(root)
            except InputError:
                raise
            except (OSError, ValueError, KeyError, TypeError, IndexError,
                    AttributeError) as err:  # pyarrow's errors are ValueErrors and OSErrors
                raise InputError(f"{d}: cannot redraw from its files ({type(err).__name__}: "
                                 f"{' '.join(str(err).split())[:200]})") from None
        print("\n".join(str(p) for p in paths))
        return 0
    config = read_own_json(d / "config.json")
    kind = config.get("experiment") if isinstance(config, dict) else None
    if kind is None:
        raise InputError(f"{d} is not a results directory (no readable config.json)")
    from hybridpg_mj.experiments import EXPERIMENTS

    module = report.load(kind) if isinstance(kind, str) and kind in EXPERIMENTS else None
    if module is None or not hasattr(module, "redraw"):
        raise InputError(f"{d}: plot knows pendulum, synthetic, landscape and benchmark results, "
                         f"not {kind!r}")
    with updating(d) as root:
        try:
            paths = module.redraw(root, traces=args.traces)
        except InputError:
            raise
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as err:
            raise InputError(f"{d}: cannot redraw from its files ({type(err).__name__}: "
                             f"{' '.join(str(err).split())[:200]})") from None
        add_to_marker(root, [str(Path(p).relative_to(root)) for p in paths])
    print("\n".join(str(p) for p in paths))
    return 0


def _is_sweep(d: Path) -> bool:
    from hybridpg_mj.files.fs import read_own_json

    manifest = read_own_json(d / "manifest.json")
    return isinstance(manifest, dict) and manifest.get("kind") == "sweep"
