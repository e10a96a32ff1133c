"""The result files every search experiment writes: runs, iterations, summary, timing."""

from __future__ import annotations

import numpy as np

from hybridpg_mj.files.tables import write_parquet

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


def write_run_files(d, *, config: dict, provenance: dict, records: list[dict],
                    iterations: list[dict], summary: dict, timing: dict) -> None:
    """The files every search experiment writes into the open results directory ``d``:
    ``config.json``, ``provenance.json``, ``runs.jsonl``, ``runs.parquet``,
    ``iterations.parquet``, ``summary.json``, ``timing.json``."""
    d.json("config.json", config)
    d.json("provenance.json", provenance)
    d.jsonl("runs.jsonl", records)
    write_parquet(d.file("runs.parquet"), run_rows(records))
    write_parquet(d.file("iterations.parquet"), iterations)
    d.json("summary.json", summary)
    d.json("timing.json", timing)
