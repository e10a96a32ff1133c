"""The result files every search experiment writes: runs, iterations, summary, timing.

``runs.parquet`` and ``iterations.parquet`` have declared schemas (each
experiment's :class:`RunTables`, its report module's ``TABLES``; the types never depend on
the data).  Both tables start with the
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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from hybridpg_mj.experiments.common import METHODS
from hybridpg_mj.files.tables import category, conform, declare, field, write_table
from hybridpg_mj.verdict import OUTCOMES

SCHEMA_VERSION = 1
"""Layout version of ``runs.parquet`` and ``iterations.parquet`` (their ``schema`` column)."""
CURVE_KEYS = ("cost_curve", "K_curve", "grad_norm_curve", "outcome_curve", "rho_curve")
"""Per-iteration fields of a run record: in ``runs.jsonl``, not in ``runs.parquet``."""

F64, I64 = pa.float64(), pa.int64()
KEY = pa.list_(pa.field("element", pa.int64()))  # "element": what Parquet reads back


def _identity() -> list[pa.Field]:
    return [field("schema", I64), field("plant", pa.string()), field("preset", pa.string()),
            field("seed", I64), category("method", METHODS), field("run", I64)]


def matrix(name: str, rows: int, cols: int) -> list[pa.Field]:
    """The flat columns ``name_i_j`` (float64) of a ``(rows, cols)`` matrix."""
    return [field(f"{name}_{i}_{j}", F64) for i in range(rows) for j in range(cols)]


OUTCOME = (field("final_cost", F64), field("improvement", F64),
           field("stabilised", pa.bool_()), category("outcome", OUTCOMES),
           field("failed_at", I64, nullable=True),
           field("failure", pa.string(), nullable=True), field("samples", I64))
"""The outcome columns every run row has."""


@dataclass(frozen=True)
class RunTables:
    """One experiment's ``runs.parquet`` and ``iterations.parquet`` (its report module's
    ``TABLES``): the shared identity and outcome columns, and the experiment's own."""

    matrices: Callable[[int, int, int], dict[str, tuple[int, int]]]
    """``matrices(p, n, n_x0)``: the matrices of a run record and their shapes."""
    columns: Callable[[dict[str, list[pa.Field]]], list[pa.Field]]
    """``columns(flat)``: the runs table's columns after the identity ones, in order, given
    each matrix's flat columns; :data:`OUTCOME` among them."""
    iteration_columns: tuple[pa.Field, ...] = ()
    """Per-run columns of ``iterations.parquet`` between ``run`` and ``m``."""
    plant: str | None = None
    """The ``plant`` column of every run (``None``: the summary's ``plant``)."""

    def runs_schema(self, p: int, n: int, n_x0: int = 0) -> pa.Schema:
        """The schema of ``runs.parquet`` with gains ``(p, n)`` (and ``n_x0`` initial
        states per record, where the records hold them)."""
        flat = {name: matrix(name, *shape) for name, shape in
                self.matrices(p, n, n_x0).items()}
        return declare([*_identity(), *self.columns(flat)])

    def iterations_schema(self, p: int, n: int) -> pa.Schema:
        """The schema of ``iterations.parquet`` with gains ``(p, n)``."""
        return declare([*_identity(), *self.iteration_columns, field("m", I64),
                        *matrix("K", p, n), field("cost", F64), field("grad_norm", F64),
                        field("samples", I64), category("outcome", OUTCOMES),
                        field("rho", F64), field("frozen", pa.bool_())])

    def identity(self, summary: dict) -> dict:
        """``plant``, ``preset``, ``seed`` of a run, from its summary."""
        return {"plant": str(self.plant or summary["plant"]), "preset": str(summary["preset"]),
                "seed": int(summary["seed"])}

    def run_table(self, records: list[dict], ident: dict) -> pa.Table:
        """``runs.parquet``: one row per run record (curves left out, matrices flat,
        sentinels ``failed_at = -1`` and ``failure = ""`` as nulls).  A record field the
        schema does not have is refused (``ValueError``), so the two cannot drift apart."""
        first = records[0]
        p, n = np.shape(first["K_final"])
        n_x0 = np.shape(first["x0s"])[0] if "x0s" in first else 0
        schema = self.runs_schema(p, n, n_x0)
        matrices = self.matrices(p, n, n_x0)
        columns: dict[str, list] = {name: [] for name in schema.names}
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
            unknown = [k for k in row if k not in columns]
            if unknown:
                raise ValueError(f"run record fields not in the runs.parquet schema: {unknown}")
            for name in columns:
                columns[name].append(row.get(name))
        return conform(columns, schema)

    def iteration_table(self, methods: list[str], search, ident: dict,
                        extra: dict[str, np.ndarray] | None = None) -> pa.Table:
        """``iterations.parquet``: one row per run × iteration (run-major), with the
        :attr:`iteration_columns` given per run in ``extra`` (``(runs,)`` each)."""
        runs, M1, p, n = search.K.shape
        m = np.tile(np.arange(M1), runs)
        failed_at = np.repeat(np.asarray(search.failed_at), M1)
        columns: dict = {"schema": np.full(runs * M1, SCHEMA_VERSION, dtype=np.int64),
                         **{k: [v] * (runs * M1) for k, v in ident.items()},
                         "method": np.repeat(np.asarray(methods, dtype=object), M1),
                         "run": np.repeat(np.arange(runs), M1), "m": m}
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
        return conform(columns, self.iterations_schema(p, n))


def percent(x) -> str:
    """A fraction as the tables print it, ``  4.32%``; ``   -inf`` for a failed run's."""
    return "   -inf" if x is None or not np.isfinite(x) else f"{100 * x:6.2f}%"


def write_run_files(d, *, tables: RunTables, config: dict, provenance: dict,
                    records: list[dict], iterations: pa.Table, summary: dict,
                    timing: dict) -> None:
    """The files every search experiment writes into the open results directory ``d``:
    ``config.json``, ``provenance.json``, ``runs.jsonl``, ``runs.parquet``,
    ``iterations.parquet`` (from :meth:`RunTables.iteration_table`), ``summary.json``,
    ``timing.json``."""
    d.json("config.json", config)
    d.json("provenance.json", provenance)
    d.jsonl("runs.jsonl", records)
    write_table(d.file("runs.parquet"), tables.run_table(records, tables.identity(summary)))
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
