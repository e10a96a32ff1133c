"""One work unit of a sweep: one experiment at one grid point, run whole in a worker."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

from hybridpg_mj import experiments
from hybridpg_mj.config import from_dict
from hybridpg_mj.errors import InputError
from hybridpg_mj.jobs.memo import optimum_memo
from hybridpg_mj.jsonio import jsonable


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
    work: float = 0.0
    """Estimated cost (:attr:`~hybridpg_mj.experiments.protocol.Sweepable.work`): a sweep
    starts the largest first; it changes no result."""



def execute_unit(kind: str, config: dict, threads: int | None, cache: bool = True) -> dict:
    """Run one unit (in a worker) and return its JSON-ready record.

    ``threads`` sets the rollout threads where the config has them and leaves them to the
    machine (None); the results do not depend on it.
    """
    import dataclasses

    exp = experiments.load(kind)
    data = {k: v for k, v in config.items() if k != "experiment"}
    has_threads = "threads" in {f.name for f in dataclasses.fields(exp.config_type)}
    if has_threads and data.get("threads") is None and threads is not None:
        data["threads"] = threads
    cfg = from_dict(exp.config_type, data)
    t0 = time.perf_counter()
    try:
        with optimum_memo(cache):
            res = exp.run(cfg, None)
        summary, error = jsonable(exp.summarise(res)), None
        samples, eval_samples = exp.sweep.samples(res)
    except InputError as err:
        summary, error, samples, eval_samples = None, " ".join(str(err).split()), 0, 0
    except (Exception, SystemExit) as err:  # noqa: BLE001  (a failed unit, not a failed sweep)
        summary, samples, eval_samples = None, 0, 0
        error = f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]
    return {"summary": summary, "error": error,
            "timing": {"wall_s": time.perf_counter() - t0, "samples": samples,
                       "eval_samples": eval_samples,
                       "threads": getattr(cfg, "threads", None),
                       "pid": os.getpid(), "host": os.uname().nodename}}


def failed_record(reason: str) -> dict:
    """The record of a unit that did not run to its end (its worker died): an error and no
    summary, in the shape :func:`execute_unit` returns; ``--resume`` runs it again."""
    return {"summary": None, "error": reason, "died": True,
            "timing": {"wall_s": 0.0, "samples": 0, "eval_samples": 0, "threads": None,
                       "pid": None, "host": os.uname().nodename}}
