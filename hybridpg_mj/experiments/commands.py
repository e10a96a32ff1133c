"""The experiment subcommands of ``hybridpg``: one generic path from flags to files.

For every registered :class:`~hybridpg_mj.experiments.protocol.Experiment`: resolve the
config (``--preset``, ``--config FILE``, shortcut flags, ``--set KEY=VALUE``), print it
(``--print-config``) or check ``--out``, run with a progress bar, write the results
directory atomically (:class:`ResultsDir`), print the table.  ``hybridpg plot DIR``
redraws the figures of a finished directory without simulating.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from hybridpg_mj.config import to_dict
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.progress import Progress
from hybridpg_mj.experiments.protocol import Experiment, Shortcut, config_document
from hybridpg_mj.experiments.results import ResultsDir, check_out_dir
from hybridpg_mj.record.sinks import add_rerun_flags

MAX_RUNS = 100_000
MAX_ITERATIONS = 1_000_000
MAX_THREADS = 256


def _int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {value}")
        return value

    return parse


RUNS = Shortcut("--runs", "runs", _int_in(1, MAX_RUNS), "runs per method")
SEED = Shortcut("--seed", "seed", _int_in(0, 2**63 - 1), "root of every generator")
ITERATIONS = Shortcut("--iterations", "search.M", _int_in(1, MAX_ITERATIONS),
                      "iterations M (default: the preset's)")
THREADS = Shortcut("--threads", "threads", _int_in(1, MAX_THREADS), "rollout threads")


# ----------------------------------------------------------------------------- registry


def _plant_shortcuts() -> tuple[Shortcut, ...]:
    """``--plant``, ``--model``, ``--integrator``, ``--linear-model``: the plant flags every
    plant experiment takes."""
    from hybridpg_mj.experiments.pendulum import LINEAR_MODELS
    from hybridpg_mj.plants import PLANTS
    from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

    return (Shortcut("--plant", "plant", _choice(list(PLANTS)),
                     "registered plant (hybridpg plants)"),
            Shortcut("--model", "model", _mjcf_file, "a user MJCF file (overrides --plant)"),
            Shortcut("--integrator", "integrator", _choice(list(INTEGRATORS)),
                     "integrator used instead of RK4 (default Euler)"),
            Shortcut("--linear-model", "linear_model", _choice(list(LINEAR_MODELS)),
                     "(A, B) for K_lin: finite differences, least squares, or a wrong "
                     "(nominal) model"))


def _mjcf_file(text: str) -> str:
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"MJCF file not found: {text}")
    return str(path.resolve())


def _plant_out(c) -> str:
    return Path(c.model).stem if c.model else c.plant


def _with_notices(run):
    """``run`` that first prints the plant's notices (e.g. an integrator switched), one
    line each on stderr: the experiment's compute function itself never prints."""
    def wrapped(config, progress=None):
        import sys

        from hybridpg_mj.experiments.pendulum import build_plant

        for notice in build_plant(config).notices:
            print(f"hybridpg: notice: {notice}", file=sys.stderr, flush=True)
        return run(config, progress)

    return wrapped


def _pendulum() -> Experiment:
    from hybridpg_mj.experiments import pendulum as pend
    from hybridpg_mj.experiments import pendulum_report as rep

    return Experiment(
        name="pendulum", help="Figure 4: hybrid vs model-free on a pendulum plant",
        config_type=pend.PendulumConfig, presets=pend.CONFIG_PRESETS,
        run=_with_notices(pend.run_pendulum),
        report=rep.report, summarise=pend.summary, table=rep.table,
        default_out=lambda c: Path("results") / f"pendulum-{_plant_out(c)}-{c.preset}",
        iterations=lambda c: c.search.M,
        shortcuts=(*_plant_shortcuts(), RUNS, SEED, ITERATIONS, THREADS),
        plant_settings=pend.plant_settings)


def _mismatch() -> Experiment:
    from hybridpg_mj.experiments import mismatch as mm
    from hybridpg_mj.experiments import pendulum as pend

    return Experiment(
        name="mismatch", help="hybrid warm starts from wrong or identified models",
        config_type=mm.MismatchConfig, presets=mm.CONFIG_PRESETS,
        run=_with_notices(mm.run_mismatch), report=mm.report, summarise=mm.summary,
        table=mm.table,
        default_out=lambda c: Path("results") / f"mismatch-{_plant_out(c)}-{c.preset}",
        iterations=mm.iterations,
        shortcuts=(*_plant_shortcuts()[:3], RUNS, SEED, ITERATIONS, THREADS),
        plant_settings=pend.plant_settings)


def _synthetic() -> Experiment:
    from hybridpg_mj.experiments import synthetic as syn
    from hybridpg_mj.experiments import synthetic_report as rep

    return Experiment(
        name="synthetic", help="Figure 3: hybrid vs model-free over the scale of f",
        config_type=syn.SyntheticConfig, presets=syn.CONFIG_PRESETS, run=syn.run_synthetic,
        report=rep.report, summarise=syn.summary, table=lambda s, out: rep.summary_table(s),
        default_out=lambda c: Path("results") / f"synthetic-{c.preset}",
        iterations=lambda c: c.search.M, shortcuts=(RUNS, SEED, ITERATIONS, THREADS))


def _landscape() -> Experiment:
    from hybridpg_mj.experiments import landscape as land
    from hybridpg_mj.experiments import landscape_report as rep

    return Experiment(
        name="landscape", help="Figures 1, 2, 5: cost landscapes of Examples 1-2",
        config_type=land.LandscapeConfig, presets={"default": land.LandscapeConfig},
        run=land.run_landscape, report=rep.report, summarise=land.summary, table=rep.table,
        default_out=lambda c: Path("results") / f"landscape-example{c.example}",
        iterations=lambda c: 0,
        shortcuts=(Shortcut("--example", "example", _choice_int([1, 2]), "Example 1 or 2"),
                   Shortcut("--quick", "quick", None, "coarse grids (for tests)")))


EXPERIMENTS = {"pendulum": _pendulum, "synthetic": _synthetic, "landscape": _landscape,
               "mismatch": _mismatch}


def _choice_int(options: list[int]):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value not in options:
            raise argparse.ArgumentTypeError(f"choose one of {options}; got {text!r}")
        return value

    return parse


def _choice(options: list[str]):
    def parse(text: str) -> str:
        if text not in options:
            raise argparse.ArgumentTypeError(f"choose one of {', '.join(options)}; got "
                                             f"{text!r}")
        return text

    return parse


# ----------------------------------------------------------------------------- commands


def register(sub, name: str) -> None:
    """Add the subcommand of experiment ``name``."""
    exp = EXPERIMENTS[name]()
    p = sub.add_parser(name, help=exp.help)
    p.add_argument("--preset", default="default",
                   help=f"starting config: {', '.join(exp.presets)} (default: default)")
    p.add_argument("--config", type=Path, default=None,
                   help="a TOML or JSON config (the shape of a run's config.json)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. --set search.eta=0.002 (repeatable)")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved config as JSON and exit")
    for s in exp.shortcuts:
        if s.type is None:
            p.add_argument(s.flag, dest=_dest(s), action="store_const", const=True,
                           default=None, help=f"{s.help} (= --set {s.key}=true)")
        else:
            p.add_argument(s.flag, dest=_dest(s), type=s.type, default=None,
                           help=f"{s.help} (= --set {s.key}=...)")
    p.add_argument("--out", type=Path, default=None, help="results directory")
    p.add_argument("--force", action="store_true",
                   help="replace --out if it holds results this tool wrote")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    add_rerun_flags(p)
    if name == "synthetic":
        p.add_argument("--theory", action="store_true",
                       help="also measure the ℓ threshold against Theorem 1 on 20 fixed "
                            "systems (5 when --runs < 20): theory/threshold.json")
    p.set_defaults(func=lambda args: cmd_experiment(exp, args))


def _dest(s: Shortcut) -> str:
    return "short_" + s.flag.lstrip("-").replace("-", "_")


def cmd_experiment(exp: Experiment, args: argparse.Namespace) -> int:
    from hybridpg_mj.experiments.protocol import resolve_config
    from hybridpg_mj.jsonio import dumps

    shortcuts = {s.key: getattr(args, _dest(s)) for s in exp.shortcuts}
    config = resolve_config(exp, args.preset, args.config, shortcuts, args.set)
    if args.print_config:
        print(dumps(config_document(exp, config), indent=2))
        return 0
    out = args.out or exp.default_out(config)
    check_out_dir(out, args.force)
    theory = _theory_config(config, args) if getattr(args, "theory", False) else None
    total = exp.iterations(config)
    progress = Progress(total, args.quiet or total == 0, f"{exp.name} {config.preset}")
    with ResultsDir(out, args.force) as d:
        recorder = _recorder(exp.name, args, d.path, config)
        callback = progress if recorder is None else _both(progress, recorder)
        if recorder is not None and recorder.web_url and not args.quiet:
            print(f"rerun web viewer: {recorder.web_url}", flush=True)
        try:
            res = exp.run(config, callback)
        finally:
            progress.close()
        theory_res = None
        if theory is not None:
            from hybridpg_mj.experiments import theory as th

            theory_res = th.empirical_threshold(theory)
        summary = exp.report(res, d)
        if theory_res is not None:
            from hybridpg_mj.experiments import theory as th

            d.file("theory").mkdir()
            d.json("theory/config.json", {"experiment": "theory", **to_dict(theory)})
            d.json("theory/threshold.json", th.threshold_summary(theory_res))
            d.json("theory/timing.json", theory_res.wall_time)
        if recorder is not None:
            _finish(exp.name, recorder, res, summary, config_document(exp, config))
        elif exp.name == "landscape" and args.rerun:
            from hybridpg_mj.record import landscape_recording

            landscape_recording(config.example, res.result, summary, d.file("recording.rrd"))
    if not args.quiet:
        print(exp.table(summary, out))
        if theory_res is not None:
            from hybridpg_mj.experiments import theory as th

            t = th.threshold_summary(theory_res)
            print(f"empirical threshold ℓ = {t['empirical_threshold']:.4g}; Theorem 1 "
                  f"(constants 1) ℓ = {t['theoretical_threshold']['theorem']:.3g}; ratio "
                  f"{t['ratio_empirical_over_theoretical']['theorem']:.3g}")
        if exp.name == "synthetic":
            print(f"results: {out}/  figures: {out}/fig3a_improvement_vs_ell.png, "
                  f"{out}/fig3b_samples_vs_ell.png (and .pdf)")
    return 0


def _both(first, second):
    def callback(it) -> None:
        first(it)
        second(it)

    return callback


def _recorder(name: str, args: argparse.Namespace, path: Path, config):
    """The live recorder the ``--rerun*`` flags ask for (streaming into the results
    directory being written), or None."""
    from hybridpg_mj.record import PendulumRecorder, SyntheticRecorder, sinks_from_args

    sinks = sinks_from_args(args, path)
    if sinks is None or name == "landscape":  # a landscape is recorded after the fact
        return None
    if name not in ("pendulum", "synthetic"):
        raise InputError(f"{name} has no Rerun recording; drop --rerun/--rerun-connect/"
                         "--rerun-serve")
    cls = PendulumRecorder if name == "pendulum" else SyntheticRecorder
    return cls.for_config(sinks, config, verdict=to_dict(config.verdict))


def _finish(name: str, recorder, res, summary: dict, config: dict) -> None:
    if name == "pendulum":
        from hybridpg_mj.experiments import pendulum as pend

        recorder.finish(res, pend.run_records(res), config)
    else:
        from hybridpg_mj.experiments import synthetic as syn

        recorder.finish(res, summary, config, syn.run_records(res))


def _theory_config(config, args):
    """Theorem 1's measurement beside a synthetic run: 20 fixed systems (5 for a quick
    run with fewer than 20 runs), the run's seed and iterations."""
    from hybridpg_mj.experiments import theory as th

    systems = 5 if config.runs < 20 else 20
    search = th.threshold_search()
    if args.short_iterations is not None:
        search = dataclasses.replace(search, M=args.short_iterations)
    return th.ThresholdConfig(systems=systems, seed=config.seed, search=search)


# ----------------------------------------------------------------------------- plot


def register_plot(sub) -> None:
    p = sub.add_parser("plot", help="redraw the figures of a finished results directory")
    p.add_argument("dir", type=Path,
                   help="a directory written by pendulum, synthetic or landscape")
    p.add_argument("--traces", action="store_true",
                   help="pendulum: draw every run's learning curve too")
    p.set_defaults(func=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    """Redraw from ``config.json``, ``summary.json`` and the Parquet tables only."""
    d = Path(args.dir)
    try:
        kind = json.loads((d / "config.json").read_text()).get("experiment")
    except (OSError, ValueError):
        raise InputError(f"{d} is not a results directory (no readable config.json)") from None
    if kind == "pendulum":
        from hybridpg_mj.experiments.pendulum_report import write_figures

        if not (d / "iterations.parquet").exists():
            raise InputError(f"{d} has no iterations.parquet (written by an older version?)")
        paths = write_figures(d, traces=args.traces)
    elif kind == "synthetic":
        from hybridpg_mj.experiments.synthetic_report import write_figures

        paths = write_figures(json.loads((d / "summary.json").read_text()), d)
    elif kind == "landscape":
        from hybridpg_mj.experiments.landscape_report import redraw

        paths = redraw(d)
    else:
        raise InputError(f"{d}: plot knows pendulum, synthetic and landscape results, "
                         f"not {kind!r}")
    print("\n".join(str(p) for p in paths))
    return 0
