"""The declared schemas of ``runs.parquet`` and ``iterations.parquet`` (the file contract):
the files have exactly them, pandas reads fixed categories and nullable integers, no
sentinels, frozen rows flagged, and the JSON files are unchanged."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hybridpg_mj import report
from hybridpg_mj.cli import main
from hybridpg_mj.experiments.common import METHODS
from hybridpg_mj.files.outdir import load_jsonl
from hybridpg_mj.files.tables import categories
from hybridpg_mj.report.runs import SCHEMA_VERSION
from hybridpg_mj.verdict import OUTCOMES

pd = pytest.importorskip("pandas")

TINY = ["--runs", "2", "--iterations", "3", "--quiet"]


@pytest.fixture(scope="module")
def pendulum_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("pend") / "res"
    assert main(["pendulum", "--plant", "cartpole-analytic", *TINY, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def synthetic_dir(tmp_path_factory):
    """ℓ = 0.5 makes runs diverge within the 3 iterations (failed runs, frozen rows)."""
    out = tmp_path_factory.mktemp("syn") / "res"
    assert main(["synthetic", *TINY, "--set", "ells=[0.02, 0.5]", "--out", str(out)]) == 0
    return out


@pytest.fixture(params=["pendulum", "synthetic"])
def result_dir(request):
    return request.getfixturevalue(f"{request.param}_dir")


def _kind(d) -> str:
    return json.loads((d / "config.json").read_text())["experiment"]


def test_files_have_the_declared_schemas(result_dir):
    kind = _kind(result_dir)
    p, n = (1, 4) if kind == "pendulum" else (2, 2)
    tables = report.load(kind).TABLES
    declared_runs = tables.runs_schema(p, n, 0 if kind == "pendulum" else 2)
    declared_it = tables.iterations_schema(p, n)
    got_runs = pq.read_schema(result_dir / "runs.parquet")
    got_it = pq.read_schema(result_dir / "iterations.parquet")
    assert got_runs.equals(declared_runs, check_metadata=True), got_runs
    assert got_it.equals(declared_it, check_metadata=True), got_it
    # the contract, spelled out independently of the declaring code
    for schema in (got_runs, got_it):
        assert schema.names[:6] == ["schema", "plant", "preset", "seed", "method", "run"]
        assert categories(schema.field("method")) == METHODS
        assert categories(schema.field("outcome")) == OUTCOMES
        assert schema.field("plant").type == pa.string()
        assert schema.field("seed").type == pa.int64()
        assert all(not pa.types.is_list(f.type) or f.name.endswith("spawn_key")
                   for f in schema)  # K and every other matrix are flat
        assert [f.name for f in schema if f.nullable] == (
            ["failed_at", "failure"] if schema is got_runs else [])
    assert got_runs.field("failed_at").type == pa.int64()
    assert {f"K_{w}_{i}_{j}" for w in ("initial", "final") for i in range(p)
            for j in range(n)} <= set(got_runs.names)
    assert {f"K_{i}_{j}" for i in range(p) for j in range(n)} <= set(got_it.names)
    assert got_it.field("frozen").type == pa.bool_()


def test_pandas_reads_the_declared_dtypes(result_dir):
    runs = pd.read_parquet(result_dir / "runs.parquet")
    it = pd.read_parquet(result_dir / "iterations.parquet")
    for df in (runs, it):
        assert list(df.method.cat.categories) == list(METHODS)
        assert list(df.outcome.cat.categories) == list(OUTCOMES)
        assert (df["schema"] == SCHEMA_VERSION).all() and df["schema"].dtype == np.int64
        assert df.seed.dtype == np.int64 and df.run.dtype == np.int64
    assert str(runs.failed_at.dtype) == "Int64"
    assert runs.stabilised.dtype == bool and it.frozen.dtype == bool
    assert runs.improvement.dtype == np.float64 and it.cost.dtype == np.float64
    summary = json.loads((result_dir / "summary.json").read_text())
    assert (runs.seed == summary["seed"]).all() and (it.preset == summary["preset"]).all()
    assert set(it.plant) == {summary.get("plant", "synthetic")}


def test_concat_keeps_the_categories(tmp_path, pendulum_dir, synthetic_dir):
    """Two files holding different outcome subsets concatenate to a categorical of all
    classes (and failed_at stays Int64)."""
    one = tmp_path / "one"
    assert main(["pendulum", "--plant", "cartpole-analytic", "--runs", "1", "--iterations",
                 "3", "--quiet", "--out", str(one)]) == 0
    a = pd.read_parquet(pendulum_dir / "runs.parquet")
    b = pd.read_parquet(one / "runs.parquet")
    c = pd.read_parquet(synthetic_dir / "runs.parquet")
    subsets = {frozenset(x.outcome) for x in (a, b, c)}
    assert len(subsets) >= 2  # the premise: different subsets of the classes
    both = pd.concat([a, b, c], ignore_index=True)
    assert isinstance(both.outcome.dtype, pd.CategoricalDtype)
    assert list(both.outcome.cat.categories) == list(OUTCOMES)
    assert list(both.method.cat.categories) == list(METHODS)
    assert str(both.failed_at.dtype) == "Int64" and len(both) == len(a) + len(b) + len(c)
    it = pd.concat([pd.read_parquet(d / "iterations.parquet") for d in
                    (pendulum_dir, one, synthetic_dir)])
    assert list(it.outcome.cat.categories) == list(OUTCOMES) and it.frozen.dtype == bool


def test_failed_at_and_failure_are_null_exactly_where_runs_jsonl_has_sentinels(result_dir):
    records = load_jsonl(result_dir / "runs.jsonl")
    runs = pd.read_parquet(result_dir / "runs.parquet")
    assert list(runs.run) == [r["run"] for r in records]
    assert runs.failed_at.isna().tolist() == [r["failed_at"] == -1 for r in records]
    assert runs.failure.isna().tolist() == [r["failure"] == "" for r in records]
    failed = runs.failed_at.notna().to_numpy()
    assert runs.failed_at[failed].tolist() == [r["failed_at"] for r in records
                                               if r["failed_at"] >= 0]
    assert runs.failure[failed].tolist() == [r["failure"] for r in records if r["failure"]]
    assert (runs.stabilised.to_numpy() == ~failed).all()
    if _kind(result_dir) == "synthetic":
        assert failed.any() and not failed.all()  # the premise: both kinds of run


def test_frozen_rows_are_exactly_those_after_a_failure(result_dir):
    records = {r["run"]: r for r in load_jsonl(result_dir / "runs.jsonl")}
    it = pd.read_parquet(result_dir / "iterations.parquet")
    at = it.run.map(lambda r: records[r]["failed_at"])
    expected = (at >= 0) & (it.m > at)
    assert it.frozen.tolist() == expected.tolist()
    # the frozen rows repeat the run's iterate at failed_at (cost +inf, outcome held)
    K = [c for c in it.columns if c.startswith("K_")]
    for run, rows in it[it.frozen].groupby("run"):
        base = it[(it.run == run) & (it.m == records[run]["failed_at"])]
        assert (rows[K].to_numpy() == base[K].to_numpy()).all()
        assert np.isposinf(rows.cost).all() and (rows.outcome == base.outcome.iloc[0]).all()
        assert (rows.samples == base.samples.iloc[0]).all()
    runs, M1 = len(records), it.m.max() + 1
    assert len(it) == runs * M1  # still rectangular
    if _kind(result_dir) == "synthetic":
        assert it.frozen.any()  # the premise: some run failed before the last iteration


def test_the_readme_one_liner_reproduces_the_summary_medians(result_dir, monkeypatch):
    monkeypatch.chdir(result_dir)
    med = pd.read_parquet("runs.parquet").groupby("method").improvement.quantile(
        0.5, interpolation="lower")
    summary = json.loads((result_dir / "summary.json").read_text())
    for method in METHODS:
        rows = summary["methods"][method]
        if isinstance(rows, list):  # synthetic: per ℓ; the one-liner is the pendulum's
            continue
        expected = rows["improvement_median"]
        assert med[method] == (-np.inf if expected is None else expected), method
    if _kind(result_dir) == "synthetic":  # the same per ℓ
        runs = pd.read_parquet(result_dir / "runs.parquet")
        per = runs.groupby(["method", "ell"]).improvement.quantile(0.5, interpolation="lower")
        for method in METHODS:
            for row in summary["methods"][method]:
                expected = row["improvement_median"]
                assert per[(method, row["ell"])] == (-np.inf if expected is None
                                                     else expected)


def test_json_files_keep_their_contract(result_dir):
    """runs.jsonl keeps the sentinels and the nested gains (only the tables changed)."""
    records = load_jsonl(result_dir / "runs.jsonl")
    for r in records:
        assert isinstance(r["failed_at"], int) and isinstance(r["failure"], str)
        assert (r["failed_at"] == -1) == (r["failure"] == "") == r["stabilised"]
        assert np.asarray(r["K_final"]).ndim == 2 and len(r["cost_curve"]) == 4
        assert "schema" not in r and "frozen" not in r
    if _kind(result_dir) == "pendulum":  # the README's list of runs.jsonl fields
        assert set(records[0]) == {
            "method", "run", "seed", "spawn_key", "K_initial", "K_final", "final_cost",
            "improvement", "stabilised", "outcome", "failed_at", "failure", "samples",
            "eval_samples", "samples_to_98pct", "spectral_radius_lin", "cost_curve",
            "K_curve", "grad_norm_curve", "outcome_curve", "rho_curve"}


def test_runs_parquet_holds_the_records(result_dir):
    """Every record field (curves aside) is in the table, matrices entry by entry."""
    records = load_jsonl(result_dir / "runs.jsonl")
    runs = pd.read_parquet(result_dir / "runs.parquet")
    for r, (_, row) in zip(records, runs.iterrows(), strict=True):
        assert row.method == r["method"] and row.outcome == r["outcome"]
        K = np.asarray(r["K_final"], dtype=float)
        got = [row[f"K_final_{i}_{j}"] for i in range(K.shape[0]) for j in range(K.shape[1])]
        assert got == K.ravel().tolist()
        cost = np.inf if r["final_cost"] is None else r["final_cost"]
        assert row.final_cost == cost and list(row.spawn_key) == r["spawn_key"]


def test_a_record_field_outside_the_schema_is_refused(result_dir):
    # records read back from JSON (a top-level null is a non-finite number)
    records = [{k: np.inf if v is None else v for k, v in r.items()}
               for r in load_jsonl(result_dir / "runs.jsonl")]
    ident = {"plant": "p", "preset": "default", "seed": 0}
    tables = report.load(_kind(result_dir)).TABLES
    assert tables.run_table(records, ident).num_rows == len(records)
    with pytest.raises(ValueError, match="new_field"):
        tables.run_table([{**records[0], "new_field": 1.0}], ident)
    with pytest.raises(ValueError, match="outcome"):
        tables.run_table([{**records[0], "outcome": "wobbly"}], ident)


def test_same_config_gives_identical_tables(pendulum_dir, tmp_path):
    again = tmp_path / "again"
    assert main(["pendulum", "--config", str(pendulum_dir / "config.json"), "--quiet",
                 "--out", str(again)]) == 0
    for name in ("runs.parquet", "iterations.parquet"):
        assert (again / name).read_bytes() == (pendulum_dir / name).read_bytes(), name


def test_plot_redraws_the_same_bytes_from_the_new_tables(result_dir):
    stems = (["fig4a_learning_curves", "fig4b_improvement_hist"]
             if _kind(result_dir) == "pendulum"
             else ["fig3a_improvement_vs_ell", "fig3b_samples_vs_ell"])
    names = [f"{s}.{ext}" for s in stems for ext in ("png", "pdf")]
    before = {n: (result_dir / n).read_bytes() for n in names}
    for n in names:
        (result_dir / n).unlink()
    assert main(["plot", str(result_dir)]) == 0
    for n in names:
        assert (result_dir / n).read_bytes() == before[n], n
