"""Figure 4: hybrid vs model-free policy search on the cart-pole, headless.

    python runners/fig4_pendulum.py [--plant cartpole] [--preset default] [--out DIR]
                                    [--quick] [--rerun] [--force]

Thin over ``hybridpg pendulum`` (same library code).  ``--quick`` is 3 runs per method
and 10 iterations, for tests and a first look.
"""

from __future__ import annotations

import argparse

try:  # the project and its dependencies (the README's set-up); --help needs neither
    from hybridpg_mj.cli import main as hybridpg
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 runs, 10 iterations")
    args, rest = parser.parse_known_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    quick = ["--runs", "3", "--iterations", "10"] if args.quick else []
    return hybridpg(["pendulum", *quick, *rest])


if __name__ == "__main__":
    raise SystemExit(main())
