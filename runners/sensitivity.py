"""Sensitivity maps: hybrid vs model-free over (η, r) per estimator, and over J and T.

    python runners/sensitivity.py [--out results/sensitivity] [--figures DIR] [--plan]
                                  [--backend local|ray] [--workers N] [--ray-address ADDR]

Thin over ``hybridpg sweep runners/sensitivity.toml --out OUT --resume`` (so a killed run
continues where it stopped), then draws the maps from ``OUT/summary.json`` into ``--figures``
(default ``OUT/figures``).  The sweep is 48 units (21 cart-pole, 27 synthetic), about 10
minutes on 2 idle cores; ``--plan`` prints them and exits.  Other flags go to ``hybridpg sweep``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

try:  # the project and its dependencies (the README's set-up); --help needs neither
    from hybridpg_mj.cli import main as hybridpg
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

SWEEP = Path(__file__).resolve().with_name("sensitivity.toml")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results") / "sensitivity")
    parser.add_argument("--figures", type=Path, default=None,
                        help="where the PNG maps go (default: OUT/figures)")
    parser.add_argument("--sweep", type=Path, default=SWEEP, help="the sweep file")
    parser.add_argument("--plan", action="store_true", help="print the units and exit")
    args, rest = parser.parse_known_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    if args.plan:
        return hybridpg(["sweep", str(args.sweep), "--print-plan"])
    status = hybridpg(["sweep", str(args.sweep), "--out", str(args.out), "--resume", *rest])
    if status != 0:
        return status
    from hybridpg_mj.report.sweep import sensitivity_maps

    for path in sensitivity_maps(args.out, args.figures or args.out / "figures"):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
