"""The ``hybridpg`` command line.

Subcommands: ``linearize``, ``cost``, ``bench`` (core engine), ``pendulum`` (Figure 4),
``synthetic`` (Figure 3), ``landscape`` (Figures 1, 2, 5).  Bad input prints one line
``hybridpg: error: ...`` on stderr and exits with status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import dumps
from hybridpg_mj.plants import DEFAULT_PLANT, PLANTS, make_plant

PAPER_X0 = [0.8, 0.8, 0.2, 0.2]


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        raise InputError(message)


def parse_matrix(text: str, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Parse a JSON array of the given shape with finite entries."""
    try:
        value = np.asarray(json.loads(text), dtype=float)
    except (json.JSONDecodeError, ValueError, TypeError):
        raise InputError(f"{name} is not a JSON array of numbers: {text!r}") from None
    if value.shape != shape:
        raise InputError(f"{name} must have shape {list(shape)}, got {list(value.shape)}")
    if not np.all(np.isfinite(value)):
        raise InputError(f"{name} has non-finite entries")
    return value


def _weights(args: argparse.Namespace, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    from hybridpg_mj.control import check_weights

    q = parse_matrix(args.q, "--q", (n,)) if args.q else np.ones(n)
    r = parse_matrix(args.r, "--r", (p,)) if args.r else np.ones(p)
    return check_weights(np.diag(q), np.diag(r), n, p)


def _plant(args: argparse.Namespace):
    """The plant of ``--plant``, with ``--mjcf`` for a MuJoCo plant."""
    if args.mjcf is None:
        return make_plant(args.plant)
    if args.plant != "cartpole":
        raise InputError(f"--mjcf applies to MuJoCo plants only, not to {args.plant!r}")
    return make_plant(args.plant, path=args.mjcf)


MAX_T = 1_000_000
MAX_THREADS = 256


def _horizon(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_T:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_T}, got {value}")
    return value


def _threads(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_THREADS:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_THREADS}, got {value}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def cmd_linearize(args: argparse.Namespace) -> int:
    from hybridpg_mj.control import linearize, lqr

    plant = _plant(args)
    Q, R = _weights(args, plant.n, plant.p)
    A, B = linearize(plant)
    sol = lqr(A, B, Q, R)
    out = {"plant": plant.name, "dt": plant.dt, "A": A, "B": B, "K_lin": sol.K, "P": sol.P,
           "spectral_radius": sol.spectral_radius}
    print(dumps(out, indent=None if args.json else 2))
    return 0


def cmd_cost(args: argparse.Namespace) -> int:
    from hybridpg_mj.rollout import evaluate

    plant = _plant(args)
    K = parse_matrix(args.K, "--K", (plant.p, plant.n))
    x0 = parse_matrix(args.x0, "--x0", (plant.n,)) if args.x0 else np.array(PAPER_X0)
    Q, R = _weights(args, plant.n, plant.p)
    res = evaluate(plant, K, x0, args.T, Q, R)
    cost = float(res.costs[0])
    out = {"cost": cost if res.stabilised[0] else None, "stabilised": bool(res.stabilised[0])}
    print(dumps(out))
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from hybridpg_mj.bench import run_bench

    plant = make_plant("cartpole")
    out = run_bench(plant, batch=args.batch, steps=args.steps, threads=args.threads)
    if args.json:
        print(dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:>26}: {value:,.3f}" if isinstance(value, float) else f"{key:>26}: {value}")
    return 0


def _add_plant(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", default=DEFAULT_PLANT, help=f"one of: {', '.join(PLANTS)}")
    p.add_argument("--mjcf", default=None, help="MJCF file for a MuJoCo plant (default: shipped)")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="hybridpg", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("linearize", help="(A, B) by finite differences, and the LQR gain")
    _add_plant(p)
    p.add_argument("--q", help="diagonal of Q as a JSON list (default: ones)")
    p.add_argument("--r", help="diagonal of R as a JSON list (default: ones)")
    p.add_argument("--json", action="store_true", help="one-line JSON")
    p.set_defaults(func=cmd_linearize)

    p = sub.add_parser("cost", help="closed-loop cost of one gain u = -K x")
    _add_plant(p)
    p.add_argument("--K", required=True, help="gain as a JSON nested list, shape (p, n)")
    p.add_argument("--x0", help=f"initial state as a JSON list (default {PAPER_X0})")
    p.add_argument("--T", type=_horizon, default=2000, help=f"horizon in steps (<= {MAX_T})")
    p.add_argument("--q", help="diagonal of Q as a JSON list (default: ones)")
    p.add_argument("--r", help="diagonal of R as a JSON list (default: ones)")
    p.add_argument("--json", action="store_true", help="JSON output (the only format)")
    p.set_defaults(func=cmd_cost)

    p = sub.add_parser("bench", help="engine vs open-loop vs Python-loop env-steps/s")
    p.add_argument("--batch", type=_positive_int, default=512)
    p.add_argument("--steps", type=_positive_int, default=1000)
    p.add_argument("--threads", type=_threads, default=2, help=f"<= {MAX_THREADS}")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)

    for register in _experiment_commands():
        register(sub)
    return parser


def _experiment_commands():
    """Registration functions of the experiment subcommands (each adds its own parser)."""
    from hybridpg_mj.experiments import cli_commands

    return cli_commands()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hybridpg`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except InputError as err:
        message = " ".join(str(err).split())
        print(f"hybridpg: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hybridpg: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as err:  # e.g. the disk filled up while writing results
        print(f"hybridpg: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
