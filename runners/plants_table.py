"""The README's table across plants: Figure 4's experiment on every built-in plant, headless.

    python runners/plants_table.py [--out results/plants] [--runs 10] [--seed 0]
                                   [--preset default] [--plants cartpole dmc-cartpole ...]
                                   [--force] [--quick]

Each row is exactly ``hybridpg pendulum --plant NAME --preset P --runs N --seed S --quiet``
(the same command path, so each card's settings for the preset apply; ``hybridpg plants``
lists them), written to ``OUT/NAME/``.  A plant whose optional package is missing is
listed as not available.  Prints the markdown table and writes ``OUT/plants.md`` and
``OUT/plants.json`` (strict JSON: ``null`` samples mean the median run never reached 98 %).
``--quick``: 2 runs of 3 iterations per plant (a smoke test, not a measurement).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

try:  # the project and its dependencies (the README's set-up); --help needs neither
    from hybridpg_mj.cli import main as cli_main
    from hybridpg_mj.errors import InputError
    from hybridpg_mj.files.fs import write_json
    from hybridpg_mj.jsonio import dumps
    from hybridpg_mj.plants import TASKS
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None


def run_plant(name: str, out: Path, args: argparse.Namespace) -> dict:
    """Run one plant's experiment (or reuse its finished results) and read its summary."""
    path = out / name
    argv = ["pendulum", "--plant", name, "--preset", args.preset, "--runs", str(args.runs),
            "--seed", str(args.seed), "--out", str(path), "--quiet", "--force"]
    if args.quick:
        argv[5:7] = ["--runs", "2", "--iterations", "3"]
    t0 = time.perf_counter()
    code = cli_main(argv)
    if code != 0:
        return {"plant": name, "available": False, "exit_status": code}
    summary = json.loads((path / "summary.json").read_text())
    return {"plant": name, "available": True, "wall_s": time.perf_counter() - t0,
            "command": "hybridpg " + " ".join([*argv[:-4], "--quiet"]), "settings":
            dict(TASKS[name].settings.get(args.preset, {})), "summary": summary}


def _samples(v) -> str:
    return "never" if v is None else f"{v:,.0f}".replace(",", " ")


def markdown(rows: list[dict]) -> str:
    """One line per plant: costs, available improvement, and per method the stabilised
    rate, the median improvement as a fraction of the available one and samples to 98 %."""
    head = ("| plant | card settings | C(K_lin) | C(K*) | available | hybrid stabilised | "
            "hybrid: median improvement / available | hybrid samples to 98 % | model-free "
            "stabilised | model-free samples to 98 % | box acceptance |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if not r["available"]:
            lines.append(f"| {r['plant']} | not available (exit {r['exit_status']}) |"
                         + " |" * 9)
            continue
        s = r["summary"]
        h, m = s["methods"]["hybrid"], s["methods"]["model_free"]
        avail = s["available_improvement"]
        frac = "—" if h["improvement_median"] is None or avail <= 0 else \
            f"{100 * h['improvement_median'] / avail:.1f} %"
        settings = ", ".join(f"{k}={v}" for k, v in r["settings"].get("search", {}).items())
        lines.append(
            f"| {r['plant']} | {settings or '—'} | {s['c_lin']:.3f} | {s['c_star']:.3f} | "
            f"{100 * avail:.3g} % | {100 * h['stabilised_rate']:.0f} % | {frac} | "
            f"{_samples(h['samples_to_98pct_median'])} | {100 * m['stabilised_rate']:.0f} % | "
            f"{_samples(m['samples_to_98pct_median'])} | "
            f"{100 * s['model_free_init_acceptance']:.2g} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("results/plants"))
    p.add_argument("--runs", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="default")
    cards = list(TASKS) if MISSING is None else None  # (--help without the project: no list)
    p.add_argument("--plants", nargs="+", default=cards, choices=cards)
    p.add_argument("--quick", action="store_true", help="2 runs of 3 iterations per plant")
    p.add_argument("--force", action="store_true",
                   help="replace OUT/plants.json and OUT/plants.md if they exist")
    args = p.parse_args(argv)
    if MISSING is not None:
        p.exit(2, f"{p.prog}: error: {MISSING}; see the README's set-up\n")
    if (args.out / "plants.json").exists() and not args.force:
        print(f"plants_table: {args.out} has results (use --force)", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        rows = [run_plant(name, args.out, args) for name in args.plants]
    except InputError as err:
        print(f"plants_table: {err}", file=sys.stderr)
        return 2
    table = markdown(rows)
    write_json(args.out / "plants.json", {"preset": args.preset, "runs": args.runs,
                                          "seed": args.seed, "rows": rows})
    (args.out / "plants.md").write_text(table + "\n")
    print(table)
    print(dumps({r["plant"]: round(r.get("wall_s", 0.0), 1) for r in rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
