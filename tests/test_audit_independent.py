"""The independent audit (runners/audit_verdict.py): its own plain-mujoco loop and ρ agree
with the project's on K_lin, a clear failure is judged alike, and --quick runs."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "runners" / "audit_verdict.py"


@pytest.fixture(scope="module")
def audit():
    spec = importlib.util.spec_from_file_location("audit_verdict_independent", RUNNER)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def own(audit):
    plant = audit.CartPole()
    A, B = plant.linearise()
    return plant, A, B, audit.dlqr(A, B)


def _hybridpg(*args: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hybridpg_mj", *args, "--json"],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_runner_is_independent_of_the_project_engine():
    text = RUNNER.read_text()
    reference_part = text[: text.index("def project_cli")]  # the plant, loop and reference
    assert "from hybridpg_mj" not in reference_part and "import hybridpg_mj" not in reference_part
    assert "mujoco.batch" not in text


def test_own_cost_of_k_lin_equals_hybridpg_cost(audit, own):
    plant, _, _, k_lin = own
    cli = _hybridpg("cost", "--K", json.dumps(k_lin.tolist()))
    assert cli["outcome"] == "converged"
    for engine in ("mjstep", "rollout"):
        c = audit.own_cost(plant, k_lin, engine)
        assert abs(c - cli["cost"]) <= 1e-9 * abs(cli["cost"]), (engine, c, cli["cost"])


def test_own_rho_of_k_lin_equals_project_linearize(audit, own):
    _, A, B, k_lin = own
    lin = _hybridpg("linearize")
    rho = audit.spectral_radius(A, B, k_lin[None])[0]
    assert abs(rho - lin["spectral_radius"]) <= 1e-6
    np.testing.assert_allclose(k_lin, lin["K_lin"], rtol=1e-6, atol=1e-9)


def test_zero_gain_fails_with_rho_above_one_and_project_calls_it_unstable(audit, own):
    plant, A, B, _ = own
    K = np.zeros((1, 1, 4))
    rho = audit.spectral_radius(A, B, K)
    assert rho[0] > 1
    A_h, B_h = plant.linearise(plant.qpos_eq + np.array([0.0, np.pi]))
    loop = audit.Loop(plant, "mjstep", K, audit.X0, threads=1)
    per_s = round(1 / plant.dt)
    norms = loop.run(60 * per_s, sample_every=per_s)
    verdict, reason = audit.classify(plant, K, rho, norms, loop.x, loop.diverged,
                                     audit.spectral_radius(A_h, B_h, K))
    assert verdict == ["fails"] and reason[0] in ("rho>=1", "diverged")
    cli = _hybridpg("cost", "--K", "[[0, 0, 0, 0]]")
    assert cli["outcome"] == "unstable" and not cli["stabilised"]
    assert abs(cli["spectral_radius"] - rho[0]) <= 1e-9


@pytest.mark.slow  # the audit's own cost is checked against the project by the tests above
def test_quick_mode_runs_and_prints_counts(tmp_path):
    out = tmp_path / "audit.jsonl"
    proc = subprocess.run([sys.executable, str(RUNNER), "--quick", "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=50)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert "agree to 1e-9" in proc.stdout
    for label in ("false stabilised", "converging called failed", "undecided by the reference",
                  "max |rho_project - rho_own|"):
        assert label in proc.stdout
    line = next(x for x in proc.stdout.splitlines() if x.startswith("SUMMARY "))
    summary = json.loads(line[len("SUMMARY "):])
    assert summary["gains"] == 100
    assert sum(summary["reference"].values()) == 100
    assert sum(summary["project"].values()) == 100
    assert summary["cost_K_lin"]["max_rel_diff"] <= 1e-9
    assert summary["max_abs_rho_diff"] <= 1e-6
    for key in ("false_stabilised", "converging_called_failed", "undecided"):
        assert isinstance(summary[key], int) and summary[key] >= 0
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert rows[-1]["kind"] == "summary"
    assert len(rows) - 1 == summary["false_stabilised"] + summary["converging_called_failed"]


def test_project_summation_order_reproduces_the_project_trajectory(audit, own):
    """The only arithmetic difference from the project's loop is the order in which
    u = -K x is summed: with the project's (left to right) the states are bit-identical,
    also on a gain with a chaotic transient (the pole turns over several times)."""
    from hybridpg_mj.plants import make_plant
    from hybridpg_mj.rollout import ClosedLoop

    plant, _, _, k_lin = own
    chaotic = [[-0.6376625415356564, 10.821164203901182, -1.4537524232049617,
                4.705311812014674]]
    K = np.stack([k_lin, np.array(chaotic)])
    project = ClosedLoop(make_plant("cartpole"), K, audit.X0, np.eye(4), np.eye(1))
    project.run(1200, accumulate=False)
    for engine in ("mjstep", "rollout"):
        loop = audit.Loop(plant, engine, K, audit.X0, threads=1, u_order="sequential")
        loop.run(1200)
        np.testing.assert_array_equal(loop.x, project.x)
        loop.close()
