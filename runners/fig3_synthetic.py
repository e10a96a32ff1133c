"""Figure 3: the synthetic experiments (Section 4.1), hybrid vs model-free over ℓ, headless.

    python runners/fig3_synthetic.py [--out results/synthetic-PRESET] [--preset paper] [--quick]
                                     [--force] [--theory] [--rerun]

Thin over ``hybridpg synthetic``.  ``--quick`` is 5 systems per ℓ and 60 iterations.
``--theory`` also writes ``OUT/theory/threshold.json``: Theorem 1's bound on ℓ against the
measured threshold.
"""

from __future__ import annotations

import argparse

try:  # the project and its dependencies (the README's set-up); --help needs neither
    from hybridpg_mj.cli import main as hybridpg
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

QUICK_RUNS, QUICK_ITERATIONS = 5, 60


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_RUNS} systems per ℓ, {QUICK_ITERATIONS} iterations")
    args, rest = parser.parse_known_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    quick = ["--runs", str(QUICK_RUNS), "--iterations", str(QUICK_ITERATIONS)] if args.quick \
        else []
    return hybridpg(["synthetic", *quick, *rest])


if __name__ == "__main__":
    raise SystemExit(main())
