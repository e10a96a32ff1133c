"""The result files every search experiment writes: runs, iterations, summary, timing.

``runs.parquet`` and ``iterations.parquet`` have declared schemas (:func:`runs_schema`,
:func:`iterations_schema`; the types never depend on the data).  Both tables start with the
same identity columns:

- ``schema`` (int64): the version of the table's layout, :data:`SCHEMA_VERSION`, on every row
  (a column rather than file metadata, so that it survives ``pd.concat``; files without it
  are the earlier, inferred layout);
- ``plant`` (string: the plant's card name or ``--model`` file; ``"synthetic"`` for the
  synthetic family), ``preset`` (string), ``seed`` (int64), from the run's summary;
- ``method``: categorical of all of :data:`~hybridpg_mj.experiments.common.METHODS`;
- ``run`` (int64).

Then, in ``runs.parquet`` (one row per run), the ``runs.jsonl`` record without its curves,
where every matrix ``X`` (``K_initial``, ``K_final``; for the synthetic family also ``A``,
``B``, ``x0s``, ``K_lin``, ``K_ref``) is flat, one float64 column ``X_i_j`` per entry,
``outcome`` is a categorical of all of :data:`~hybridpg_mj.verdict.OUTCOMES`, ``failed_at`` a
nullable int64 (null: the run did not fail; ``runs.jsonl`` keeps -1) and ``failure`` a
nullable string (null: no failure; ``runs.jsonl`` keeps ``""``).  ``spawn_key`` (and
``system_spawn_key``) are lists of int64.

In ``iterations.parquet`` (one row per run × iteration ``m``; synthetic rows also ``system``,
``ell``): the gain entries ``K_i_j``, ``cost``, ``grad_norm``, ``samples``, ``outcome``,
``rho`` and ``frozen`` (bool): true on the rows after the run failed (``m > failed_at``),
which repeat the run's last iterate (the tables stay rectangular, one row per iteration).

Floats are float64 with ``±inf`` as they are (a failed run's cost is +inf, its improvement
-inf; ``samples_to_98pct`` / ``samples_to_converge`` +inf: never) and NaN where undefined
(``grad_norm`` at m = 0).  JSON files are unchanged (strict JSON, see the README).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from hybridpg_mj.experiments.common import METHODS
from hybridpg_mj.files.tables import category, conform, declare, field, write_table
from hybridpg_mj.verdict import OUTCOMES

SCHEMA_VERSION = 1
"""Layout version of ``runs.parquet`` and ``iterations.parquet`` (their ``schema`` column)."""
KINDS = ("pendulum", "synthetic")
"""The experiments whose results are these tables."""
CURVE_KEYS = ("cost_curve", "K_curve", "grad_norm_curve", "outcome_curve", "rho_curve")
"""Per-iteration fields of a run record: in ``runs.jsonl``, not in ``runs.parquet``."""

F64, I64 = pa.float64(), pa.int64()
KEY = pa.list_(pa.field("element", pa.int64()))  # "element": what Parquet reads back


def _identity() -> list[pa.Field]:
    return [field("schema", I64), field("plant", pa.string()), field("preset", pa.string()),
            field("seed", I64), category("method", METHODS), field("run", I64)]


def _matrix(name: str, rows: int, cols: int) -> list[pa.Field]:
    return [field(f"{name}_{i}_{j}", F64) for i in range(rows) for j in range(cols)]


def _shapes(kind: str, p: int, n: int, n_x0: int) -> dict[str, tuple[int, int]]:
    """The matrices of a run record (flattened in ``runs.parquet``) and their shapes."""
    if kind == "pendulum":
        return {"K_initial": (p, n), "K_final": (p, n)}
    return {"A": (n, n), "B": (n, p), "x0s": (n_x0, n), "K_lin": (p, n), "K_initial": (p, n),
            "K_final": (p, n), "K_ref": (p, n)}


def runs_schema(kind: str, p: int, n: int, n_x0: int = 0) -> pa.Schema:
    """The schema of ``runs.parquet`` of experiment ``kind`` with gains ``(p, n)`` (and, for
    the synthetic family, ``n_x0`` initial states per system)."""
    _check(kind)
    m = {name: _matrix(name, *shape) for name, shape in _shapes(kind, p, n, n_x0).items()}
    outcome = [field("final_cost", F64), field("improvement", F64),
               field("stabilised", pa.bool_()), category("outcome", OUTCOMES),
               field("failed_at", I64, nullable=True),
               field("failure", pa.string(), nullable=True), field("samples", I64)]
    if kind == "pendulum":
        fields = [*_identity(), field("spawn_key", KEY), *m["K_initial"], *m["K_final"],
                  *outcome, field("eval_samples", I64), field("samples_to_98pct", F64),
                  field("spectral_radius_lin", F64)]
    else:
        fields = [*_identity(), field("system", I64), field("ell", F64),
                  field("ell_index", I64), field("repeat", I64), field("spawn_key", KEY),
                  field("system_spawn_key", KEY), *m["A"], *m["B"], *m["x0s"], *m["K_lin"],
                  *m["K_initial"], *m["K_final"], *m["K_ref"], field("c_lin", F64),
                  field("c_ref", F64), *outcome, field("samples_to_converge", F64),
                  field("spectral_radius_lin", F64)]
    return declare(fields)


def iterations_schema(kind: str, p: int, n: int) -> pa.Schema:
    """The schema of ``iterations.parquet`` of experiment ``kind`` with gains ``(p, n)``."""
    _check(kind)
    extra = [field("system", I64), field("ell", F64)] if kind == "synthetic" else []
    return declare([*_identity(), *extra, field("m", I64), *_matrix("K", p, n),
                    field("cost", F64), field("grad_norm", F64), field("samples", I64),
                    category("outcome", OUTCOMES), field("rho", F64),
                    field("frozen", pa.bool_())])


def percent(x) -> str:
    """A fraction as the tables print it, ``  4.32%``; ``   -inf`` for a failed run's."""
    return "   -inf" if x is None or not np.isfinite(x) else f"{100 * x:6.2f}%"


def _check(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"no result tables for {kind!r} (known: {', '.join(KINDS)})")


def identity(kind: str, summary: dict) -> dict:
    """``plant``, ``preset``, ``seed`` of a run, from its summary."""
    plant = summary["plant"] if kind == "pendulum" else "synthetic"
    return {"plant": str(plant), "preset": str(summary["preset"]), "seed": int(summary["seed"])}


def run_table(kind: str, records: list[dict], ident: dict) -> pa.Table:
    """``runs.parquet``: one row per run record (curves left out, matrices flat, sentinels
    ``failed_at = -1`` and ``failure = ""`` as nulls).  A record field the schema does not
    have is refused (``ValueError``), so the two cannot drift apart."""
    first = records[0]
    p, n = np.shape(first["K_final"])
    n_x0 = np.shape(first["x0s"])[0] if "x0s" in first else 0
    schema = runs_schema(kind, p, n, n_x0)
    matrices = _shapes(kind, p, n, n_x0)
    rows = []
    for r in records:
        row = {"schema": SCHEMA_VERSION, **ident}
        for k, v in r.items():
            if k in CURVE_KEYS or k in ident:
                continue
            if k in matrices:
                a = np.asarray(v, dtype=float).reshape(matrices[k])
                row.update({f"{k}_{i}_{j}": float(a[i, j]) for i in range(a.shape[0])
                            for j in range(a.shape[1])})
            elif k == "failed_at":
                row[k] = None if v < 0 else int(v)
            elif k == "failure":
                row[k] = v or None
            else:
                row[k] = v
        rows.append(row)
    columns = {name: [] for name in schema.names}
    for row in rows:
        unknown = [k for k in row if k not in columns]
        if unknown:
            raise ValueError(f"run record fields not in the runs.parquet schema: {unknown}")
        for name in columns:
            columns[name].append(row.get(name))
    return conform(columns, schema)


def iteration_table(kind: str, methods: list[str], search, ident: dict,
                    extra: dict[str, np.ndarray] | None = None) -> pa.Table:
    """``iterations.parquet``: one row per run × iteration (run-major), with the ``extra``
    per-run columns ``(runs,)`` the kind's schema has (synthetic: ``system``, ``ell``)."""
    runs, M1, p, n = search.K.shape
    m = np.tile(np.arange(M1), runs)
    run = np.repeat(np.arange(runs), M1)
    failed_at = np.repeat(np.asarray(search.failed_at), M1)
    columns: dict = {"schema": np.full(runs * M1, SCHEMA_VERSION, dtype=np.int64),
                     **{k: [v] * (runs * M1) for k, v in ident.items()},
                     "method": np.repeat(np.asarray(methods, dtype=object), M1),
                     "run": run, "m": m}
    for k, v in (extra or {}).items():
        columns[k] = np.repeat(np.asarray(v), M1)
    K = np.asarray(search.K, dtype=float).reshape(runs * M1, p, n)
    columns.update({f"K_{i}_{j}": np.ascontiguousarray(K[:, i, j])
                    for i in range(p) for j in range(n)})
    columns.update({"cost": np.asarray(search.cost, dtype=float).ravel(),
                    "grad_norm": np.asarray(search.grad_norm, dtype=float).ravel(),
                    "samples": np.asarray(search.samples, dtype=np.int64).ravel(),
                    "outcome": [str(o) for o in np.asarray(search.outcome).ravel()],
                    "rho": np.asarray(search.rho, dtype=float).ravel(),
                    "frozen": (failed_at >= 0) & (m > failed_at)})
    return conform(columns, iterations_schema(kind, p, n))


def write_run_files(d, *, kind: str, config: dict, provenance: dict, records: list[dict],
                    iterations: pa.Table, summary: dict, timing: dict) -> None:
    """The files every search experiment writes into the open results directory ``d``:
    ``config.json``, ``provenance.json``, ``runs.jsonl``, ``runs.parquet``,
    ``iterations.parquet`` (from :func:`iteration_table`), ``summary.json``,
    ``timing.json``."""
    d.json("config.json", config)
    d.json("provenance.json", provenance)
    d.jsonl("runs.jsonl", records)
    write_table(d.file("runs.parquet"), run_table(kind, records, identity(kind, summary)))
    write_table(d.file("iterations.parquet"), iterations)
    d.json("summary.json", summary)
    d.json("timing.json", timing)


def config_file_document(config: dict, out) -> dict:
    """The ``config.json`` object of a run written to ``out``: the config, with a user model
    named by its path relative to ``out`` (``--config`` resolves it against the file's
    directory), so a results directory moved with its model keeps working."""
    import os

    model = config.get("model")
    if isinstance(model, str):
        config = {**config, "model": os.path.relpath(model, os.path.abspath(out))}
    return config
