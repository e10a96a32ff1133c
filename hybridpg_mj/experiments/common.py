"""What the experiments share: the methods, the improvement metric, versions and timing."""

from __future__ import annotations

import numpy as np

METHODS = ("hybrid", "model_free")
"""The two methods of every experiment: ``K_0 = K_lin`` and a model-free start."""


def improvement(c_lin: np.ndarray | float, cost: np.ndarray | float) -> np.ndarray:
    """``(C(K_lin) − C) / C(K_lin)`` elementwise; ``−inf`` where ``C`` is infinite (a failed
    run); ``1`` where only ``C(K_lin)`` is infinite (the limit of the ratio); ``nan`` where
    ``C(K_lin) = 0`` (no improvement is defined)."""
    c_lin = np.asarray(c_lin, dtype=float)
    cost = np.asarray(cost, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(c_lin > 0, (c_lin - cost) / np.where(c_lin > 0, c_lin, 1.0), np.nan)
    out = np.where(np.isfinite(c_lin), ratio, 1.0)
    return np.where(np.isfinite(cost), out, -np.inf)


def versions() -> dict[str, str]:
    """Versions of this package and of the libraries that shape its numbers."""
    import mujoco
    import scipy

    import hybridpg_mj

    return {"hybridpg_mj": hybridpg_mj.__version__, "mujoco": mujoco.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__}


def timing_record(wall_time: dict, samples: np.ndarray, eval_samples: np.ndarray) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent).

    ``samples``: ``(runs,)`` search samples; ``eval_samples``: ``(runs,)`` evaluation ones.
    """
    steps = int(np.sum(samples) + np.sum(eval_samples))
    return {**wall_time, "search_env_steps": steps,
            "search_env_steps_per_s": steps / max(wall_time["search_s"], 1e-9)}


CURVE_KEYS = ("cost_curve", "K_curve", "grad_norm_curve", "outcome_curve", "rho_curve")
"""Per-iteration fields of a run record: in ``runs.jsonl``, not in ``runs.parquet``."""


def run_rows(records: list[dict]) -> list[dict]:
    """``runs.parquet`` rows: the run records without their per-iteration curves."""
    return [{k: v for k, v in r.items() if k not in CURVE_KEYS} for r in records]


def iteration_rows(methods: list[str], search, extra: dict[str, np.ndarray] | None = None
                   ) -> list[dict]:
    """``iterations.parquet`` rows, one per run × iteration: ``method``, ``run``, ``m``, the
    gain entries ``K_i_j``, ``cost``, ``grad_norm``, ``samples``, ``outcome``, ``rho``, and
    any ``extra`` per-run columns ``(runs,)``."""
    runs, M1, p, n = search.K.shape
    rows = []
    for r in range(runs):
        for m in range(M1):
            row = {"method": methods[r], "run": r, "m": m}
            if extra:
                row.update({k: v[r] for k, v in extra.items()})
            row.update({f"K_{i}_{j}": float(search.K[r, m, i, j])
                        for i in range(p) for j in range(n)})
            row.update({"cost": float(search.cost[r, m]),
                        "grad_norm": float(search.grad_norm[r, m]),
                        "samples": int(search.samples[r, m]),
                        "outcome": str(search.outcome[r, m]),
                        "rho": float(search.rho[r, m])})
            rows.append(row)
    return rows


MEMORY_LIMIT = 8 * 2**30
"""Refuse configs whose histories would need more than this (a third of this machine)."""


def check_memory(what: str, runs: int, iterations: int, d: int) -> None:
    """Raise :class:`InputError` before work starts if ``runs`` histories of ``iterations``
    gains with ``d`` entries (plus cost, outcome, ρ, samples) would exceed
    :data:`MEMORY_LIMIT`."""
    from hybridpg_mj.errors import InputError

    need = runs * (iterations + 1) * (8 * (d + 4) + 36)
    if need > MEMORY_LIMIT:
        raise InputError(f"{what}: {runs} runs x {iterations} iterations need about "
                         f"{need / 2**30:.1f} GiB for their histories (limit "
                         f"{MEMORY_LIMIT / 2**30:.0f} GiB); use fewer runs or iterations")


def write_run_files(d, *, config: dict, provenance: dict, records: list[dict],
                    iterations: list[dict], summary: dict, timing: dict) -> None:
    """The files every search experiment writes into the open results directory ``d``:
    ``config.json``, ``provenance.json``, ``runs.jsonl``, ``runs.parquet``,
    ``iterations.parquet``, ``summary.json``, ``timing.json``."""
    from hybridpg_mj.experiments.tables import write_parquet

    d.json("config.json", config)
    d.json("provenance.json", provenance)
    d.jsonl("runs.jsonl", records)
    write_parquet(d.file("runs.parquet"), run_rows(records))
    write_parquet(d.file("iterations.parquet"), iterations)
    d.json("summary.json", summary)
    d.json("timing.json", timing)
