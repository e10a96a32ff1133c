"""The directory of a sweep, written incrementally: marker, sweep file, manifest, one file
per finished unit (atomically), and at the end the summary (``summary.json`` and its table
``summary.parquet``, :func:`summary_table`) and timing (see :mod:`hybridpg_mj.jobs.sweep`
for the protocol)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from hybridpg_mj import __version__
from hybridpg_mj.errors import InputError
from hybridpg_mj.files import fs
from hybridpg_mj.files.outdir import (
    MARKER,
    TOOL,
    OutLock,
    _resolve,
    is_results_dir,
    read_marker,
    refuse_foreign,
)
from hybridpg_mj.files.tables import conform, declare, field, infer_column, table_bytes
from hybridpg_mj.jsonio import dumps, jsonable

MANIFEST = "manifest.json"
UNITS = "units"
SWEEP_FILE = "sweep.toml"


SUMMARY_TABLE = "summary.parquet"
SUMMARY_SCHEMA_VERSION = 2
"""Layout version of ``summary.parquet`` (its ``schema`` column)."""


def _is_record(rec: Any) -> bool:
    """Whether ``rec`` has the shape of a unit's record (anything else is run again)."""
    return (isinstance(rec, dict) and isinstance(rec.get("timing"), dict)
            and isinstance(rec["timing"].get("samples"), int)
            and "summary" in rec and (rec.get("error") is None or isinstance(rec["error"], str))
            and (rec["summary"] is None or isinstance(rec["summary"], dict)))


def _atomic_write(path: Path, text: str | bytes) -> None:
    """Write ``path`` whole or not at all, never through a link (tmp, fsync, rename)."""
    fs.write_bytes(path, text, sync=True)


class SweepDir:
    """The sweep directory, locked for this process while open."""

    def __init__(self, out: Path, plan: Any, resume: bool, force: bool,
                 tabulates: Callable[[str, Mapping], object] | None = None):
        """``plan``: a :class:`~hybridpg_mj.jobs.sweep.Plan` (units, hash, source, text);
        ``tabulates(kind, summary)``: raises unless a unit's summary is one of its kind (a
        unit file that fails it is run again)."""
        self.plan = plan
        self.tabulates = tabulates
        self.out = _resolve(out)
        self.lock = OutLock(self.out)
        self.lock.acquire()
        self._hold = None
        try:
            self._open(resume, force)
        except BaseException:
            self.close()
            raise

    def names(self) -> list[str]:
        """Every name this sweep writes in its directory (its marker lists them)."""
        return [SWEEP_FILE, MANIFEST, "summary.json", SUMMARY_TABLE, "timing.json", UNITS,
                *(f"{UNITS}/{u.id}.json" for u in self.plan.units)]

    def _open(self, resume: bool, force: bool) -> None:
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
                                 f"({str(manifest.get('plan_hash', '?'))[:12]}, this file: "
                                 f"{self.plan.hash[:12]}); use another --out or --force")
        elif nonempty and not force:
            assert manifest is not None
            state = manifest.get("status")
            hint = "pass --resume to continue it or " if state == "partial" else ""
            raise InputError(f"--out {out} holds a {state} sweep; {hint}pass --force to "
                             f"start over")
        elif nonempty:  # force: start over, if nothing in it is a user's
            refuse_foreign(out)
            fs.remove_tree(out)
        if not out.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        fs.make_dir(out)
        self._hold = fs.held(out)  # every write below goes through this descriptor
        self._hold.__enter__()
        self._mark()
        fs.make_dir(out / UNITS)
        for where in (out, out / UNITS):  # writes cut short by a kill (we hold the lock)
            fs.remove_dead_temps(where)
        for name in ("summary.json", SUMMARY_TABLE, "timing.json"):
            (out / name).unlink(missing_ok=True)  # a link is removed, never followed
        for u in self.plan.units:  # a unit's name taken by a directory or a link: refused
            path = out / UNITS / f"{u.id}.json"
            if os.path.lexists(path) and not path.is_file() or path.is_symlink():
                raise InputError(f"--out {out}: {UNITS}/{u.id}.json is not a file hybridpg "
                                 f"wrote (a directory or a link); remove it")
        _atomic_write(out / SWEEP_FILE, self.plan.text)
        self.done = self._load_done()
        self.write_manifest()

    def _mark(self) -> None:
        """The marker, listing every name the sweep writes (before it writes them)."""
        old = read_marker(self.out) or {}
        files = old.get("files") if isinstance(old.get("files"), list) else []
        _atomic_write(self.out / MARKER, json.dumps(
            {"tool": TOOL, "version": __version__, "kind": "sweep",
             "files": sorted({*files, *self.names()})}) + "\n")

    def _manifest(self) -> dict | None:
        m = fs.read_own_json(self.out / MANIFEST)
        return m if isinstance(m, dict) and m.get("kind") == "sweep" else None

    def _load_done(self) -> dict[str, dict]:
        """Finished units: a unit file whose config is the plan's (others are ignored)."""
        done = {}
        for u in self.plan.units:
            rec = fs.read_own_json(self.out / UNITS / f"{u.id}.json")  # never through a link
            if not _is_record(rec) or rec.get("died"):  # a dead worker's: run it again
                continue
            if rec["summary"] is not None and self.tabulates is not None:
                try:
                    self.tabulates(u.kind, rec["summary"])
                except Exception:  # noqa: BLE001  (edited by hand or damaged: run it again)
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

    def record(self, unit: Any, result: dict) -> None:
        """Persist one finished unit (atomically) and update the manifest."""
        rec = {"unit": unit.id, "kind": unit.kind, "config": unit.config, **result}
        _atomic_write(self.out / UNITS / f"{unit.id}.json", dumps(rec, indent=1) + "\n")
        self.done[unit.id] = json.loads(dumps(rec))
        self.write_manifest()

    def finish(self, timing: dict, rows_of: RowsOf) -> dict:
        """Write ``summary.parquet`` (its rows by ``rows_of``), ``summary.json`` and
        ``timing.json`` from the unit files; status complete."""
        points = []
        for u in self.plan.units:
            rec = self.done[u.id]
            points.append({"unit": u.id, "experiment": u.experiment + 1, "name": u.name,
                           "kind": u.kind, "preset": u.config["preset"], "point": u.point + 1,
                           "grid": u.grid, "overrides": u.overrides,
                           "error": rec["error"], "summary": rec["summary"]})
        summary = {"sweep_file": self.plan.source.name, "plan_hash": self.plan.hash,
                   "units": len(points), "points": points}
        # the table first: a summary.json is never without its summary.parquet
        _atomic_write(self.out / SUMMARY_TABLE,
                      table_bytes(summary_table(json.loads(dumps(summary)), rows_of)))
        _atomic_write(self.out / "summary.json", dumps(summary, indent=2) + "\n")
        units = {uid: self.done[uid]["timing"] for uid in sorted(self.done)}
        _atomic_write(self.out / "timing.json", dumps({**timing, "units": units}, indent=2)
                      + "\n")
        self.write_manifest("complete")
        return summary

    def close(self) -> None:
        if self._hold is not None:
            self._hold.__exit__(None, None, None)
            self._hold = None
        self.lock.release()


# ----------------------------------------------------------------------- summary.parquet

_HEAD = [field("schema", pa.int64()), field("unit", pa.string()),
         field("experiment", pa.int64()), field("point", pa.int64()),
         field("kind", pa.string()), field("name", pa.string()), field("preset", pa.string()),
         field("error", pa.string(), nullable=True)]
_TAIL = [field("method", pa.string(), nullable=True), field("ell", pa.float64(), nullable=True),
         field("task", pa.string(), nullable=True), field("start", pa.string(), nullable=True),
         *(field(k, pa.float64(), nullable=True) for k in (
             "stabilised_rate", "certified_rate", "improvement_median", "samples_median",
             "samples_to_98pct_median", "final_gap_median"))]
METRICS = {"stabilised_rate": None, "certified_rate": None,
           "improvement_median": -math.inf, "samples_median": math.inf,
           "samples_to_98pct_median": math.inf, "final_gap_median": math.inf}
"""The per-row metrics of ``summary.parquet`` and what a JSON ``null`` of each stands for
(the ``summary.json`` contract: an improvement quantile is null when it is −∞, a sample
count or a gap null when it is "never" or unbounded, ∞)."""


def summary_table(summary: Mapping, rows_of: RowsOf) -> pa.Table:
    """``summary.parquet`` of a sweep's ``summary.json`` object: one row per grid point ×
    the rows its experiment tabulates (``rows_of(kind, summary)``, the experiment's
    ``Experiment.sweep.rows``: a search experiment's methods, × ℓ for the synthetic family;
    a leaderboard's task × method × start).

    Columns: ``schema`` (int64, :data:`SUMMARY_SCHEMA_VERSION`), ``unit``, ``experiment``
    and ``point`` (1-based, as in ``summary.json``), ``kind``, ``name``, ``preset``,
    ``error`` (null unless the unit failed to run: then the point has one row, ``method``
    and the metrics null), then one column per grid key of any experiment, named by the
    dotted key (``search.eta``; null where the point's experiment has no such key; the type
    follows the values: int64, float64, bool, string or a list, and a key whose values mix
    kinds across experiments holds their JSON text), then ``method`` (string), ``ell``
    (float64; null but for a synthetic point), ``task`` and ``start`` (strings; null but for a
    benchmark point) and the :data:`METRICS` as float64 (null where the summary has no such
    number, e.g. ``samples_to_98pct_median`` of a synthetic point; −∞ / ∞ where
    ``summary.json`` writes null for them).  Strings are plain strings, not categoricals:
    the method and outcome sets are the experiments' (``runs.parquet``)."""
    points = list(summary["points"])
    keys: dict[str, None] = {}
    for p in points:
        keys.update(dict.fromkeys(p["grid"]))
    fixed = {f.name for f in _HEAD + _TAIL}
    grid_name = {k: (k if k not in fixed else f"grid.{k}") for k in keys}
    labels = ("method", "ell", "task", "start")
    rows: list[dict] = []
    for p in points:
        head = {"schema": SUMMARY_SCHEMA_VERSION, "unit": p["unit"],
                "experiment": p["experiment"], "point": p["point"], "kind": p["kind"],
                "name": p["name"], "preset": p["preset"], "error": p["error"]}
        grid = {k: p["grid"][k] if k in p["grid"] else None for k in keys}
        s = p["summary"]
        if s is None:
            rows.append({**head, "grid": grid, **dict.fromkeys(labels),
                         **dict.fromkeys(METRICS)})
            continue
        for e in rows_of(p["kind"], s):
            rows.append({**head, "grid": grid, **{k: e.get(k) for k in labels},
                         **{k: _metric(e, k) for k in METRICS}})
    columns = {f.name: [r[f.name] for r in rows] for f in _HEAD + _TAIL}
    grid_arrays = [_grid_column(grid_name[k], [r["grid"][k] for r in rows]) for k in keys]
    head = conform({f.name: columns[f.name] for f in _HEAD}, declare(_HEAD))
    tail = conform({f.name: columns[f.name] for f in _TAIL}, declare(_TAIL))
    fields = [*_HEAD, *(pa.field(grid_name[k], a.type) for k, a in zip(keys, grid_arrays,
                                                                      strict=True)), *_TAIL]
    return pa.Table.from_arrays([*head.columns, *grid_arrays, *tail.columns],
                                schema=declare(fields))


RowsOf = Callable[[str, Mapping], list[dict]]
"""``rows_of(kind, summary)``: the table rows of one point's summary (see
:class:`hybridpg_mj.experiments.protocol.Sweepable`)."""


def _metric(entry: Mapping, key: str) -> float | None:
    if key not in entry:
        return None
    v = entry[key]
    return METRICS[key] if v is None else float(v)


def _grid_column(name: str, values: list) -> pa.Array:
    try:
        return infer_column(name, values, categorical_strings=False)
    except TypeError:  # mixed kinds across experiments: their JSON text
        return pa.array([None if v is None else dumps(v) for v in values], type=pa.string())
