"""The directory of a sweep, written incrementally: marker, sweep file, manifest, one file
per finished unit (atomically), and at the end the summary and timing (see
:mod:`hybridpg_mj.jobs.sweep` for the protocol)."""

from __future__ import annotations

import itertools
import json
import os
import shutil
from pathlib import Path
from typing import Any

from hybridpg_mj import __version__
from hybridpg_mj.errors import InputError
from hybridpg_mj.files.outdir import MARKER, TOOL, OutLock, _resolve, is_results_dir
from hybridpg_mj.interrupts import deferred
from hybridpg_mj.jsonio import dumps, jsonable

MANIFEST = "manifest.json"
UNITS = "units"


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

    def __init__(self, out: Path, plan: Any, resume: bool, force: bool):
        """``plan``: a :class:`~hybridpg_mj.jobs.sweep.Plan` (units, hash, source, text)."""
        self.plan = plan
        self.out = _resolve(out)
        self.lock = OutLock(self.out)
        self.lock.acquire()
        try:
            self._open(resume, force)
        except BaseException:
            self.lock.release()
            raise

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

    def record(self, unit: Any, result: dict) -> None:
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
