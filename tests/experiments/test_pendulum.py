"""The Figure 4 experiment: regression on the stabilisation rate, contracts, determinism."""

import json
import math

import numpy as np
import pytest

from hybridpg_mj.cli import main
from hybridpg_mj.experiments import pendulum as pend
from hybridpg_mj.files.outdir import load_jsonl

SUMMARY_KEYS = {"plant", "preset", "runs", "seed", "c_lin", "c_star", "k_lin", "k_star",
                "methods"}
METHOD_KEYS = {"stabilised_rate", "improvement_median", "improvement_p10", "improvement_p90",
               "samples_median", "samples_to_98pct_median"}


def _quick(runs=3, M=25, seed=0, plant="cartpole"):
    import dataclasses

    search = dataclasses.replace(pend.default_search(), M=M)
    # the box's candidates come in batches of 512, not 4096: the same accepted gains (one
    # sequential stream), fewer rejected candidates judged
    return pend.PendulumConfig(plant=plant, runs=runs, seed=seed, search=search,
                               init_batch=512)


@pytest.fixture(scope="module")
def quick_result():
    return pend.run_pendulum(_quick())


def test_hybrid_regression_stabilisation_rate_and_improvement(quick_result):
    """Fast regression: the warm-started search stabilises every run and, after 25
    iterations, has at least 40 % of the available improvement (measured: 75 %)."""
    s = pend.summary(quick_result)
    hybrid = s["methods"]["hybrid"]
    assert hybrid["stabilised_rate"] == 1.0
    assert hybrid["certified_rate"] == 1.0 and hybrid["outcomes"]["converged"] == 3
    assert hybrid["improvement_median"] >= 0.4 * s["available_improvement"]
    assert s["c_star"] < s["c_lin"]
    # the model-free baseline was run from the paper's box and is reported
    mf = s["methods"]["model_free"]
    assert mf["runs"] == 3
    # the box gains stabilise but are far worse than LQR (measured: 1.6-6.5 x C(K_lin))
    assert np.all(quick_result.search.cost[3:, 0] > s["c_lin"])
    K0 = quick_result.search.K[3:, 0, 0]
    assert np.all(K0[:, [0, 2]] <= 0) and np.all(K0[:, [1, 3]] >= 0)
    assert np.all(np.abs(K0) <= 15)
    assert 0 < s["model_free_init_acceptance"] < 1
    # every model-free start is certified (no linearly unstable start slips in)
    sr = quick_result.search
    assert np.all(sr.outcome[3:, 0] == "converged") and np.all(sr.rho[3:, 0] < 1)
    # a run fails only on a failing verdict, and then its outcome says which
    for i in np.flatnonzero(~sr.stabilised):
        assert sr.outcome[i, -1] in ("fell", "unstable", "diverged")
    assert set(s["methods"]["model_free"]["outcomes"]) == {
        "converged", "slow", "fell", "unstable", "diverged"}


def test_k_star_is_a_stationary_point_below_k_lin(quick_result):
    opt = quick_result.optimum
    assert opt.cost < quick_result.c_lin
    assert opt.grad_norm < 1e-2 * np.linalg.norm(quick_result.k_lin)


def test_full_orthogonal_frame_makes_hybrid_runs_nearly_seed_independent(quick_result):
    """With J = d orthogonal directions the two-point estimate is the central-difference
    gradient in a rotated basis: different seeds give the same path up to O(r²)."""
    c = quick_result.search.cost[:3]
    assert np.ptp(c[:, -1]) < 1e-3 * c[0, -1]
    assert np.ptp(c[:, -1]) > 0  # but the seeds do differ


def test_same_seed_gives_identical_summary(quick_result):
    again = pend.run_pendulum(_quick())
    assert json.dumps(pend.summary(again), default=str) == json.dumps(
        pend.summary(quick_result), default=str)
    np.testing.assert_array_equal(again.search.K, quick_result.search.K)


def test_improvement_is_minus_inf_for_a_failure():
    imp = pend.improvement(10.0, np.array([5.0, np.inf]))
    assert imp[0] == 0.5 and imp[1] == -math.inf


def test_cli_pendulum_writes_all_files(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["pendulum", "--plant", "cartpole-analytic", "--runs", "2", "--iterations", "3",
                 "--out", str(out), "--quiet"])
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert {"config.json", "runs.jsonl", "summary.json", "timing.json",
            "fig4a_learning_curves.png", "fig4b_improvement_hist.png"} <= names
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary) and set(summary["methods"]) == {"hybrid", "model_free"}
    for m in summary["methods"].values():
        assert METHOD_KEYS <= set(m)
    runs = load_jsonl(out / "runs.jsonl")
    assert len(runs) == 4 and {r["method"] for r in runs} == {"hybrid", "model_free"}
    for r in runs:  # strict JSON: a failed run's cost is null beside stabilised = false
        assert (r["final_cost"] is None) == (not r["stabilised"])
        assert len(r["cost_curve"]) == 4 and len(r["K_curve"]) == 4
    config = json.loads((out / "config.json").read_text())
    assert config["search"]["M"] == 3 and config["experiment"] == "pendulum"
    assert "mujoco" in json.loads((out / "provenance.json").read_text())["versions"]


def test_cli_refuses_non_empty_out_and_bad_flags(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    code = main(["pendulum", "--runs", "1", "--iterations", "1", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "not empty" in err and len(err.strip().splitlines()) == 1
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    for argv, needle in ((["--runs", "0"], "must be in [1"), (["--preset", "nope"], "preset"),
                         (["--iterations", "x"], "integer")):
        code = main(["pendulum", *argv, "--out", str(tmp_path / "new"), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and not (tmp_path / "new").exists()


def test_interrupted_run_leaves_no_directory(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr("hybridpg_mj.report.figures.improvement_histogram", boom)
    out = tmp_path / "res"
    with pytest.raises(RuntimeError):
        main(["pendulum", "--plant", "cartpole-analytic", "--runs", "1", "--iterations", "1",
              "--out", str(out), "--quiet"])
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_default_preset_reproduces_the_papers_claims_on_20_runs():
    """Slow: 20 runs per method at the default preset."""
    res = pend.run_pendulum(pend.PendulumConfig(runs=20, seed=1))
    s = pend.summary(res)
    hy, mf = s["methods"]["hybrid"], s["methods"]["model_free"]
    assert hy["stabilised_rate"] == 1.0
    assert hy["improvement_median"] >= 0.98 * s["available_improvement"]
    assert mf["stabilised_rate"] <= 0.8
    ok = np.array(res.methods) == "model_free"
    final = res.search.cost[ok, -1]
    assert np.all(final[np.isfinite(final)] < res.c_lin)  # stabilised ones improve on LQR


def test_least_squares_linear_model_gives_nearly_the_same_k_lin():
    """(A, B) estimated from 200 one-step transitions near the origin (scale 1e-3): the
    LQR gain is within 1e-4 relative of the finite-difference one (measured: 4e-7), and
    still stabilises."""
    import dataclasses

    base = _quick(runs=1, M=1)
    ls = pend.run_pendulum(dataclasses.replace(base, linear_model="lstsq"))
    fd = pend.run_pendulum(base)
    assert np.linalg.norm(ls.k_lin - fd.k_lin) < 1e-4 * np.linalg.norm(fd.k_lin)
    assert np.isfinite(ls.c_lin) and ls.search.stabilised[0]


def test_a_run_does_not_depend_on_how_many_runs_there_are():
    """Run j of each method draws from SeedSequence(seed, (1, method, j)) alone: with 1 or 2
    runs per method, model-free run 0 (same box gain) follows the same path exactly."""
    one = pend.run_pendulum(_quick(runs=1, M=5, plant="cartpole-analytic"))
    two = pend.run_pendulum(_quick(runs=2, M=5, plant="cartpole-analytic"))
    np.testing.assert_array_equal(one.search.K[1], two.search.K[2])  # model-free run 0
    np.testing.assert_array_equal(one.search.K[0], two.search.K[0])  # hybrid run 0
