"""The tool subcommands: ``linearize``, ``cost``, ``plants``, ``bench``."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from hybridpg_mj.cli import flags
from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import dumps
from hybridpg_mj.plants import DEFAULT_PLANT, PLANTS, make_plant

PAPER_X0 = [0.8, 0.8, 0.2, 0.2]


def parse_matrix(text: str, name: str, shape: tuple[int, ...]) -> np.ndarray:
    """Parse a JSON array of the given shape with finite entries (numbers only: strings,
    booleans and nulls are refused, not converted)."""
    shown = text if len(text) <= 80 else f"{text[:70]} ..."
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):  # not JSON, nested too deep, a 5000-digit number
        raise InputError(f"{name} is not a JSON array of numbers: {shown!r}") from None

    def numbers_only(v, depth: int = 0) -> bool:
        if isinstance(v, list):
            return depth < len(shape) and all(numbers_only(e, depth + 1) for e in v)
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if not numbers_only(data):
        raise InputError(f"{name} must be a {len(shape)}-deep array of numbers only (no "
                         f"strings, booleans or null): {shown!r}")
    try:
        value = np.asarray(data, dtype=float)
    except (ValueError, TypeError):
        raise InputError(f"{name} is not a rectangular JSON array of numbers: {shown!r}"
                         ) from None
    if value.shape != shape:
        raise InputError(f"{name} must have shape {list(shape)}, got {list(value.shape)}")
    if not np.all(np.isfinite(value)):
        raise InputError(f"{name} has non-finite entries")
    return value


WEIGHTS = {"task.q": ("--q", "diagonal of Q as a JSON list", "ones"),
           "task.r": ("--r", "diagonal of R as a JSON list", "ones")}
"""The task keys of ``linearize`` (and of ``cost``, with ``task.x0``): dotted key ->
(shortcut flag, help, default), as in the experiments' ``TaskConfig``."""
COST_TASK = {"task.x0": ("--x0", "initial state as a JSON list, in the order of the "
                                 "plant's state names",
                         f"the plant's card, hybridpg plants; cartpole {PAPER_X0}"),
             **WEIGHTS}


def _weights(given: dict, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """Q and R of the resolved task keys ``given`` (:func:`flags.task_values`)."""
    from hybridpg_mj.control import check_weights

    q = parse_matrix(given["task.q"][1], given["task.q"][0], (n,)) if given["task.q"] \
        else np.ones(n)
    r = parse_matrix(given["task.r"][1], given["task.r"][0], (p,)) if given["task.r"] \
        else np.ones(p)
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
"""Most steps of one cost rollout."""


def cmd_linearize(args: argparse.Namespace) -> int:
    from hybridpg_mj.control import linearize, lqr

    given = flags.task_values(args, WEIGHTS)
    plant = _plant(args)
    Q, R = _weights(given, plant.n, plant.p)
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
    from hybridpg_mj.experiments.task import MAX_X0
    from hybridpg_mj.plants.tasks import default_x0
    from hybridpg_mj.verdict import VerdictConfig, fixed_windows, judge, plant_local_model

    given = flags.task_values(args, COST_TASK)
    plant = _plant(args)
    card = _card(args)
    K = parse_matrix(args.K, "--K", (plant.p, plant.n))
    x0 = (parse_matrix(given["task.x0"][1], given["task.x0"][0], (plant.n,))
          if given["task.x0"]
          else np.array(card.x0 if card.x0 is not None else default_x0(plant)))
    if np.abs(x0).max() > MAX_X0:
        raise InputError(f"{given['task.x0'][0] if given['task.x0'] else 'x0'} has an entry "
                         f"of {np.abs(x0).max():.3g}, beyond what a run can start from "
                         f"(|x0_i| <= {MAX_X0:g})")
    if not np.linalg.norm(x0) > 0:
        raise InputError(f"{given['task.x0'][0] if given['task.x0'] else 'x0'} is the "
                         f"equilibrium (all zeros): there is nothing to control")
    Q, R = _weights(given, plant.n, plant.p)
    horizon = (args.T * plant.dt if args.T is not None
               else args.horizon if args.horizon is not None else card.horizon_s)
    if args.T is not None and args.T * plant.dt > MAX_T * plant.dt:
        raise InputError(f"--T must be <= {MAX_T}")
    max_horizon = max(args.max_horizon, horizon)
    if max_horizon / plant.dt > MAX_T:
        raise InputError(f"--max-horizon {max_horizon:g} s is more than {MAX_T} steps of "
                         f"{plant.dt:g} s")
    # the experiments' split: chunks of the verdict's default length after the horizon
    verdict = VerdictConfig(horizon_s=horizon, max_horizon_s=max_horizon)
    verdict.validate()
    A, B = linearize(plant)
    model = plant_local_model(plant, A, B)  # the plant's own remainder bound (no seed)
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
    print(dumps(out, indent=None if args.json else 2))
    return 0


def cmd_bench_job(args: argparse.Namespace) -> int:
    """The main job's search phase against MuJoCo's open loop, side by side in one process."""
    from hybridpg_mj.bench import open_loop_rate, step_loop_rate
    from hybridpg_mj.experiments import pendulum
    from hybridpg_mj.experiments.protocol import build_config

    config = build_config(pendulum.SPEC, "default", [{"runs": args.runs, "threads": args.threads,
                                                       "search": {"M": args.iterations}}])
    s = config.search
    batch = 2 * args.runs * s.rollouts_per_iteration
    plant = make_plant("cartpole")

    def limits() -> tuple[float, float]:
        return (open_loop_rate(plant, batch, s.T, args.threads),
                step_loop_rate(plant, batch, s.T, args.threads))

    before = limits()  # the limits before and after the job, the best of each: a machine
    res = pendulum.run_pendulum(config)  # that drifts cannot flatter the job's ratio
    open_loop, stepped = (max(a, b) for a, b in zip(before, limits(), strict=True))
    t = pendulum.timing(res)
    search = int(res.search.samples[:, -1].sum())
    judged = int(res.search.eval_samples.sum())
    simulated = res.search.simulated
    out = {"job": "pendulum", "runs_per_method": args.runs, "iterations": args.iterations,
           "search_s": t["search_s"], "search_env_steps": search, "verdict_env_steps": judged,
           "verdict_share": judged / max(1, search + judged),
           "simulated_env_steps": simulated,
           "discarded_share": 1 - (search + judged) / max(1, simulated),
           "simulator_calls": res.search.simulator_calls,
           "rows_per_call": simulated / max(1, res.search.simulator_calls),
           "job_steps_per_s": t["search_env_steps_per_s"],
           "open_loop_steps_per_s": open_loop, "open_loop_batch": batch,
           "step_loop_steps_per_s": stepped,
           "ratio_vs_open_loop": t["search_env_steps_per_s"] / open_loop,
           "ratio_step_loop_vs_open_loop": stepped / open_loop,
           "ratio_vs_step_loop": t["search_env_steps_per_s"] / stepped,
           "threads": args.threads}
    _print_record(out, args.json)
    return 0


def _print_record(out: dict, as_json: bool) -> None:
    """One JSON line, or one ``key: value`` line per entry."""
    if as_json:
        print(dumps(out))
        return
    for key, value in out.items():
        print(f"{key:>26}: {value:,.3f}" if isinstance(value, float) else f"{key:>26}: {value}")


BENCH_MAX_STEPS = 2e8
"""Most env-steps ``bench`` simulates per engine (batch x steps)."""


def cmd_bench(args: argparse.Namespace) -> int:
    from hybridpg_mj.bench import run_bench

    if args.job is not None:
        return cmd_bench_job(args)
    if args.batch * args.steps > BENCH_MAX_STEPS:  # three engines, one a Python loop
        raise InputError(f"bench: --batch {args.batch} x --steps {args.steps} = "
                         f"{args.batch * args.steps:.2g} env-steps per engine, above "
                         f"{BENCH_MAX_STEPS:.0e} (the Python loop alone would take hours); "
                         f"make them smaller")
    plant = make_plant("cartpole")
    out = run_bench(plant, batch=args.batch, steps=args.steps, threads=args.threads)
    _print_record(out, args.json)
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

    g = p.add_argument_group("plant (--plant, or --model FILE, or --plant with --mjcf FILE)")
    g.add_argument("--plant", default=DEFAULT_PLANT, choices=list(PLANTS), metavar="PLANT",
                   help=f"registered plant and its task card (hybridpg plants); one of: "
                        f"{', '.join(PLANTS)}")
    g.add_argument("--model", default=None, metavar="FILE",
                   help="any MJCF file, with a generic card: state = all its hinge/slide "
                        "joints, x0 and horizon the defaults; replaces --plant (as the "
                        "experiments' --model) (default: none, the --plant card)")
    g.add_argument("--mjcf", default=None, metavar="FILE",
                   help="the --plant card (its joint names, x0, horizon) on another MJCF "
                        "file, e.g. an edited copy; MuJoCo plants only; linearize and cost "
                        "only: the experiments take --model (default: the card's own file)")
    g.add_argument("--integrator", default=None, choices=INTEGRATORS, metavar="INTEGRATOR",
                   help=f"MuJoCo integrator replacing the file's: its RK4 always (default: "
                        f"Euler), any other when given; one of: {', '.join(INTEGRATORS)}")


def register_linearize(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter,
                       epilog="Prints {plant, dt, A, B, K_lin, P, spectral_radius}.")
    flags.add_json_flag(p, "indented JSON")
    p.add_argument("--describe", action="store_true",
                   help="also the state and input names and the equilibrium")
    _add_plant(p)
    flags.add_task_flags(p, WEIGHTS)
    p.set_defaults(func=cmd_linearize)


def register_cost(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter,
                       epilog="Prints {cost, stabilised, outcome, spectral_radius, decided_s, "
                              "horizon_s, max_horizon_s, fixed_window}.")
    p.add_argument("--K", required=True, metavar="JSON",
                   help="the gain as a JSON nested list of shape (p, n), e.g. linearize's "
                        "K_lin (required)")
    flags.add_json_flag(p, "indented JSON")
    _add_plant(p)
    flags.add_task_flags(p, COST_TASK)
    g = p.add_argument_group("horizon")
    g.add_argument("--T", type=flags.int_in(1, MAX_T), default=None, metavar="N",
                   help=f"horizon of the cost in control steps (at most {MAX_T}); overrides "
                        f"--horizon (default: none, --horizon's)")
    g.add_argument("--horizon", type=flags.seconds, default=None, metavar="S",
                   help="horizon of the cost in seconds (default: the task card's)")
    g.add_argument("--max-horizon", type=flags.seconds, default=400.0, metavar="S",
                   help="cap in seconds of the verdict's automatic extension")
    g.add_argument("--tol", type=flags.fraction, default=1e-3, metavar="X",
                   help="tolerance in (0, 1) of the fixed-window rule |x_T| <= tol |x_0|")
    p.set_defaults(func=cmd_cost)


def register_plants(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    flags.add_json_flag(p, "text, four lines per card and one per preset setting")
    p.set_defaults(func=cmd_plants)


def register_bench(sub, name: str, help: str) -> None:
    from hybridpg_mj.experiments.protocol import MAX_THREADS

    p = sub.add_parser(name, help=help, description=help, formatter_class=flags.HelpFormatter)
    p.add_argument("--batch", type=flags.int_in(1, 1_000_000), default=512, metavar="N",
                   help="closed loops simulated at once, in [1, 1000000]")
    p.add_argument("--steps", type=flags.int_in(1, 10_000_000), default=1000, metavar="N",
                   help="steps of each loop, in [1, 10000000]")
    p.add_argument("--threads", type=flags.int_in(1, MAX_THREADS), default=2, metavar="N",
                   help=f"rollout threads, in [1, {MAX_THREADS}]")
    p.add_argument("--job", choices=["pendulum"], default=None, metavar="JOB",
                   help="time a reduced main job instead (--runs per method, --iterations): "
                        "its search-phase env-steps/s against the open-loop rate at the same "
                        "threads and the search's batch; one of: pendulum (default: the "
                        "engine benchmark)")
    p.add_argument("--runs", type=flags.int_in(1, 1000), default=10, metavar="N",
                   help="--job: runs per method, in [1, 1000]")
    p.add_argument("--iterations", type=flags.int_in(1, 1000), default=10, metavar="N",
                   help="--job: search iterations, in [1, 1000]")
    flags.add_json_flag(p, "text, one key: value per line")
    p.set_defaults(func=cmd_bench)
