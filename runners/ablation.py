"""Issue 12's ablation: estimators and step rules, hybrid and model-free starts, headless.

    python runners/ablation.py [--out results/ablation] [--force] [--quick] [--seed S]
                               [--plant cartpole] [--pendulum-runs 10] [--synthetic-runs 20]

Every variant runs with the same seed on (a) the cart-pole (``run_pendulum``, one plant, a
fixed x0) and (b) the synthetic family at ℓ ∈ {0.02, 0.05, 0.08} (``run_synthetic``, the
same systems for every variant).  The variants, each at its own plant's preset budget:

* ``paper``: one-point, fixed step (the ``paper`` preset);
* ``default``: two-point on an orthogonal frame + heavy-ball momentum (the ``default``);
* ``ars``: the default with ``estimator="ars"`` (all directions, std-scaled step);
* ``natural+cv``: the ``natural`` preset, the model's Gauss–Newton step on the model
  control-variate estimate ``model_cv``;
* ``natural+2pt``: the same step on the plain two-point estimate.

Per plant (and ℓ), variant and method: samples to 98 % of the available improvement
(median; ``inf``: the median run never got there), the stabilised rate and the final gap
``(C(K_M) − C*) / (C(K_lin) − C*)`` (median; ``inf``: the median run failed).  Writes
``OUT/ablation.json`` (strict JSON: a ``null`` sample count is "never", a ``null`` gap a
failed run), ``OUT/ablation.md`` and ``OUT/timing.json`` (wall-clock seconds per variant)
and prints the markdown table.  ``--quick``: 2 + 3 runs and a few iterations (a smoke test).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeAlias

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import numpy as np

    from hybridpg_mj.experiments import pendulum as pend
    from hybridpg_mj.experiments import synthetic as syn
    from hybridpg_mj.experiments.common import METHODS, quantile
    from hybridpg_mj.files.fs import write_json
    from hybridpg_mj.search import SearchConfig
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

ELLS = (0.02, 0.05, 0.08)
QUICK = {"pendulum_runs": 2, "synthetic_runs": 3, "pendulum_M": 3, "synthetic_M": 10}

Presets: TypeAlias = "dict[str, Callable[[], SearchConfig]]"  # quoted: --help needs no project


def variants(presets: Presets) -> dict[str, SearchConfig]:
    """The ablation's search settings from one plant's presets."""
    default, natural = presets["default"](), presets["natural"]()
    return {
        "paper": presets["paper"](),
        "default": default,
        "ars": dataclasses.replace(default, estimator="ars"),
        "natural+cv": natural,
        "natural+2pt": dataclasses.replace(natural, estimator="two_point"),
    }


def _cap(search: SearchConfig, M: int | None) -> SearchConfig:
    return search if M is None else dataclasses.replace(search, M=min(search.M, M))


def _gap(cost: np.ndarray, c_lin: np.ndarray, c_star: np.ndarray) -> np.ndarray:
    """``(C(K_M) − C*) / (C(K_lin) − C*)``; ``inf`` for a failed run, ``nan`` where
    ``K_lin`` itself fails (no gap is defined)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        g = (cost - c_star) / (c_lin - c_star)
    g[~np.isfinite(cost)] = np.inf
    g[~np.isfinite(c_lin)] = np.nan
    return g


def _median(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=float)
    return quantile(values[~np.isnan(values)], 0.5)


def pendulum_rows(variant: str, search: SearchConfig, runs: int, seed: int,
                  plant: str) -> tuple[list[dict], float]:
    res = pend.run_pendulum(pend.PendulumConfig(plant=plant, preset=variant, search=search,
                                                runs=runs, seed=seed))
    summ = pend.summary(res)
    gap = _gap(res.search.cost[:, -1], np.full(2 * runs, res.c_lin),
               np.full(2 * runs, res.optimum.cost))
    labels = np.array(res.methods)
    return [{
        "plant": plant, "ell": None, "variant": variant, "method": m,
        "samples_to_98pct_median": summ["methods"][m]["samples_to_98pct_median"],
        "stabilised_rate": summ["methods"][m]["stabilised_rate"],
        "final_gap_median": _median(gap[labels == m]),
        "runs": summ["methods"][m]["runs"],
        "sample_budget": search.M * search.rollouts_per_iteration * search.T,
    } for m in METHODS], res.wall_time["total_s"]


def synthetic_rows(variant: str, search: SearchConfig, runs: int,
                   seed: int) -> tuple[list[dict], float]:
    res = syn.run_synthetic(syn.SyntheticConfig(preset=variant, search=search, runs=runs,
                                                seed=seed, ells=ELLS))
    summ = syn.summary(res)
    gap = _gap(res.search.cost[:, -1], res.c_lin[res.run_system], res.c_ref[res.run_system])
    labels = np.array(res.methods)
    run_ell = res.systems.ell_index[res.run_system]
    rows = []
    for m in METHODS:
        for i, ell in enumerate(ELLS):
            s = summ["methods"][m][i]
            rows.append({
                "plant": "synthetic", "ell": ell, "variant": variant, "method": m,
                "samples_to_98pct_median": s["samples_median"],
                "stabilised_rate": s["stabilised_rate"],
                "final_gap_median": _median(gap[(labels == m) & (run_ell == i)]),
                "runs": s["runs"],
                "sample_budget": summ["sample_budget"],
            })
    return rows, res.wall_time["total_s"]


def _fmt_samples(v: float) -> str:
    return "never" if not np.isfinite(v) else f"{v:,.0f}"


def _fmt_gap(v: float) -> str:
    if np.isnan(v):
        return "–"
    return "failed" if not np.isfinite(v) else f"{v:.3f}"


def markdown(rows: list[dict]) -> str:
    """One table: a row per plant (ℓ) and variant, hybrid | model-free columns."""
    head = ("| plant | ℓ | variant | budget | hybrid: samples to 98 % | stabilised | final gap "
            "| model-free: samples to 98 % | stabilised | final gap |")
    lines = [head, "|" + "---|" * 10]
    keyed = {(r["plant"], r["ell"], r["variant"], r["method"]): r for r in rows}
    seen = []
    for r in rows:
        k = (r["plant"], r["ell"], r["variant"])
        if k not in seen:
            seen.append(k)
    seen.sort(key=lambda k: (k[0] == "synthetic", k[1] or 0.0))
    for plant, ell, variant in seen:
        cells = [plant, "–" if ell is None else f"{ell:g}", variant,
                 f"{keyed[(plant, ell, variant, METHODS[0])]['sample_budget']:,}"]
        for m in METHODS:
            r = keyed[(plant, ell, variant, m)]
            cells += [_fmt_samples(r["samples_to_98pct_median"]),
                      f"{100 * r['stabilised_rate']:.0f} %", _fmt_gap(r["final_gap_median"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/ablation"))
    parser.add_argument("--force", action="store_true", help="overwrite OUT's ablation files")
    parser.add_argument("--quick", action="store_true", help="a few runs and iterations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plant", default="cartpole", help="the pendulum experiment's plant")
    parser.add_argument("--pendulum-runs", type=int, default=10)
    parser.add_argument("--synthetic-runs", type=int, default=20)
    args = parser.parse_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    p_runs, s_runs, p_M, s_M = args.pendulum_runs, args.synthetic_runs, None, None
    if args.quick:
        p_runs, s_runs = QUICK["pendulum_runs"], QUICK["synthetic_runs"]
        p_M, s_M = QUICK["pendulum_M"], QUICK["synthetic_M"]
    out_json, out_md = args.out / "ablation.json", args.out / "ablation.md"
    if not args.force and (out_json.exists() or out_md.exists()):
        print(f"ablation: error: {args.out} holds results (--force to replace)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    rows: list[dict] = []
    timing: dict[str, float] = {}
    for name, search in variants(syn.PRESETS).items():
        r, timing[f"synthetic {name}"] = synthetic_rows(name, _cap(search, s_M), s_runs,
                                                        args.seed)
        rows += r
        print(f"synthetic {name}: {timing[f'synthetic {name}']:.0f} s", flush=True)
    for name, search in variants(pend.PRESETS).items():
        key = f"{args.plant} {name}"
        r, timing[key] = pendulum_rows(name, _cap(search, p_M), p_runs, args.seed, args.plant)
        rows += r
        print(f"{key}: {timing[key]:.0f} s", flush=True)
    wall = time.perf_counter() - t0
    table = markdown(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(out_json, {"seed": args.seed, "pendulum_runs": p_runs,
                          "synthetic_runs": s_runs, "ells": list(ELLS), "quick": args.quick,
                          "converge_fraction": 0.98, "rows": rows})
    out_md.write_text(table)
    write_json(args.out / "timing.json", {**timing, "total_s": wall})
    print(table, end="")
    print(f"wrote {out_json} and {out_md} ({wall:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
