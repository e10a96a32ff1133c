"""Figures 1, 2 and 5: the cost landscapes of the paper's Examples 1 and 2.

    python runners/fig1_fig2_landscapes.py --out results/landscapes [--quick]

Writes ``OUT/example1/`` and ``OUT/example2/`` (``summary.json``, ``details.json``, PNGs)
and prints each summary.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hybridpg_mj.experiments.landscape import write_landscape


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="coarse grids, short horizons")
    args = parser.parse_args(argv)
    for example in (1, 2):
        start = time.perf_counter()
        summary = write_landscape(example, args.out / f"example{example}", quick=args.quick)
        elapsed = time.perf_counter() - start
        print(f"example {example} ({elapsed:.1f} s): {json.dumps(summary)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
