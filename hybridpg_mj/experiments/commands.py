"""The experiment subcommands of ``hybridpg``: flags, progress bar, files, the final table.

The experiments' compute functions are pure; their ``write_*`` / figure functions are
called only from here (and so from ``runners/``), inside a :class:`ResultsDir`.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

from hybridpg_mj.experiments.results import ResultsDir, check_out_dir


def add_common_flags(p: argparse.ArgumentParser, presets: list[str], default_out: str) -> None:
    """Flags shared by ``pendulum`` and ``synthetic``."""
    p.add_argument("--preset", default="default", choices=presets,
                   help="'paper' = the paper's settings, 'default' = our measured choice")
    p.add_argument("--runs", type=_positive_int, default=None, help="runs per method")
    p.add_argument("--seed", type=_nonnegative_int, default=0)
    p.add_argument("--iterations", type=_positive_int, default=None,
                   help="iterations M (default: the preset's)")
    p.add_argument("--out", type=Path, default=None, help=f"results directory ({default_out})")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.add_argument("--rerun", action="store_true", help="also write DIR/recording.rrd")
    p.add_argument("--threads", type=_threads, default=None, help="rollout threads (<= 256)")


def _positive_int(text: str) -> int:
    value = _int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def _threads(text: str) -> int:
    value = _positive_int(text)
    if value > 256:
        raise argparse.ArgumentTypeError(f"must be <= 256, got {value}")
    return value


def _nonnegative_int(text: str) -> int:
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


class Progress:
    """A tqdm bar over iterations fed by the search callback (silent when quiet)."""

    def __init__(self, total: int, quiet: bool, desc: str):
        self.bar = None
        if not quiet:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="it", file=sys.stderr, leave=True)

    def __call__(self, it) -> None:
        if self.bar is not None and it.m > 0:
            self.bar.update(1)
            self.bar.set_postfix(active=f"{int(it.active.sum())}/{it.active.size}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- pendulum


def register_pendulum(sub) -> None:
    from hybridpg_mj.experiments.pendulum import PRESETS
    from hybridpg_mj.plants import DEFAULT_PLANT, PLANTS

    p = sub.add_parser("pendulum", help="Figure 4: hybrid vs model-free on the cart-pole")
    p.add_argument("--plant", default=DEFAULT_PLANT,
                   choices=[k for k in PLANTS if k.startswith("cartpole")])
    p.add_argument("--linear-model", default="fd", choices=("fd", "lstsq"),
                   help="(A, B) for K_lin: finite differences, or least squares from data")
    add_common_flags(p, list(PRESETS), "results/pendulum-PLANT-PRESET")
    p.set_defaults(func=cmd_pendulum)


def pendulum_config(args: argparse.Namespace):
    from hybridpg_mj.experiments.pendulum import PRESETS, PendulumConfig

    search = PRESETS[args.preset]()
    if args.iterations is not None:
        search = dataclasses.replace(search, M=args.iterations)
    kw = {"runs": args.runs} if args.runs is not None else {}
    return PendulumConfig(plant=args.plant, preset=args.preset, search=search, seed=args.seed,
                          threads=args.threads, linear_model=args.linear_model, **kw)


def cmd_pendulum(args: argparse.Namespace) -> int:
    from hybridpg_mj.experiments import figures
    from hybridpg_mj.experiments import pendulum as pend

    config = pendulum_config(args)
    config.validate()
    out = args.out or Path("results") / f"pendulum-{config.plant}-{config.preset}"
    check_out_dir(out, args.force)
    progress = Progress(config.search.M, args.quiet, f"pendulum {config.plant} {config.preset}")
    try:
        res = pend.run_pendulum(config, progress)
    finally:
        progress.close()
    summary = pend.summary(res)
    records = pend.run_records(res)
    with ResultsDir(out, args.force) as d:
        d.json("config.json", pend.config_record(res))
        d.jsonl("runs.jsonl", records)
        d.json("summary.json", summary)
        d.json("timing.json", pend.timing_record(res))
        imp = pend.improvement(res.c_lin, res.search.cost[:, -1])
        figures.learning_curves(d.file("fig4a_learning_curves.png"), res.search.samples,
                                res.search.cost, res.methods, res.c_lin, res.optimum.cost)
        figures.improvement_histogram(d.file("fig4b_improvement_hist.png"), imp, res.methods,
                                      summary["available_improvement"])
        if args.rerun:
            from hybridpg_mj.record import pendulum_recording

            pendulum_recording(res, records, d.file("recording.rrd"), pend.config_record(res))
    if not args.quiet:
        print(pendulum_table(summary, res, out))
    return 0


def _pct(x) -> str:
    return "   -inf" if x is None or not np.isfinite(x) else f"{100 * x:6.2f}%"


def pendulum_table(summary: dict, res, out: Path) -> str:
    """The short table printed at the end of ``hybridpg pendulum``."""
    avail = summary["available_improvement"]
    lines = [
        f"plant {summary['plant']}, preset {summary['preset']}, {summary['runs']} runs per "
        f"method, seed {summary['seed']}",
        f"C(K_lin) = {summary['c_lin']:.4f}   C(K*) = {summary['c_star']:.4f}   available "
        f"improvement {100 * avail:.2f}%   model-free init acceptance "
        f"{100 * summary['model_free_init_acceptance']:.3f}%",
        f"{'method':<11} {'stabilised':>10} {'improvement median [p10, p90]':>32} "
        f"{'of available':>12} {'samples to 98%':>15}",
    ]
    for method, m in summary["methods"].items():
        s98 = m["samples_to_98pct_median"]
        s98 = f"{s98:,.0f}" if s98 is not None and np.isfinite(s98) else "never"
        med = m["improvement_median"]
        of_avail = med / avail if np.isfinite(med) else None
        lines.append(
            f"{method:<11} {m['stabilised_rate']:>10.0%} {_pct(m['improvement_median']):>10} "
            f"[{_pct(m['improvement_p10'])}, {_pct(m['improvement_p90'])}] "
            f"{_pct(of_avail):>12} {s98:>15}"
        )
    lines += [f"results: {out}/", f"figures: {out}/fig4a_learning_curves.png, "
              f"{out}/fig4b_improvement_hist.png"]
    if (out / "recording.rrd").exists():
        lines.append(f"recording: {out}/recording.rrd (open with: rerun {out}/recording.rrd)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- synthetic


def register_synthetic(sub) -> None:
    from hybridpg_mj.experiments.synthetic import PRESETS

    p = sub.add_parser("synthetic", help="Figure 3: hybrid vs model-free over the scale of f")
    add_common_flags(p, list(PRESETS), "results/synthetic-PRESET")
    p.add_argument("--theory", action="store_true",
                   help="also measure the ℓ threshold against Theorem 1 on 20 fixed systems "
                        "(5 when --runs < 20): theory/threshold.json")
    p.set_defaults(func=cmd_synthetic)


def cmd_synthetic(args: argparse.Namespace) -> int:
    from hybridpg_mj.experiments import synthetic as syn

    search = syn.PRESETS[args.preset]()
    if args.iterations is not None:
        search = dataclasses.replace(search, M=args.iterations)
    kw = {"runs": args.runs} if args.runs is not None else {}
    config = syn.SyntheticConfig(preset=args.preset, search=search, seed=args.seed,
                                 threads=args.threads, **kw)
    config.validate()
    out = args.out or Path("results") / f"synthetic-{config.preset}"
    check_out_dir(out, args.force)
    progress = Progress(search.M, args.quiet, f"synthetic {config.preset}")
    try:
        res = syn.run_synthetic(config, progress)
    finally:
        progress.close()
    theory = None
    if args.theory:
        from hybridpg_mj.experiments import theory as th

        # 20 fixed systems; a quick run (--runs below 20) measures the threshold on 5
        systems = 5 if args.runs is not None and args.runs < 20 else 20
        t_search = th.threshold_search()
        if args.iterations is not None:
            t_search = dataclasses.replace(t_search, M=args.iterations)
        cfg = th.ThresholdConfig(systems=systems, seed=args.seed, search=t_search)
        theory_res = th.empirical_threshold(cfg)
        theory, theory_time = th.threshold_summary(theory_res), theory_res.wall_time
    with ResultsDir(out, args.force) as d:
        summary = syn.write_results(res, d)
        if theory is not None:
            d.file("theory").mkdir()
            d.json("theory/threshold.json", theory)
            d.json("theory/timing.json", theory_time)
        if args.rerun:
            from hybridpg_mj.record import synthetic_recording

            synthetic_recording(res, summary, syn.config_record(res), d.file("recording.rrd"))
    if not args.quiet:
        print(syn.summary_table(summary))
        if theory is not None:
            print(f"empirical threshold ℓ = {theory['empirical_threshold']:.4g}; Theorem 1 "
                  f"(constants 1) ℓ = {theory['theoretical_threshold']['theorem']:.3g}; ratio "
                  f"{theory['ratio_empirical_over_theoretical']['theorem']:.3g}")
        print(f"results: {out}/  figures: {out}/fig3a_improvement_vs_ell.png, "
              f"{out}/fig3b_samples_vs_ell.png")
    return 0


def register_landscape(sub) -> None:
    p = sub.add_parser("landscape", help="Figures 1, 2, 5: cost landscapes of Examples 1-2")
    p.add_argument("--example", type=int, choices=(1, 2), required=True)
    p.add_argument("--out", type=Path, default=None,
                   help="results directory (results/landscape-exampleN)")
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="print nothing")
    p.add_argument("--quick", action="store_true", help="coarse grids (for tests)")
    p.add_argument("--rerun", action="store_true", help="also write DIR/recording.rrd")
    p.set_defaults(func=cmd_landscape)


def cmd_landscape(args: argparse.Namespace) -> int:
    from hybridpg_mj.experiments.landscape import write_landscape
    from hybridpg_mj.jsonio import dumps

    out = args.out or Path("results") / f"landscape-example{args.example}"
    with ResultsDir(out, args.force) as d:
        summary, result = write_landscape(args.example, d.path, quick=args.quick)
        if args.rerun:
            from hybridpg_mj.record import landscape_recording

            landscape_recording(args.example, result, summary, d.file("recording.rrd"))
    if not args.quiet:
        print(dumps(summary, indent=2))
        print(f"results: {out}/")
    return 0
