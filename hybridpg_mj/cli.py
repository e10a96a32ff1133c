"""The ``hybridpg`` command line.

Subcommands: ``linearize``, ``cost``, ``plants`` (task cards), ``bench`` (core engine),
``pendulum`` (Figure 4), ``mismatch`` (wrong models), ``synthetic`` (Figure 3),
``landscape`` (Figures 1, 2, 5).  Bad input prints one line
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
from hybridpg_mj.plants.mujoco_plant import collected_warnings

PAPER_X0 = [0.8, 0.8, 0.2, 0.2]


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        raise InputError(message)


def parse_matrix(text: str, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Parse a JSON array of the given shape with finite entries (numbers only: strings,
    booleans and nulls are refused, not converted)."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise InputError(f"{name} is not a JSON array of numbers: {text!r}") from None

    def numbers_only(v) -> bool:
        if isinstance(v, list):
            return all(numbers_only(e) for e in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not numbers_only(data):
        raise InputError(f"{name} must hold numbers only (no strings, booleans or null): "
                         f"{text!r}")
    try:
        value = np.asarray(data, dtype=float)
    except (ValueError, TypeError):
        raise InputError(f"{name} is not a rectangular JSON array of numbers: {text!r}"
                         ) from None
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


def _card(args: argparse.Namespace):
    from hybridpg_mj.plants import task, user_card

    return user_card(args.model) if args.model else task(args.plant)


def _plant(args: argparse.Namespace):
    """The plant of ``--plant`` (``--mjcf``: another file with the card's joint names) or
    of ``--model`` (any MJCF file); its notices go to stderr, one line each."""
    from hybridpg_mj.plants import make_model_plant

    if args.model is not None:
        if args.mjcf is not None:
            raise InputError("--model and --mjcf are exclusive (--model takes any MJCF file)")
        plant = make_model_plant(args.model, integrator=args.integrator)
    elif args.mjcf is None:
        plant = make_plant(args.plant, integrator=args.integrator)
    elif _card(args).source is None:
        raise InputError(f"--mjcf applies to MuJoCo plants only, not to {args.plant!r}")
    else:
        plant = make_plant(args.plant, path=args.mjcf, integrator=args.integrator)
    for notice in plant.notices:
        print(f"hybridpg: notice: {notice}", file=sys.stderr)
    return plant


MAX_T = 1_000_000
MAX_THREADS = 256


def _horizon(text: str) -> int:
    value = _positive_int(text)
    if value > MAX_T:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_T}, got {value}")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be finite and > 0 seconds, got {text}")
    return value


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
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
    if args.describe:
        out["state"], out["input"] = plant.state_names(), plant.input_names()
        out["equilibrium"] = {k: v for k, v in plant.describe().items()
                              if k in ("qpos_eq", "ctrl_eq", "input_limits", "integrator")}
    print(dumps(out, indent=None if args.json else 2))
    return 0


def cmd_cost(args: argparse.Namespace) -> int:
    from hybridpg_mj.control import linearize
    from hybridpg_mj.plants.tasks import default_x0
    from hybridpg_mj.verdict import VerdictConfig, fixed_windows, judge, plant_local_model

    plant = _plant(args)
    card = _card(args)
    K = parse_matrix(args.K, "--K", (plant.p, plant.n))
    x0 = (parse_matrix(args.x0, "--x0", (plant.n,)) if args.x0
          else np.array(card.x0 if card.x0 is not None else default_x0(plant)))
    if not np.linalg.norm(x0) > 0:
        raise InputError("--x0 must not be the equilibrium (all zeros)")
    Q, R = _weights(args, plant.n, plant.p)
    horizon = (args.T * plant.dt if args.T is not None
               else args.horizon if args.horizon is not None else card.horizon_s)
    if args.T is not None and args.T * plant.dt > MAX_T * plant.dt:
        raise InputError(f"--T must be <= {MAX_T}")
    max_horizon = max(args.max_horizon, horizon)
    if max_horizon / plant.dt > MAX_T:
        raise InputError(f"--max-horizon {max_horizon:g} s is more than {MAX_T} steps of "
                         f"{plant.dt:g} s")
    verdict = VerdictConfig(horizon_s=horizon, max_horizon_s=max_horizon,
                            chunk_s=min(horizon, max_horizon))
    verdict.validate()
    A, B = linearize(plant)
    model = plant_local_model(plant, A, B, np.random.default_rng(np.random.SeedSequence(0)))
    j = judge(plant, model, np.zeros(1, dtype=int), K[None], x0[None], Q, R, verdict)
    fw = fixed_windows(plant, K[None], x0[None], Q, R, (horizon,))
    stabilising = bool(j.stabilising[0])
    out = {"cost": float(j.cost[0]) if stabilising else None, "stabilised": stabilising,
           "outcome": str(j.outcome[0]), "spectral_radius": float(j.rho[0]),
           "decided_s": float(j.decided_s[0]), "horizon_s": horizon,
           "max_horizon_s": max_horizon,
           "fixed_window": {"T_s": horizon, "tol": args.tol,
                            "x_T_over_x_0": float(fw.ratio[0, 0]),
                            "stabilised": bool(fw.stabilised(args.tol)[0, 0])}}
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


def cmd_plants(args: argparse.Namespace) -> int:
    """List the task cards (``--json``: one JSON object)."""
    from hybridpg_mj.plants import TASKS

    cards = []
    for card in TASKS.values():
        entry = {"name": card.name, "label": card.label, "source": card.source_text(),
                 "x0": card.x0, "q": card.q or "ones", "r": card.r or "ones",
                 "box": card.box if card.box is not None else (
                     {"relative": card.box_relative} if card.box_relative is not None
                     else {"sign_rule_scale": card.box_scale}),
                 "horizon_s": card.horizon_s, "settings": dict(card.settings),
                 "extra": card.extra, "notes": card.notes}
        try:
            plant = card.build()
            entry.update(available=True, n=plant.n, p=plant.p, dt=plant.dt,
                         state=plant.state_names(), input=plant.input_names())
        except InputError as err:
            entry.update(available=False, why=str(err))
        cards.append(entry)
    if args.json:
        print(dumps({"plants": cards}))
        return 0
    for c in cards:
        where = (f"n={c['n']} p={c['p']} dt={c['dt']:g} s; state {', '.join(c['state'])}"
                 if c["available"] else f"not available: {c['why']}")
        print(f"{c['name']:<30} {c['label']}\n{'':<30} {c['source']}\n{'':<30} {where}\n"
              f"{'':<30} x0 = {list(c['x0'])}; {c['notes']}")
        for preset, overrides in c["settings"].items():
            print(f"{'':<30} with preset {preset}: {dumps(overrides)}")
    return 0


def _add_plant(p: argparse.ArgumentParser) -> None:
    from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

    p.add_argument("--plant", default=DEFAULT_PLANT, help=f"one of: {', '.join(PLANTS)}")
    p.add_argument("--mjcf", default=None,
                   help="another MJCF file for the plant's card (its joint names)")
    p.add_argument("--model", default=None,
                   help="any MJCF file: state = all hinge/slide joints (overrides --plant)")
    p.add_argument("--integrator", default=None, choices=INTEGRATORS,
                   help="integrator used instead of RK4 (default Euler)")


def build_parser() -> argparse.ArgumentParser:
    from hybridpg_mj import __version__

    parser = _Parser(prog="hybridpg", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"hybridpg {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("linearize", help="(A, B) by finite differences, and the LQR gain")
    _add_plant(p)
    p.add_argument("--q", help="diagonal of Q as a JSON list (default: ones)")
    p.add_argument("--r", help="diagonal of R as a JSON list (default: ones)")
    p.add_argument("--json", action="store_true", help="one-line JSON")
    p.add_argument("--describe", action="store_true",
                   help="also the state and input names and the equilibrium")
    p.set_defaults(func=cmd_linearize)

    p = sub.add_parser("cost", help="closed-loop cost of one gain u = -K x")
    _add_plant(p)
    p.add_argument("--K", required=True, help="gain as a JSON nested list, shape (p, n)")
    p.add_argument("--x0", help=f"initial state as a JSON list (default: the plant's card; "
                                f"cartpole {PAPER_X0})")
    p.add_argument("--T", type=_horizon, default=None,
                   help=f"horizon of the cost in steps (<= {MAX_T}); overrides --horizon")
    p.add_argument("--horizon", type=_seconds, default=None,
                   help="horizon of the cost in seconds (default: the task card's, 100)")
    p.add_argument("--max-horizon", type=_seconds, default=400.0,
                   help="cap in seconds of the verdict's automatic extension (default 400)")
    p.add_argument("--tol", type=_tolerance, default=1e-3,
                   help="tolerance of the fixed-window rule |x_T| <= tol |x_0| (in (0, 1))")
    p.add_argument("--q", help="diagonal of Q as a JSON list (default: ones)")
    p.add_argument("--r", help="diagonal of R as a JSON list (default: ones)")
    p.add_argument("--json", action="store_true", help="JSON output (the only format)")
    p.set_defaults(func=cmd_cost)

    p = sub.add_parser("plants", help="the registered plants and their task cards")
    p.add_argument("--json", action="store_true", help="one-line JSON")
    p.set_defaults(func=cmd_plants)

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


def _warnings_notice(warnings: list[str]) -> None:
    if warnings:
        print(f"hybridpg: notice: MuJoCo warned {len(warnings)} times (e.g. "
              f"{warnings[0].split('.')[0]!r}): simulations of failing gains, each counted as "
              f"diverged", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``hybridpg`` (through :mod:`hybridpg_mj.__main__`); returns the exit
    status.  Ctrl-C: one line, 130; SIGTERM: one line, 143; either way the results directory
    being written is removed and the lock on ``--out`` released."""
    from hybridpg_mj.experiments.results import release_out_locks
    from hybridpg_mj.interrupts import Terminated, interrupt_status, sigterm_raises

    try:
        with sigterm_raises():
            try:
                args = build_parser().parse_args(argv)
                with collected_warnings() as warnings:
                    try:
                        return int(args.func(args) or 0)
                    finally:
                        _warnings_notice(warnings)
            finally:  # a run that failed between its check of --out and its write
                release_out_locks()
    except InputError as err:
        message = " ".join(str(err).split())
        print(f"hybridpg: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hybridpg: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("hybridpg: terminated", file=sys.stderr)
        return 143
    except BrokenPipeError:  # the reader of our output went away (e.g. `| head`)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as err:  # e.g. the disk filled up while writing results
        print(f"hybridpg: error: {err.strerror or err}: {err.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
    except ImportError as err:  # a C extension's import cut short by Ctrl-C or SIGTERM
        status = interrupt_status(err)
        if status is None:
            raise
        print("hybridpg: interrupted" if status == 130 else "hybridpg: terminated",
              file=sys.stderr)
        return status


if __name__ == "__main__":
    sys.exit(main())
