"""``hybridpg sweep FILE.toml --out DIR``: grids of experiments as independent, resumable units.

(About 550 lines: the file schema, its validation, the unit plan, the directory protocol and
the command are one contract read top to bottom; the backends and the maps are apart.)

The sweep file (TOML; JSON also read) is a list of experiments, each a preset plus fixed
settings plus a grid::

    [[experiment]]
    kind = "pendulum"              # a registered experiment: pendulum, synthetic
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

**Units.** A work unit is one experiment x one grid point: one config, run whole (both
methods, all its ``runs``) by the experiment's pure ``run``.  A grid over ``seed`` is how a
sweep gets more seeds; runs are not split further, because a run's randomness is keyed by
``(seed, method, run index)`` but the summary's quantiles need every run of a seed, and the
model-free starting gains of a pendulum seed are one sequential draw.  A unit's result is a
function of its config alone (not of the backend, the worker count or the rollout threads), so
any schedule gives the same ``summary.json`` (tested: 1 vs 2 workers, local vs Ray).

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

import argparse
import hashlib
import itertools
import json
import os
import shutil
import sys
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridpg_mj import __version__
from hybridpg_mj.config import from_dict, load_file, to_dict
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.protocol import build_config
from hybridpg_mj.interrupts import deferred
from hybridpg_mj.jsonio import dumps, jsonable

RESERVED = ("kind", "name", "preset", "set", "grid")
TOP_LEVEL = ("experiment", "description")
MAX_UNITS = 100_000
MANIFEST = "manifest.json"
UNITS = "units"


# ----------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class Unit:
    """One experiment at one grid point: a full, validated config."""

    id: str
    kind: str
    experiment: int
    """Index of the experiment in the sweep file."""
    name: str
    point: int
    """Index of the grid point within its experiment."""
    grid: dict
    """This point's grid values (dotted key -> value)."""
    overrides: dict
    """Every setting the file gives, grid included (dotted key -> value)."""
    config: dict
    """The ``config.json`` document: ``{"experiment": kind, **config}``."""
    sample_budget: int
    """Search samples if no run stops early (evaluation rollouts not counted)."""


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


def _flatten(data: Mapping, prefix: str = "") -> dict:
    """``{"search": {"M": 8}, "runs": 4}`` -> ``{"search.M": 8, "runs": 4}`` (dotted keys
    kept as they are)."""
    out: dict = {}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{full}."))
        else:
            out[full] = value
    return out


def _nest(flat: Mapping) -> dict:
    out: dict = {}
    for key, value in flat.items():
        node = out
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"{key}: {part} is set both as a value and as a table")
        if isinstance(node.get(last), dict):
            raise InputError(f"{key} is set both as a value and as a table")
        node[last] = value
    return out


def _runs_per_unit(config: Any) -> int:
    """Runs one unit advances: both methods x runs (x ells for the synthetic family)."""
    return 2 * config.runs * len(getattr(config, "ells", (None,)))


def sample_budget(config: Any) -> int:
    s = config.search
    return _runs_per_unit(config) * s.M * s.rollouts_per_iteration * s.T


def load_plan(path: Path) -> Plan:
    """Read and validate a sweep file; every unit's config is resolved and validated."""
    from hybridpg_mj.experiments.commands import EXPERIMENTS

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise InputError(f"sweep file {path}: {err.strerror or err}") from None
    try:
        data = load_file(path)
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
        if not isinstance(kind, str) or kind not in EXPERIMENTS:
            raise InputError(f"{at}: kind must be one of {', '.join(EXPERIMENTS)}, got "
                             f"{kind!r}")
        at = f"{at} ({kind})"
        exp = EXPERIMENTS[kind]()
        preset = entry.get("preset", "default")
        if not isinstance(preset, str) or preset not in exp.presets:
            raise InputError(f"{at}: preset must be one of {', '.join(exp.presets)}, got "
                             f"{preset!r}")
        name = entry.get("name", f"{kind}-{i + 1}")
        if not isinstance(name, str) or not name:
            raise InputError(f"{at}: name must be a non-empty string, got {name!r}")
        fixed = _flatten({k: v for k, v in entry.items() if k not in RESERVED})
        for key in ("set", "grid"):
            if key in entry and not isinstance(entry[key], Mapping):
                raise InputError(f"{at}: {key} must be a table of dotted config keys, got "
                                 f"{entry[key]!r}")
        for key, value in _flatten(entry.get("set", {})).items():
            if key in fixed:
                raise InputError(f"{at}: {key} is given twice (as a key and in set)")
            fixed[key] = value
        grid = _grid(entry, fixed, at)
        for j, values in enumerate(itertools.product(*grid.values())):
            point = dict(zip(grid, values, strict=True))
            overrides = {**fixed, **point}
            label = f"{at}, point {j + 1} {dumps(point)}" if grid else at
            try:
                config = build_config(exp, preset, [_nest(overrides)])
                config.validate()
            except InputError as err:
                raise InputError(f"{label}: {err}") from None
            doc = {"experiment": kind, **to_dict(config)}
            uid = f"e{i + 1:02d}-p{j + 1:04d}-{_digest(doc)[:10]}"
            units.append(Unit(uid, kind, i, name, j, point, overrides, doc,
                              sample_budget(config)))
            if len(units) > MAX_UNITS:
                raise InputError(f"{where}: more than {MAX_UNITS} units")
    return Plan(path, text, units)


def _grid(entry: Mapping, fixed: Mapping, at: str) -> dict[str, list]:
    if "grid" not in entry:
        return {}
    grid = _flatten(entry["grid"])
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
    """``--print-plan``: one line per unit and the totals."""
    lines = []
    for u in plan.units:
        grid = " ".join(f"{k}={dumps(v)}" for k, v in u.grid.items()) or "(single point)"
        lines.append(f"{u.id}  {u.name:<16} {grid}  runs={_runs_per_unit_doc(u)}  "
                     f"budget={u.sample_budget:,}")
    lines.append(f"{len(plan.units)} units, sample budget {plan.sample_budget:,} "
                 f"(search samples if no run stops early), plan {plan.hash[:12]}")
    return "\n".join(lines)


def _runs_per_unit_doc(u: Unit) -> int:
    return 2 * u.config["runs"] * len(u.config.get("ells", [None]))


# ----------------------------------------------------------------------------- one unit


def execute_unit(kind: str, config: dict, threads: int | None) -> dict:
    """Run one unit (in a worker) and return its JSON-ready record.

    ``threads`` sets the rollout threads where the config leaves them to the machine (None);
    the results do not depend on it.
    """
    from hybridpg_mj.experiments.commands import EXPERIMENTS

    exp = EXPERIMENTS[kind]()
    data = {k: v for k, v in config.items() if k != "experiment"}
    if data.get("threads") is None and threads is not None:
        data["threads"] = threads
    cfg = from_dict(exp.config_type, data)
    t0 = time.perf_counter()
    try:
        res = exp.run(cfg, None)
        summary, error = jsonable(exp.summarise(res)), None
        samples = int(res.search.samples[:, -1].sum())
        eval_samples = int(res.search.eval_samples.sum())
    except InputError as err:
        summary, error, samples, eval_samples = None, " ".join(str(err).split()), 0, 0
    return {"summary": summary, "error": error,
            "timing": {"wall_s": time.perf_counter() - t0, "samples": samples,
                       "eval_samples": eval_samples, "threads": cfg.threads,
                       "pid": os.getpid(), "host": os.uname().nodename}}


# ----------------------------------------------------------------------------- the directory


def _atomic_write(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all (tmp file, fsync, rename)."""
    tmp = path.parent / f".{path.name}.tmp-{os.getpid()}"
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    with deferred():
        os.replace(tmp, path)


class SweepDir:
    """The sweep directory, locked for this process while open."""

    def __init__(self, out: Path, plan: Plan, resume: bool, force: bool):
        from hybridpg_mj.experiments import results

        self.plan = plan
        self.out = results._resolve(out)
        self.lock = results.OutLock(self.out)
        self.lock.acquire()
        try:
            self._open(resume, force)
        except BaseException:
            self.lock.release()
            raise

    def _open(self, resume: bool, force: bool) -> None:
        from hybridpg_mj.experiments.results import MARKER, TOOL, is_results_dir

        out = self.out
        nonempty = out.is_dir() and any(out.iterdir())
        if nonempty and not is_results_dir(out):
            raise InputError(f"--out {out} is not empty and was not written by hybridpg (no "
                             f"{MARKER} in it): choose another --out")
        manifest = self._manifest() if nonempty else None
        if nonempty and manifest is None and not force:
            raise InputError(f"--out {out} holds results that are not a sweep; pass --force "
                             f"to replace them")
        if nonempty and resume and manifest is not None:
            if manifest.get("plan_hash") != self.plan.hash:
                raise InputError(f"--out {out} was started from a different sweep plan "
                                 f"({manifest.get('plan_hash', '?')[:12]}, this file: "
                                 f"{self.plan.hash[:12]}); use another --out or --force")
        elif nonempty and not force:
            assert manifest is not None
            state = manifest.get("status")
            hint = "pass --resume to continue it or " if state == "partial" else ""
            raise InputError(f"--out {out} holds a {state} sweep; {hint}pass --force to "
                             f"start over")
        elif nonempty:  # force: start over
            with deferred():
                shutil.rmtree(out)
        with deferred():
            (out / UNITS).mkdir(parents=True, exist_ok=True)
        marker = out / MARKER
        if not marker.exists():
            _atomic_write(marker, json.dumps({"tool": TOOL, "version": __version__}) + "\n")
        for tmp in itertools.chain(out.glob(".*.tmp-*"), (out / UNITS).glob(".*.tmp-*")):
            tmp.unlink(missing_ok=True)  # a write cut short by a kill (we hold the lock)
        (out / "summary.json").unlink(missing_ok=True)
        (out / "timing.json").unlink(missing_ok=True)
        _atomic_write(out / "sweep.toml", self.plan.text)
        self.done = self._load_done()
        self.write_manifest()

    def _manifest(self) -> dict | None:
        try:
            m = json.loads((self.out / MANIFEST).read_text())
        except (OSError, ValueError):
            return None
        return m if isinstance(m, dict) and m.get("kind") == "sweep" else None

    def _load_done(self) -> dict[str, dict]:
        """Finished units: a unit file whose config is the plan's (others are ignored)."""
        done = {}
        for u in self.plan.units:
            try:
                rec = json.loads((self.out / UNITS / f"{u.id}.json").read_text())
            except (OSError, ValueError):
                continue
            if rec.get("config") == jsonable(u.config):
                done[u.id] = rec
        return done

    def write_manifest(self, status: str = "partial") -> None:
        plan = [{"unit": u.id, "kind": u.kind, "name": u.name, "grid": u.grid,
                 "overrides": u.overrides, "sample_budget": u.sample_budget}
                for u in self.plan.units]
        _atomic_write(self.out / MANIFEST, dumps({
            "kind": "sweep", "status": status, "version": __version__,
            "sweep_file": self.plan.source.name, "plan_hash": self.plan.hash,
            "units": len(self.plan.units), "done": len(self.done),
            "sample_budget": self.plan.sample_budget, "plan": plan}, indent=2) + "\n")

    def record(self, unit: Unit, result: dict) -> None:
        """Persist one finished unit (atomically) and update the manifest."""
        rec = {"unit": unit.id, "kind": unit.kind, "config": unit.config, **result}
        _atomic_write(self.out / UNITS / f"{unit.id}.json", dumps(rec, indent=1) + "\n")
        self.done[unit.id] = json.loads(dumps(rec))
        self.write_manifest()

    def finish(self, timing: dict) -> dict:
        """Write ``summary.json`` and ``timing.json`` from the unit files; status complete."""
        points = []
        for u in self.plan.units:
            rec = self.done[u.id]
            points.append({"unit": u.id, "experiment": u.experiment + 1, "name": u.name,
                           "kind": u.kind, "preset": u.config["preset"], "point": u.point + 1,
                           "grid": u.grid, "overrides": u.overrides,
                           "error": rec["error"], "summary": rec["summary"]})
        summary = {"sweep_file": self.plan.source.name, "plan_hash": self.plan.hash,
                   "units": len(points), "points": points}
        _atomic_write(self.out / "summary.json", dumps(summary, indent=2) + "\n")
        units = {uid: self.done[uid]["timing"] for uid in sorted(self.done)}
        _atomic_write(self.out / "timing.json", dumps({**timing, "units": units}, indent=2)
                      + "\n")
        self.write_manifest("complete")
        return summary

    def close(self) -> None:
        self.lock.release()


# ----------------------------------------------------------------------------- progress


class UnitProgress:
    """One bar over units (ETA, env-steps/s); silent when quiet or not a terminal."""

    def __init__(self, total: int, done: int, quiet: bool, desc: str):
        from hybridpg_mj.experiments.progress import _stderr_is_terminal

        self.bar = None
        self.samples = 0
        self.t0 = time.perf_counter()
        if not quiet and _stderr_is_terminal():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, desc=desc, unit="unit",
                            file=sys.stderr, dynamic_ncols=True, smoothing=0)

    def update(self, steps: int) -> None:
        self.samples += steps
        if self.bar is not None:
            rate = self.samples / max(time.perf_counter() - self.t0, 1e-9)
            self.bar.set_postfix_str(f"{rate:,.0f} samples/s", refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


# ----------------------------------------------------------------------------- the command


def register_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="grids of experiments as resumable units (local or Ray)")
    p.add_argument("file", type=Path, help="the sweep file (TOML; see the README)")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep directory (default: results/sweep-<file name>)")
    p.add_argument("--print-plan", action="store_true",
                   help="list the units and their sample budgets, and exit")
    p.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out: run only the units without a file")
    p.add_argument("--force", action="store_true",
                   help="replace --out if it holds a sweep this tool wrote")
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--workers", type=_positive, default=None,
                   help="units run at once (default: the machine's cores; Ray: the "
                        "cluster's CPUs)")
    p.add_argument("--local-pool", choices=("process", "thread"), default="process",
                   help="local backend: worker processes (default, measured faster) or "
                        "threads")
    p.add_argument("--unit-threads", type=_positive, default=None,
                   help="rollout threads of a unit whose config leaves threads unset "
                        "(default: cores / workers locally, 1 on Ray)")
    p.add_argument("--ray-address", default=None,
                   help="join this Ray cluster (default: start a local Ray instance)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(func=cmd_sweep)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 1 <= value <= 4096:
        raise argparse.ArgumentTypeError(f"must be in [1, 4096], got {value}")
    return value


def cmd_sweep(args: argparse.Namespace) -> int:
    from hybridpg_mj.experiments import sweep_backends as backends

    plan = load_plan(args.file)
    if args.print_plan:
        print(format_plan(plan))
        return 0
    if args.backend == "ray":
        backends.require_ray()
    elif args.ray_address is not None:
        raise InputError("--ray-address needs --backend ray")
    out = args.out or Path("results") / f"sweep-{args.file.stem}"
    d = SweepDir(out, plan, args.resume, args.force)
    try:
        todo = [u for u in plan.units if u.id not in d.done]
        if not args.quiet and d.done:
            print(f"resuming {d.out}: {len(d.done)} of {len(plan.units)} units done, "
                  f"{len(todo)} to run", file=sys.stderr)
        backend = backends.make_backend(args.backend, args.workers, args.local_pool,
                                        args.unit_threads, args.ray_address)
        progress = UnitProgress(len(plan.units), len(d.done), args.quiet,
                                f"sweep {args.file.stem}")
        t0 = time.perf_counter()
        try:
            for unit, result in backend.run(todo):
                d.record(unit, result)
                progress.update(result["timing"]["samples"] + result["timing"]["eval_samples"])
        finally:
            progress.close()
        wall = time.perf_counter() - t0
        ran = [d.done[u.id]["timing"] for u in todo]
        summary = d.finish({
            "backend": args.backend, **backend.describe(), "wall_s": wall,
            "units_run": len(todo), "units_skipped": len(plan.units) - len(todo),
            "samples": sum(t["samples"] for t in ran),
            "eval_samples": sum(t["eval_samples"] for t in ran),
            "unit_wall_s_sum": sum(t["wall_s"] for t in ran)})
    finally:
        d.close()
    if not args.quiet:
        print(table(summary))
        print(f"sweep: {d.out}/summary.json ({len(todo)} units run, "
              f"{len(plan.units) - len(todo)} resumed, {wall:.1f} s)")
    return 0


def table(summary: dict) -> str:
    """A short text table: per point, each method's stabilised rate."""
    lines = []
    for p in summary["points"]:
        grid = " ".join(f"{k}={dumps(v)}" for k, v in p["grid"].items())
        if p["error"] is not None:
            lines.append(f"{p['name']:<16} {grid}  error: {p['error']}")
            continue
        lines.append(f"{p['name']:<16} {grid}  {_rates(p['kind'], p['summary'])}")
    return "\n".join(lines)


def _rates(kind: str, s: dict) -> str:
    parts = []
    for method, m in s["methods"].items():
        rows: Iterable[dict] = m if isinstance(m, list) else [m]
        rate = [r["stabilised_rate"] for r in rows]
        parts.append(f"{method} stabilised {sum(rate) / len(rate):.0%}")
    return ", ".join(parts)
