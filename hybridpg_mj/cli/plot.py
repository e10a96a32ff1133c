"""``hybridpg plot DIR``: redraw the figures of a finished results directory from its files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hybridpg_mj.cli import flags


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    p.add_argument("dir", type=Path, metavar="DIR",
                   help="a directory written by pendulum, synthetic, landscape or sweep "
                        "(a sweep: one figure per grid axis in DIR/figures/)")
    p.add_argument("--traces", action="store_true",
                   help="pendulum: draw every run's learning curve too")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    """Redraw from ``config.json``, ``summary.json`` and the Parquet tables only; a sweep
    directory (``manifest.json`` of kind ``sweep``) from its ``summary.parquet``."""
    from hybridpg_mj import report
    from hybridpg_mj.errors import InputError

    d = Path(args.dir)
    if _is_sweep(d):
        from hybridpg_mj.report import sweep

        paths = sweep.redraw(d)
        print("\n".join(str(p) for p in paths))
        return 0
    try:
        kind = json.loads((d / "config.json").read_text()).get("experiment")
    except (OSError, ValueError, AttributeError):
        raise InputError(f"{d} is not a results directory (no readable config.json)") from None
    module = report.load(kind) if kind in report.REPORTS else None
    if module is None or not hasattr(module, "redraw"):
        raise InputError(f"{d}: plot knows pendulum, synthetic and landscape results, "
                         f"not {kind!r}")
    from hybridpg_mj.files.outdir import updating

    with updating(d):
        try:
            paths = module.redraw(d, traces=args.traces)
        except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as err:
            raise InputError(f"{d}: cannot redraw from its files ({type(err).__name__}: "
                             f"{' '.join(str(err).split())[:200]})") from None
    print("\n".join(str(p) for p in paths))
    return 0


def _is_sweep(d: Path) -> bool:
    try:
        manifest = json.loads((d / "manifest.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(manifest, dict) and manifest.get("kind") == "sweep"
