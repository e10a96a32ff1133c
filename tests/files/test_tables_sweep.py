"""A sweep's ``summary.parquet`` (one row per grid point × method) and ``hybridpg plot`` on a
sweep directory (one figure per grid axis, written atomically)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from hybridpg_mj.__main__ import main
from hybridpg_mj.experiments import sweep_rows
from hybridpg_mj.files.sweepdir import SUMMARY_SCHEMA_VERSION, summary_table

pd = pytest.importorskip("pandas")

SWEEP = """\
[[experiment]]
kind = "pendulum"
name = "tiny/pend"
plant = "cartpole-analytic"
runs = 1
set = { "search.M" = 2 }
grid = { "search.eta" = [5e-4, 1e-3] }
"""
FIGURE = "tiny_pend_vs_search_eta.png"


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sweep")
    (d / "s.toml").write_text(SWEEP)
    out = d / "out"
    assert main(["sweep", str(d / "s.toml"), "--out", str(out), "--workers", "1",
                 "--quiet"]) == 0
    return out


def test_summary_parquet_has_a_row_per_point_and_method(sweep_dir):
    summary = json.loads((sweep_dir / "summary.json").read_text())
    table = pq.read_table(sweep_dir / "summary.parquet")
    assert table.schema.names == [
        "schema", "unit", "experiment", "point", "kind", "name", "preset", "error",
        "search.eta", "method", "ell", "task", "start", "stabilised_rate", "certified_rate",
        "improvement_median", "samples_median", "samples_to_98pct_median",
        "final_gap_median"]
    assert table.schema.field("search.eta").type == pa.float64()
    df = pd.read_parquet(sweep_dir / "summary.parquet")
    assert len(df) == 2 * 2  # 2 grid points x 2 methods
    assert (df["schema"] == SUMMARY_SCHEMA_VERSION).all() and df.error.isna().all()
    assert list(df["search.eta"]) == [5e-4, 5e-4, 1e-3, 1e-3]
    assert list(df.method) == ["hybrid", "model_free"] * 2 and df.ell.isna().all()
    assert df.task.isna().all() and df.start.isna().all() and df.final_gap_median.isna().all()
    assert set(df.kind) == {"pendulum"} and set(df.name) == {"tiny/pend"}
    for point in summary["points"]:
        rows = df[df.unit == point["unit"]]
        assert list(rows.point) == [point["point"]] * 2 and set(rows.preset) == {"default"}
        for _, row in rows.iterrows():
            m = point["summary"]["methods"][row.method]
            for key, null in (("stabilised_rate", None), ("certified_rate", None),
                              ("improvement_median", -math.inf), ("samples_median", None),
                              ("samples_to_98pct_median", math.inf)):
                assert row[key] == (null if m[key] is None else m[key]), key


def test_summary_table_rows_for_errors_synthetic_points_and_mixed_grids():
    pend = {"methods": {"hybrid": {"stabilised_rate": 1.0, "certified_rate": 1.0,
                                   "improvement_median": 0.1, "samples_median": 10,
                                   "samples_to_98pct_median": None},
                        "model_free": {"stabilised_rate": 0.5, "certified_rate": 0.0,
                                       "improvement_median": None, "samples_median": 10,
                                       "samples_to_98pct_median": 5}}}
    syn = {"methods": {m: [{"ell": ell, "stabilised_rate": 1.0, "certified_rate": 1.0,
                            "improvement_median": 0.0, "samples_median": None}
                           for ell in (0.02, 0.04)] for m in ("hybrid", "model_free")}}
    base = {"experiment": 1, "kind": "pendulum", "name": "a", "preset": "default",
            "overrides": {}, "error": None}
    points = [
        {**base, "unit": "u1", "point": 1, "grid": {"seed": 0, "plant": "cartpole"},
         "summary": pend},
        {**base, "unit": "u2", "point": 2, "grid": {"seed": 1, "plant": "x"},
         "error": "no stabilising box gain", "summary": None},
        {**base, "unit": "u3", "experiment": 2, "point": 1, "kind": "synthetic",
         "name": "b", "grid": {"seed": 2.5, "ells": [0.02, 0.04]}, "summary": syn},
    ]
    t = summary_table({"points": points}, sweep_rows)
    rows = t.to_pylist()
    assert [r["unit"] for r in rows] == ["u1", "u1", "u2", "u3", "u3", "u3", "u3"]
    err = rows[2]
    assert err["error"] == "no stabilising box gain" and err["method"] is None
    assert all(err[k] is None for k in ("stabilised_rate", "improvement_median"))
    assert rows[1]["improvement_median"] == -math.inf  # null in summary.json: -inf
    assert rows[0]["samples_to_98pct_median"] == math.inf  # null: never
    assert [r["ell"] for r in rows[3:]] == [0.02, 0.04, 0.02, 0.04]
    assert all(r["samples_to_98pct_median"] is None for r in rows[3:])  # not a synthetic key
    assert all(r["samples_median"] == math.inf for r in rows[3:])
    assert t.schema.field("seed").type == pa.float64()  # ints and a float
    assert t.schema.field("plant").type == pa.string() and rows[3]["plant"] is None
    assert t.schema.field("ells").type == pa.list_(pa.float64(), 2)
    assert [r["ells"] for r in rows] == [None] * 3 + [[0.02, 0.04]] * 4


def test_plot_draws_one_figure_per_grid_axis(sweep_dir, capsys):
    figures = sweep_dir / "figures"
    shutil.rmtree(figures, ignore_errors=True)
    assert main(["plot", str(sweep_dir)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(figures / FIGURE)]
    first = (figures / FIGURE).read_bytes()
    assert first[:8] == b"\x89PNG\r\n\x1a\n" and len(first) > 10_000
    assert sorted(p.name for p in figures.iterdir()) == [FIGURE]  # no temporary file left
    assert main(["plot", str(sweep_dir)]) == 0
    assert (figures / FIGURE).read_bytes() == first  # the same figure, the same bytes


def test_plot_draws_from_summary_json_when_the_table_is_missing(sweep_dir, tmp_path):
    """A sweep written before summary.parquet existed still plots, to the same bytes."""
    old = tmp_path / "old"
    shutil.copytree(sweep_dir, old)
    (old / "summary.parquet").unlink()
    shutil.rmtree(old / "figures", ignore_errors=True)
    assert main(["plot", str(old)]) == 0
    if not (sweep_dir / "figures" / FIGURE).exists():
        assert main(["plot", str(sweep_dir)]) == 0
    assert (old / "figures" / FIGURE).read_bytes() == \
        (sweep_dir / "figures" / FIGURE).read_bytes()


def test_plot_refuses_an_unfinished_sweep(sweep_dir, tmp_path, capsys):
    partial = tmp_path / "partial"
    shutil.copytree(sweep_dir, partial)
    manifest = json.loads((partial / "manifest.json").read_text())
    (partial / "manifest.json").write_text(json.dumps({**manifest, "status": "partial"}))
    shutil.rmtree(partial / "figures", ignore_errors=True)
    assert main(["plot", str(partial)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "partial" in err and "--resume" in err
    assert not (partial / "figures").exists()


def test_resume_rewrites_summary_parquet(sweep_dir, tmp_path):
    """Resuming a finished sweep rewrites the table from the unit files, byte for byte."""
    again = tmp_path / "again"
    shutil.copytree(sweep_dir, again)
    (again / "summary.parquet").write_bytes(b"stale")
    src = sweep_dir.parent / "s.toml"
    assert main(["sweep", str(src), "--out", str(again), "--resume", "--quiet"]) == 0
    assert (again / "summary.parquet").read_bytes() == \
        (sweep_dir / "summary.parquet").read_bytes()
