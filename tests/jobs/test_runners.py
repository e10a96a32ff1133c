"""The headless runners, in their --quick modes (thin over the same library code)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "runners" / script), *args],
                          capture_output=True, text=True, cwd=cwd)


def test_fig4_runner_quick(tmp_path):
    proc = _run("fig4_pendulum.py", "--quick", "--plant", "cartpole-analytic", "--out", "res",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert summary["runs"] == 3 and "hybrid" in proc.stdout
    assert (tmp_path / "res" / "fig4a_learning_curves.png").exists()


@pytest.mark.slow  # the landscapes' command is run by test_registry and test_docs
def test_fig1_fig2_runner_quick(tmp_path):
    proc = _run("fig1_fig2_landscapes.py", "--quick", "--out", "land", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    s1 = json.loads((tmp_path / "land" / "example1" / "summary.json").read_text())
    s2 = json.loads((tmp_path / "land" / "example2" / "summary.json").read_text())
    assert s1["descent_from_k_lin_reaches_k_star"] and s1["n_local_minima"] >= 2
    assert s2["n_finite_components"] >= 2


@pytest.mark.slow  # the synthetic command is run by test_registry, test_record and test_docs
def test_fig3_runner_quick_with_theory_and_recording(tmp_path):
    proc = _run("fig3_synthetic.py", "--quick", "--theory", "--rerun", "--out", "syn",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "syn"
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["ells"]) == 8 and set(summary["methods"]) == {"hybrid", "model_free"}
    for rows in summary["methods"].values():
        assert len(rows) == 8
        assert {"ell", "improvement_median", "improvement_p25", "improvement_p75",
                "samples_median", "stabilised_rate"} <= set(rows[0])
    theory = json.loads((out / "theory" / "threshold.json").read_text())
    assert theory["ratio_empirical_over_theoretical"]["theorem"] > 1  # the bound is conservative
    assert (out / "recording.rrd").stat().st_size > 0
    assert (out / "fig3a_improvement_vs_ell.png").exists()


@pytest.mark.slow  # a table over every card; each card is built and linearised by test_task_plants
def test_plants_table_runner_quick(tmp_path):
    proc = _run("plants_table.py", "--quick", "--plants", "cartpole-analytic", "--out", "plants",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads((tmp_path / "plants" / "plants.json").read_text())["rows"]
    assert [r["plant"] for r in rows] == ["cartpole-analytic"]
    for r in rows:
        assert r["available"] and r["summary"]["runs"] == 2
        assert r["command"].startswith(f"hybridpg pendulum --plant {r['plant']} ")
        assert f"| {r['plant']} |" in proc.stdout
    again = _run("plants_table.py", "--quick", "--plants", "cartpole-analytic", "--out", "plants",
                 cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
