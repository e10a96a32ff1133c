"""``hybridpg sweep FILE.toml --out DIR``: grids of experiments as independent, resumable units.

(One module: the file schema, its validation, the unit plan, the directory protocol and
the loop that runs it, :func:`run_sweep`, are one contract read top to bottom; the
backends and the maps are apart, and the command line only parses and prints.)

The sweep file (TOML; JSON also read) is a list of experiments, each a preset plus fixed
settings plus a grid::

    [[experiment]]
    kind = "pendulum"              # a registered experiment: pendulum, synthetic, benchmark
    name = "eta-r"                 # optional label (default: "<kind>-<index>")
    plant = "cartpole"             # any other key is a config field (as in config.json) ...
    preset = "default"             # ... except preset, the starting config (default "default")
    runs = 4
    seed = 3
    set = { "search.M" = 8 }       # dotted config keys, fixed for every grid point
    grid = { "search.eta" = [5e-4, 1e-3], "search.r" = [1e-3, 1e-2] }

``grid`` is the Cartesian product of its keys in the order written, the last varying fastest;
no ``grid`` means one point.  Top-level keys: ``experiment`` (required) and ``description``.
Every point is resolved to a full config and validated before anything is written; an error
is one line naming the experiment, the point and the key (exit status 2).

**Units.** A work unit is one experiment x one grid point: one config, run whole (every
method, all its ``runs``) by the experiment's pure ``run``.  A grid over ``seed`` is how a
sweep gets more seeds; runs are not split further, because a run's randomness is keyed by
``(seed, method, run index)`` but the summary's quantiles need every run of a seed, and the
model-free starting gains of a pendulum seed are one sequential draw.  A leaderboard
(``kind = "benchmark"``) is split by a grid over ``tasks`` (one card per unit, e.g.
``grid = { tasks = [["cartpole"], ["double-cartpole"]] }``): a task's best known ``C*`` is
taken over every run on it, so a unit must hold all of a task's methods and seeds.  A unit's
result is a function of its config alone (not of the backend, the worker count or the
rollout threads), so any schedule gives the same ``summary.json`` (tested: 1 vs 2 workers,
local vs Ray).  The units start largest first, by their experiment's estimate of their cost
(:func:`schedule`), so that the last unit to finish is a short one.

**The directory** (written incrementally, so not swapped in whole like ``ResultsDir``)::

    DIR/.hybridpg-results   marker (a directory this tool wrote)
    DIR/sweep.toml          the sweep file, copied at start
    DIR/manifest.json       {"status": "partial" | "complete", "plan_hash", "units", "done",
                             "plan": [{unit, kind, name, grid, overrides, sample_budget}]}
    DIR/units/<unit>.json   one per finished unit, written atomically (tmp + fsync + rename)
    DIR/summary.json        when complete: one entry per grid point (its grid values, every
                            override from the preset, the experiment's summary)
    DIR/timing.json         when complete: wall times, env-steps, backend (machine dependent)

``--resume`` reruns only units without a file; it refuses a directory whose plan (the hash of
every unit's full config) differs from the sweep file's.  A unit file is the only record of a
unit, and ``summary.json`` is always assembled from the unit files, so a sweep killed at any
moment (even SIGKILL) and resumed gives the summary of an uninterrupted one.

A unit whose experiment refuses its config at run time (an ``InputError``, e.g. no stabilising
box gain found) is recorded with ``"error"`` and no summary; the sweep goes on.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridpg_mj import experiments
from hybridpg_mj.config import flatten, from_dict, load_file, nest, read_user_file, to_dict
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.protocol import build_config, check_config
from hybridpg_mj.jobs.units import Unit
from hybridpg_mj.jsonio import dumps, jsonable

RESERVED = ("kind", "name", "preset", "set", "grid")
TOP_LEVEL = ("experiment", "description")
MAX_UNITS = 100_000


def sweep_kinds() -> list[str]:
    """The experiments a sweep can run: those whose spec says how (``Experiment.sweep``)."""
    return [k for k in experiments.EXPERIMENTS if experiments.load(k).sweep is not None]


# ----------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class Plan:
    source: Path
    text: str
    units: list[Unit]

    @property
    def hash(self) -> str:
        return _digest([[u.id, u.config] for u in self.units])

    @property
    def sample_budget(self) -> int:
        return sum(u.sample_budget for u in self.units)


def _digest(obj: Any) -> str:
    text = json.dumps(jsonable(obj), sort_keys=True, allow_nan=False, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def sample_budget(kind: str, config: Any) -> int:
    """Search samples of one unit if no run stops early."""
    return experiments.load(kind).sweep.budget(config)


def unit_work(kind: str, config: Any) -> float:
    """The estimated cost of one unit (its experiment's ``sweep.work``, else its budget)."""
    sweep = experiments.load(kind).sweep
    return float(sweep.work(config) if sweep.work is not None else sweep.budget(config))


def schedule(units: list[Unit]) -> list[Unit]:
    """``units`` in the order a sweep starts them: the largest estimated cost first (ties in
    the file's order), so that no long unit is left to run alone at the end."""
    return sorted(units, key=lambda u: -u.work)


def load_plan(path: Path) -> Plan:
    """Read and validate a sweep file; every unit's config is resolved and validated."""
    path = Path(path)
    text = read_user_file(path, "sweep file")
    try:
        data = load_file(path, what="sweep file")
    except InputError as err:
        raise InputError(str(err).replace("--config", "sweep file", 1)) from None
    where = f"sweep file {path}"
    for key in data:
        if key not in TOP_LEVEL:
            raise InputError(f"{where}: unknown top-level key {key!r} (known: "
                             f"{', '.join(TOP_LEVEL)})")
    entries = data.get("experiment")
    if not isinstance(entries, list) or not entries \
            or not all(isinstance(e, Mapping) for e in entries):
        raise InputError(f"{where}: needs at least one [[experiment]] table")
    units: list[Unit] = []
    for i, entry in enumerate(entries):
        at = f"{where}: experiment {i + 1}"
        kind = entry.get("kind")
        if not (isinstance(kind, str) and kind in experiments.EXPERIMENTS
                and experiments.load(kind).sweep is not None):
            raise InputError(f"{at}: kind must be one of {', '.join(sweep_kinds())}, got "
                             f"{kind!r}"[:300])
        at = f"{at} ({kind})"
        exp = experiments.load(kind)
        preset = entry.get("preset", "default")
        if not isinstance(preset, str) or preset not in exp.presets:
            raise InputError(f"{at}: preset must be one of {', '.join(exp.presets)}, got "
                             f"{preset!r}")
        name = entry.get("name", f"{kind}-{i + 1}")
        if not isinstance(name, str) or not name:
            raise InputError(f"{at}: name must be a non-empty string, got {name!r}")
        fixed = flatten({k: v for k, v in entry.items() if k not in RESERVED})
        for key in ("set", "grid"):
            if key in entry and not isinstance(entry[key], Mapping):
                raise InputError(f"{at}: {key} must be a table of dotted config keys, got "
                                 f"{entry[key]!r}")
        for key, value in flatten(entry.get("set", {})).items():
            if key in fixed:
                raise InputError(f"{at}: {key} is given twice (as a key and in set)")
            fixed[key] = value
        grid = _grid(entry, fixed, at)
        count = math.prod(len(v) for v in grid.values())  # counted before anything is built
        if len(units) + count > MAX_UNITS:
            raise InputError(f"{where}: {len(units) + count:,} units (grid "
                             f"{' x '.join(str(len(v)) for v in grid.values()) or '1'}), more "
                             f"than {MAX_UNITS}; split the sweep")
        for j, values in enumerate(itertools.product(*grid.values())):
            point = dict(zip(grid, values, strict=True))
            overrides = {**fixed, **point}
            label = (f"{at}, point {j + 1} {json.dumps(point, default=str)}" if grid
                     else at)  # NaN shown as NaN
            try:
                config = build_config(exp, preset, [nest(overrides)])
                check_config(exp, config)
            except InputError as err:
                raise InputError(f"{label}: {err}") from None
            doc = {"experiment": kind, **to_dict(config)}
            uid = f"e{i + 1:02d}-p{j + 1:04d}-{_digest(doc)[:10]}"
            units.append(Unit(uid, kind, i, name, j, point, overrides, doc,
                              sample_budget(kind, config), unit_work(kind, config)))
            if len(units) > MAX_UNITS:
                raise InputError(f"{where}: more than {MAX_UNITS} units")
    return Plan(path, text, units)


def _grid(entry: Mapping, fixed: Mapping, at: str) -> dict[str, list]:
    if "grid" not in entry:
        return {}
    grid = flatten(entry["grid"])
    if not grid:
        raise InputError(f"{at}: grid is empty (leave it out for a single point)")
    for key, values in grid.items():
        if not isinstance(values, list):
            raise InputError(f"{at}: grid key {key} must be a list of values, got {values!r}")
        if not values:
            raise InputError(f"{at}: grid key {key} has no values")
        if key in fixed:
            raise InputError(f"{at}: {key} is both fixed and in the grid")
    return grid


def format_plan(plan: Plan) -> str:
    """``--print-plan``: one line per unit (its grid point, its runs as its config counts
    them, e.g. ``runs=4 per method (8 in all)``, and its sample budget) and the totals."""
    lines = []
    for u in plan.units:
        grid = " ".join(f"{k}={dumps(v)}" for k, v in u.grid.items()) or "(single point)"
        exp = experiments.load(u.kind)
        config = from_dict(exp.config_type, _fields(u.config))
        lines.append(f"{u.id}  {u.name:<16} {grid}  runs={config.runs} "
                     f"{exp.sweep.per(config)} ({exp.sweep.runs(config)} in all)  "
                     f"budget={u.sample_budget:,}")
    lines.append(f"{len(plan.units)} units, sample budget {plan.sample_budget:,} "
                 f"(search samples if no run stops early), plan {plan.hash[:12]}")
    return "\n".join(lines)


def _fields(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k != "experiment"}


# ----------------------------------------------------------------------------- the loop


@dataclass(frozen=True)
class SweepOutcome:
    """What :func:`run_sweep` returns."""

    out: Path
    summary: dict
    """The sweep's ``summary.json`` object."""
    ran: int
    """Units run by this call."""
    resumed: int
    """Units found done in ``out`` (``resume``)."""
    wall_s: float
    mujoco_warnings: int = 0
    """MuJoCo's warnings in the units this call ran in worker processes (each a simulation
    of a failing gain, counted as diverged)."""

    @property
    def failed(self) -> list[dict]:
        """The points whose unit failed (each with its ``error``)."""
        return [p for p in self.summary["points"] if p["error"] is not None]


def run_sweep(plan: Plan, out: Path, *, resume: bool = False, force: bool = False,
              backend: str = "local", workers: int | None = None,
              local_pool: str = "process", unit_threads: int | None = None,
              ray_address: str | None = None, cache: bool = True,
              quiet: bool = False) -> SweepOutcome:
    """Run the units of ``plan`` not yet done in the sweep directory ``out`` on ``backend``
    (:func:`hybridpg_mj.jobs.backends.make_backend` takes the rest), record each as it
    finishes, and write the summary when all are done.  ``quiet``: no progress bar and no
    resume line on stderr."""
    import sys
    import time

    from hybridpg_mj.files.sweepdir import SweepDir
    from hybridpg_mj.jobs import backends
    from hybridpg_mj.jobs.progress import UnitProgress

    if backend == "ray":
        backends.require_ray()
    elif ray_address is not None:
        raise InputError("--ray-address needs --backend ray")
    d = SweepDir(out, plan, resume, force, tabulates=experiments.sweep_rows)
    try:
        todo = schedule([u for u in plan.units if u.id not in d.done])
        if not quiet and d.done:
            print(f"resuming {d.out}: {len(d.done)} of {len(plan.units)} units done, "
                  f"{len(todo)} to run", file=sys.stderr)
        runner = backends.make_backend(backend, workers, local_pool, unit_threads,
                                       ray_address, cache=cache)
        progress = UnitProgress(len(plan.units), len(d.done), quiet,
                                f"sweep {plan.source.stem}")
        t0 = time.perf_counter()
        try:
            for unit, result in runner.run(todo):
                d.record(unit, result)
                progress.update(result["timing"]["samples"]
                                + (result["timing"]["eval_samples"] or 0))
        finally:
            progress.close()
        wall = time.perf_counter() - t0
        ran = [d.done[u.id]["timing"] for u in todo]
        warned = sum(t.get("mujoco_warnings", 0) for t in ran)
        summary = d.finish({
            "backend": backend, **runner.describe(), "wall_s": wall,
            "units_run": len(todo), "units_skipped": len(plan.units) - len(todo),
            "samples": sum(t["samples"] for t in ran),
            "eval_samples": sum(t["eval_samples"] or 0 for t in ran),
            "unit_wall_s_sum": sum(t["wall_s"] for t in ran),
            "mujoco_warnings": warned}, experiments.sweep_rows)
    finally:
        d.close()
    return SweepOutcome(d.out, summary, len(todo), len(plan.units) - len(todo), wall, warned)
