"""Figures 1, 2 and 5: the cost landscapes of the paper's Examples 1 and 2, headless.

    python runners/fig1_fig2_landscapes.py [--out results/landscapes] [--quick] [--rerun]

Thin over ``hybridpg landscape``: writes ``OUT/example1/`` and ``OUT/example2/``.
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/landscapes"))
    parser.add_argument("--quick", action="store_true", help="coarse grids, short horizons")
    parser.add_argument("--force", action="store_true")
    parser.add_argument("--rerun", action="store_true")
    args = parser.parse_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    flags = [f for f, on in (("--quick", args.quick), ("--force", args.force),
                             ("--rerun", args.rerun)) if on]
    for example in (1, 2):
        code = hybridpg(["landscape", "--example", str(example),
                         "--out", str(args.out / f"example{example}"), *flags])
        if code:
            return code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
