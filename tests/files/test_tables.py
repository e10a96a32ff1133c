"""Parquet result tables (issue 9, item 3): the types survive, so pandas reads them as meant;
declared schemas (fixed categories, nullable integers) decide the types, never the data."""

import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hybridpg_mj.experiments.common import quantile
from hybridpg_mj.files import tables
from hybridpg_mj.files.outdir import ResultsDir
from hybridpg_mj.files.tables import read_parquet, to_table, write_parquet

pd = pytest.importorskip("pandas")

INF = float("inf")


def run_rows():
    """Five runs per method; model-free fails in three of them (improvement −∞)."""
    hybrid = [0.04, 0.041, 0.039, 0.042, 0.04]
    model_free = [-INF, 0.03, -INF, -INF, 0.01]
    rows = []
    for method, imps in (("hybrid", hybrid), ("model_free", model_free)):
        for run, imp in enumerate(imps):
            rows.append({
                "method": method, "run": np.int64(run), "improvement": imp,
                "stabilised": bool(np.isfinite(imp)),
                "final_cost": np.float64(900.0 if np.isfinite(imp) else INF),
                "failed_at": None if np.isfinite(imp) else 7,
                "failure": None if np.isfinite(imp) else "diverged",
                "K_final": np.arange(4.0).reshape(1, 4) + run,
                "spawn_key": [1, 0 if method == "hybrid" else 1, run],
                "grad_norm_curve": [None, *np.linspace(1, 0, run + 1)],
                "outcome_curve": np.array(["ok", "ok", "ok" if np.isfinite(imp) else "unstable"]),
            })
    return rows


def test_pandas_medians_keep_minus_infinity(tmp_path):
    rows = run_rows()
    path = tmp_path / "runs.parquet"
    write_parquet(path, rows)
    df = pd.read_parquet(path)
    medians = df.groupby("method").improvement.median()
    assert medians["model_free"] == -INF and medians["hybrid"] == pytest.approx(0.04)
    # summary.json's quantiles are values of actual runs: pandas' 'lower' is numpy's
    # 'inverted_cdf' at 0.5, with any number of runs
    for runs in (5, 4):
        part = df[df.run < runs]
        lower = part.groupby("method").improvement.quantile(0.5, interpolation="lower")
        for method in ("hybrid", "model_free"):
            imps = [r["improvement"] for r in rows if r["method"] == method][:runs]
            assert lower[method] == quantile(np.array(imps), 0.5)
    assert df.run.dtype == np.int64 and df.stabilised.dtype == bool
    assert df.final_cost.dtype == np.float64 and np.isposinf(df.final_cost).sum() == 3
    assert isinstance(df.method.iloc[0], str) and set(df.method) == {"hybrid", "model_free"}
    assert df.failure.isna().sum() == 7 and (df.failure == "diverged").sum() == 3


def test_column_types(tmp_path):
    table = to_table(run_rows())
    types = {f.name: f.type for f in table.schema}
    assert types["method"] == pa.dictionary(pa.int32(), pa.string())
    assert types["failure"] == pa.dictionary(pa.int32(), pa.string())
    assert types["run"] == pa.int64() and types["failed_at"] == pa.int64()
    assert types["improvement"] == pa.float64() and types["stabilised"] == pa.bool_()
    assert types["K_final"] == pa.list_(pa.list_(pa.float64(), 4), 1)  # fixed-size, nested
    assert types["spawn_key"] == pa.list_(pa.int64(), 3)
    assert types["grad_norm_curve"] == pa.list_(pa.float64())  # lengths differ
    assert types["outcome_curve"] == pa.list_(pa.string(), 3)
    # −∞ is a float, not a null; None is a null, not NaN; NaN stays NaN
    improvement = table.column("improvement")
    assert improvement.null_count == 0 and improvement.to_pylist().count(-INF) == 3
    assert table.column("failed_at").null_count == 7
    nan = to_table([{"x": math.nan}, {"x": None}, {"x": 1}]).column("x")
    assert nan.type == pa.float64() and nan.null_count == 1 and math.isnan(nan[0].as_py())


def test_round_trip(tmp_path):
    rows = run_rows()
    with ResultsDir(tmp_path / "res") as d:
        d.parquet("runs.parquet", rows)
    path = tmp_path / "res" / "runs.parquet"
    back = read_parquet(path)
    assert len(back) == len(rows)
    for row, got in zip(rows, back, strict=True):
        assert got.keys() == row.keys()
        assert got["method"] == row["method"] and got["run"] == row["run"]
        assert got["improvement"] == row["improvement"] and got["failed_at"] == row["failed_at"]
        np.testing.assert_array_equal(got["K_final"], row["K_final"])
        assert got["K_final"].shape == (1, 4)
        np.testing.assert_array_equal(got["spawn_key"], row["spawn_key"])
        assert list(got["outcome_curve"]) == list(row["outcome_curve"])
        assert math.isnan(got["grad_norm_curve"][0])  # a null element reads back as NaN
        np.testing.assert_array_equal(got["grad_norm_curve"][1:], row["grad_norm_curve"][1:])
    assert pq.read_schema(path).metadata[b"created_by"].startswith(b"hybridpg_mj ")


def test_missing_keys_and_empty_columns_are_null(tmp_path):
    table = to_table([{"a": 1}, {"b": "x"}, {"a": None, "c": None}])
    assert table.column_names == ["a", "b", "c"]
    assert table.column("a").to_pylist() == [1, None, None]
    assert table.column("c").type == pa.null()


@pytest.mark.parametrize("values", [[1, "a"], [True, 1], [{"k": 1}], [[1.0], 2.0],
                                    [np.zeros(2), np.zeros((2, 2))]])
def test_mixed_columns_are_refused(values):
    with pytest.raises(TypeError, match="column 'x'"):
        to_table([{"x": v} for v in values])


def _declared():
    return tables.declare([
        tables.field("run", pa.int64()), tables.category("outcome", ["ok", "slow", "bad"]),
        tables.field("failed_at", pa.int64(), nullable=True),
        tables.field("failure", pa.string(), nullable=True),
        tables.field("cost", pa.float64())])


def test_declared_categories_are_the_full_set_whatever_the_rows(tmp_path):
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    row = {"run": 0, "outcome": "ok", "failed_at": None, "failure": None, "cost": 1.0}
    tables.write_table(a, to_table([row], _declared()))
    tables.write_table(b, tables.conform({
        "run": np.array([1, 2]), "outcome": ["bad", "bad"], "failed_at": [3, 4],
        "failure": ["x", "y"], "cost": np.array([INF, INF])}, _declared()))
    both = pd.concat([pd.read_parquet(a), pd.read_parquet(b)], ignore_index=True)
    assert isinstance(both.outcome.dtype, pd.CategoricalDtype)
    assert list(both.outcome.cat.categories) == ["ok", "slow", "bad"]
    assert list(both.outcome) == ["ok", "bad", "bad"]
    # Int64 in both files, also in b, which has no null
    assert str(pd.read_parquet(b).failed_at.dtype) == "Int64"
    assert str(both.failed_at.dtype) == "Int64" and both.failed_at.isna().tolist() == [
        True, False, False]
    assert both.run.dtype == np.int64 and np.isposinf(both.cost[1:]).all()
    # the premise: inferred string columns do not survive such a concat as categoricals
    write_parquet(a, [{"outcome": "ok"}])
    write_parquet(b, [{"outcome": "bad"}])
    inferred = pd.concat([pd.read_parquet(a), pd.read_parquet(b)])
    assert not isinstance(inferred.outcome.dtype, pd.CategoricalDtype)


@pytest.mark.parametrize("change, match", [
    ({"outcome": ["wobbly"]}, "wobbly"),
    ({"extra": [1]}, "extra"),
    ({"cost": None}, "missing"),
    ({"run": [None]}, "not nullable"),
    ({"run": ["one"]}, "run"),
])
def test_conform_refuses_what_the_schema_does_not_allow(change, match):
    columns = {"run": [0], "outcome": ["ok"], "failed_at": [None], "failure": [None],
               "cost": [1.0]}
    columns.update(change)
    columns = {k: v for k, v in columns.items() if v is not None}
    with pytest.raises((ValueError, TypeError), match=match):
        tables.conform(columns, _declared())
