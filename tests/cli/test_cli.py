"""The CLI contracts: keys, strict JSON, one-line errors with exit status 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hybridpg_mj.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_linearize_contract(capsys):
    code, out, _ = run(capsys, "linearize", "--json")
    assert code == 0
    obj = json.loads(out)
    assert set(obj) == {"plant", "dt", "A", "B", "K_lin", "P", "spectral_radius"}
    A, B, K = (np.array(obj[k]) for k in ("A", "B", "K_lin"))
    rho = np.abs(np.linalg.eigvals(A - B @ K)).max()
    assert rho == pytest.approx(obj["spectral_radius"]) and rho < 1


def test_cost_of_k_lin_and_of_zero(capsys):
    _, out, _ = run(capsys, "linearize", "--json", "--plant", "cartpole-analytic")
    K = json.loads(out)["K_lin"]
    code, out, _ = run(capsys, "cost", "--plant", "cartpole-analytic", "--K", json.dumps(K),
                       "--json")
    obj = json.loads(out)
    assert code == 0 and obj["stabilised"] and obj["cost"] > 0
    code, out, _ = run(capsys, "cost", "--K", "[[0, 0, 0, 0]]", "--json")
    obj = json.loads(out)
    assert code == 0 and obj["cost"] is None and obj["stabilised"] is False
    assert obj["outcome"] == "unstable" and obj["spectral_radius"] > 1


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["linearize", "--plant", "nope"], "invalid choice"),
        (["linearize", "--mjcf", "/nonexistent/cartpole.xml"], "not found"),
        (["cost", "--K", "[[1, 2]]"], "shape"),
        (["cost", "--K", "[[1, 2, 3, NaN]]"], "non-finite"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--x0", "[1, 2, 3, Infinity]"], "non-finite"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--T", "0"], "must be in [1,"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--r", "[0]"], "positive definite"),
        (["linearize", "--q", "[1, 1, 1, -1]"], "semidefinite"),
        (["cost", "--K", "not json"], "JSON"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--T", "99999999"], "must be in [1, 1000000]"),
        (["cost", "--plant", "cartpole-analytic", "--mjcf", "x.xml", "--K", "[[1, 2, 3, 4]]"],
         "MuJoCo plants only"),
        (["bench", "--threads", "100000"], "must be in [1, 256]"),
        (["cost", "--K", '[[1, 2, 3, "4"]]'], "numbers only"),
        (["cost", "--K", "[[1, 2, 3, true]]"], "numbers only"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--x0", "[0, 0, 0, 0]"], "equilibrium"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--horizon", "0"], "> 0 seconds"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--max-horizon", "inf"], "finite"),
        (["cost", "--K", "[[1, 2, 3, 4]]", "--tol", "1.5"], "(0, 1)"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and needle in err


def test_mjcf_with_a_zero_time_step_is_refused(tmp_path, capsys):
    path = tmp_path / "zero.xml"
    path.write_text('<mujoco><option timestep="0"/><worldbody><body><joint name="s" '
                    'type="slide" axis="1 0 0"/><geom size="0.1" mass="1"/></body>'
                    '</worldbody><actuator><motor joint="s"/></actuator></mujoco>')
    code = main(["cost", "--model", str(path), "--K", "[[1, 1]]"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "timestep must be > 0" in err[0]


def test_malformed_mjcf_names_the_file(capsys, tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    code, _, err = run(capsys, "linearize", "--mjcf", str(bad))
    assert code == 2 and "broken.xml" in err and len(err.strip().splitlines()) == 1


def test_unstabilisable_mjcf_is_reported(capsys, tmp_path):
    from hybridpg_mj.plants import model_path

    xml = model_path("cartpole.xml").read_text().replace('gear="1"', 'gear="0"')
    path = tmp_path / "no_input.xml"
    path.write_text(xml)
    code, _, err = run(capsys, "linearize", "--mjcf", str(path))
    assert code == 2 and "not stabilisable" in err


def test_console_script_runs_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "hybridpg_mj.cli", "cost", "--K", "[[1]]"],
        capture_output=True, text=True, cwd=tmp_path,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_bench_contract(capsys):
    code, out, _ = run(capsys, "bench", "--batch", "8", "--steps", "20", "--threads", "1",
                       "--json")
    obj = json.loads(out)
    assert code == 0
    assert set(obj) == {"engine_path", "engine_steps_per_s", "numpy_engine_steps_per_s",
                        "open_loop_steps_per_s", "python_loop_steps_per_s",
                        "step_loop_steps_per_s", "ratio_vs_open_loop",
                        "ratio_numpy_engine_vs_open_loop", "ratio_vs_numpy_engine",
                        "ratio_step_loop_vs_open_loop", "ratio_vs_step_loop",
                        "ratio_vs_python_loop", "batch", "steps", "threads"}
    assert obj["engine_path"] == "native"  # numba is a dependency: the native path runs
    assert obj["ratio_vs_numpy_engine"] == (obj["engine_steps_per_s"]
                                            / obj["numpy_engine_steps_per_s"])
    assert min(obj["engine_steps_per_s"], obj["open_loop_steps_per_s"],
               obj["python_loop_steps_per_s"], obj["step_loop_steps_per_s"]) > 0
    assert obj["ratio_vs_step_loop"] == obj["engine_steps_per_s"] / obj["step_loop_steps_per_s"]
    assert (obj["batch"], obj["steps"], obj["threads"]) == (8, 20, 1)


def test_bench_job_contract(capsys):
    """The reduced main job's counts add up, and each ratio is the quotient of the rates it
    names (measured in this one run)."""
    code, out, _ = run(capsys, "bench", "--job", "pendulum", "--runs", "1", "--iterations", "2",
                       "--threads", "1", "--json")
    obj = json.loads(out)
    assert code == 0
    rollouts = 8 * 600  # an iteration's 8 rollouts of T = 600 transitions, per run
    assert 0 < obj["search_env_steps"] <= 2 * 2 * rollouts  # 2 runs, 2 iterations at most
    assert obj["search_env_steps"] % rollouts == 0
    assert obj["simulated_env_steps"] >= obj["search_env_steps"] + obj["verdict_env_steps"]
    assert obj["discarded_share"] == 1 - ((obj["search_env_steps"] + obj["verdict_env_steps"])
                                          / obj["simulated_env_steps"])
    assert obj["rows_per_call"] == obj["simulated_env_steps"] / obj["simulator_calls"]
    for ratio, (a, b) in {"ratio_vs_open_loop": ("job", "open_loop"),
                          "ratio_vs_step_loop": ("job", "step_loop"),
                          "ratio_step_loop_vs_open_loop": ("step_loop", "open_loop")}.items():
        assert obj[ratio] == obj[f"{a}_steps_per_s"] / obj[f"{b}_steps_per_s"]
    assert obj["open_loop_batch"] == 16 and obj["threads"] == 1


def test_bad_out_paths_are_one_line_and_leave_nothing(capsys, tmp_path, monkeypatch):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    for out in (str(blocker / "sub"), str(blocker)):
        code, _, err = run(capsys, "pendulum", "--runs", "1", "--iterations", "1", "--out", out,
                           "--quiet")
        assert code == 2 and len(err.strip().splitlines()) == 1, err
    # '.' in an empty directory is a valid target: written in place, nothing stray beside
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    code, _, err = run(capsys, "landscape", "--example", "1", "--quick", "--out", ".",
                       "--quiet")
    assert code == 0, err
    assert (work / "summary.json").exists() and not list(tmp_path.glob(".*partial*"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "work"]


def test_mujoco_warnings_become_one_notice_and_the_handler_is_restored(capfd):
    import mujoco

    pytest.importorskip("gymnasium")
    # a gain with which MuJoCo warns about an unstable simulation (Nan in QACC)
    code = main(["cost", "--plant", "gym-inverted-double-pendulum", "--K",
                 "[[-50, -50, -50, -50, -50, -50]]", "--json"])
    assert code == 0
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err
    notices = [line for line in err.splitlines() if "MuJoCo warned" in line]
    assert len(notices) == 1 and "diverged" in notices[0]
    assert json.loads(out)["outcome"] in ("diverged", "unstable")
    assert mujoco.get_mju_user_warning() is None
