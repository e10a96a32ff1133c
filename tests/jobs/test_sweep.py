"""``hybridpg sweep``: validation, identical results whatever the schedule, crash-safe resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybridpg_mj.__main__ import main
from hybridpg_mj.jobs import sweep

ROOT = Path(__file__).resolve().parents[2]

ISSUE_EXAMPLE = """\
[[experiment]]
kind = "pendulum"
plant = "cartpole"
preset = "default"
runs = 4
seed = 3
set = { "search.M" = 8 }
grid = { "search.eta" = [5e-4, 1e-3], "search.r" = [1e-3, 1e-2] }
"""

# 8 units of a fraction of a second each: two seeds x four (eta, r) points
TINY = """\
description = "tiny synthetic sweep (tests)"
[[experiment]]
kind = "synthetic"
name = "tiny"
runs = 1
ells = [0.02]
set = { "search.M" = 12 }
grid = { seed = [0, 1], "search.eta" = [5e-4, 2e-3], "search.r" = [1e-3, 1e-2] }
"""
TINY_UNITS = 8


def _file(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """The tiny sweep file and its uninterrupted reference run (one worker, in process)."""
    d = tmp_path_factory.mktemp("tiny")
    path = _file(d, TINY)
    assert main(["sweep", str(path), "--out", str(d / "ref"), "--workers", "1", "--quiet"]) == 0
    return path


def _summary(out: Path) -> str:
    return (out / "summary.json").read_text()


def test_issue_example_plans_as_written(tmp_path, capsys):
    path = _file(tmp_path, ISSUE_EXAMPLE)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--print-plan"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 5 and out[-1].startswith("4 units")
    # 2 methods x 4 runs x M = 8 x 8 rollouts (two-point, J = 4) x T = 600
    assert all("budget=307,200" in line for line in out[:4])
    assert "search.eta=0.0005 search.r=0.01" in out[1]
    assert not (tmp_path / "o").exists()
    units = sweep.load_plan(path).units
    assert [u.config["search"]["M"] for u in units] == [8] * 4
    assert {(u.config["search"]["eta"], u.config["search"]["r"]) for u in units} == {
        (5e-4, 1e-3), (5e-4, 1e-2), (1e-3, 1e-3), (1e-3, 1e-2)}
    assert all(u.config["plant"] == "cartpole" and u.config["seed"] == 3 for u in units)



def test_the_leaderboard_starts_its_longest_units_first():
    """The schedule is a permutation of the plan: the units that judge from an evaluation
    set on the 5-substep cards come before any cart-pole unit, ties in the file's order."""
    plan = sweep.load_plan(ROOT / "runners" / "leaderboard.toml")
    order = sweep.schedule(list(plan.units))
    assert sorted(u.id for u in order) == sorted(u.id for u in plan.units)
    works = [u.work for u in order]
    assert works == sorted(works, reverse=True)
    heavy = [i for i, u in enumerate(order) if u.grid["tasks"][0] in (
        "double-cartpole", "gym-inverted-double-pendulum") and u.grid["condition"] != "paper"]
    light = [i for i, u in enumerate(order) if u.grid["tasks"][0].startswith("cartpole")]
    assert len(heavy) == 6 and len(light) == 8 and max(heavy) < min(light)
    for a, b in zip(order, order[1:], strict=False):
        if a.work == b.work:
            assert plan.units.index(a) < plan.units.index(b)

BAD = {
    "unknown key": ('[[experiment]]\nkind = "pendulum"\nplnt = "cartpole"\n', "plnt"),
    "unknown dotted key": ('[[experiment]]\nkind = "synthetic"\nset = { "search.etaa" = 1 }\n',
                           "search.etaa"),
    "unknown top-level key": ('[[experimnt]]\nkind = "synthetic"\n', "experimnt"),
    "empty grid": ('[[experiment]]\nkind = "synthetic"\ngrid = {}\n', "grid"),
    "grid key without values": ('[[experiment]]\nkind = "synthetic"\n'
                                'grid = { "search.eta" = [] }\n', "search.eta"),
    "wrong type": ('[[experiment]]\nkind = "pendulum"\nruns = "4"\n', "runs"),
    "wrong type in grid": ('[[experiment]]\nkind = "synthetic"\n'
                           'grid = { "search.r" = [1e-3, "big"] }\n', "search.r"),
    "grid not a list": ('[[experiment]]\nkind = "synthetic"\ngrid = { "search.r" = 0.1 }\n',
                        "search.r"),
    "out of range": ('[[experiment]]\nkind = "synthetic"\nruns = 0\n', "runs"),
    "unknown kind": ('[[experiment]]\nkind = "pendulm"\n', "kind"),
    "unknown preset": ('[[experiment]]\nkind = "synthetic"\npreset = "fast"\n', "preset"),
    "no experiment": ('description = "nothing"\n', "experiment"),
    "not TOML": ("[[experiment\n", "not valid toml"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_sweep_files_exit_2_and_write_nothing(tmp_path, capsys, case):
    text, key = BAD[case]
    path = _file(tmp_path, text)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("hybridpg: error: ")
    assert key in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.toml"]


def test_one_and_two_workers_give_the_same_summary(tiny, tmp_path):
    out = tmp_path / "two"
    assert main(["sweep", str(tiny), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")
    summary = json.loads(_summary(out))
    assert summary["units"] == TINY_UNITS and len(summary["points"]) == TINY_UNITS
    point = summary["points"][-1]
    assert point["grid"] == {"seed": 1, "search.eta": 2e-3, "search.r": 1e-2}
    assert point["overrides"]["runs"] == 1 and point["overrides"]["search.M"] == 12
    assert point["summary"]["seed"] == 1 and point["summary"]["methods"]["hybrid"]
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    timing = json.loads((out / "timing.json").read_text())
    assert timing["workers"] == 2 and len({u["pid"] for u in timing["units"].values()}) == 2


def test_thread_pool_gives_the_same_summary(tiny, tmp_path):
    out = tmp_path / "threads"
    assert main(["sweep", str(tiny), "--out", str(out), "--workers", "2", "--local-pool",
                 "thread", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")


def _children(pid: int, workers_only: bool = False) -> list[int]:
    """The PIDs of the direct children of ``pid`` (Linux's /proc); ``workers_only``: those
    that run a unit (multiprocessing's spawned workers, not its resource tracker)."""
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    out = []
    for c in text.split():
        try:
            cmd = Path(f"/proc/{c}/cmdline").read_bytes()
        except OSError:
            continue
        if not workers_only or b"spawn_main" in cmd:
            out.append(int(c))
    return out


def _wait_gone(pids: list[int], timeout_s: float = 60.0) -> None:
    """Wait (polling, bounded) until none of ``pids`` exists."""
    deadline = time.monotonic() + timeout_s
    for pid in pids:
        while Path(f"/proc/{pid}").exists():
            assert time.monotonic() < deadline, f"process {pid} did not end"
            time.sleep(0.05)


def _run_in_subprocess(path: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hybridpg_mj", "sweep", str(path), "--out",
                             str(out), "--quiet", *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


@pytest.mark.parametrize("workers", [pytest.param("1", marks=pytest.mark.slow), "2"])
def test_sigkill_then_resume_gives_the_uninterrupted_summary(tiny, tmp_path, workers):
    out = tmp_path / "killed"
    proc = _run_in_subprocess(tiny, out, "--workers", workers)
    units = out / "units"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if units.is_dir() and len(list(units.glob("*.json"))) >= 2:
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    workers = _children(proc.pid)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _wait_gone(workers)  # orphaned workers notice their parent is gone and exit
    finished = {p.name: p.stat().st_ino for p in units.glob("*.json")}
    assert 2 <= len(finished) < TINY_UNITS
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "partial" and manifest["units"] == TINY_UNITS
    assert not (out / "summary.json").exists()

    assert main(["sweep", str(tiny), "--out", str(out)]) == 2  # refuses without --resume
    assert main(["sweep", str(tiny), "--out", str(out), "--resume", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")
    after = {p.name: p.stat().st_ino for p in units.glob("*.json")}
    assert len(after) == TINY_UNITS  # no unit lost
    assert all(after[name] == ino for name, ino in finished.items())  # none run twice
    timing = json.loads((out / "timing.json").read_text())
    assert timing["units_run"] + len(finished) == TINY_UNITS
    assert timing["units_skipped"] == len(finished)
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"
    assert not list(out.rglob(".*.tmp-*"))


def test_resume_refuses_another_plan_and_force_starts_over(tiny, tmp_path, capsys):
    out = tmp_path / "o"
    other = _file(tmp_path, TINY.replace('"search.M" = 12', '"search.M" = 3'), "other.toml")
    assert main(["sweep", str(other), "--out", str(out), "--quiet", "--workers", "1"]) == 0
    capsys.readouterr()
    assert main(["sweep", str(tiny), "--out", str(out), "--resume"]) == 2
    assert "different sweep plan" in capsys.readouterr().err
    assert main(["sweep", str(tiny), "--out", str(out), "--force", "--quiet", "--workers",
                 "1"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")


def test_refuses_a_directory_it_did_not_write(tiny, tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["sweep", str(tiny), "--out", str(out), "--force"]) == 2
    assert "not written by hybridpg" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "keep me"


def test_force_keeps_a_users_file_in_a_sweep_and_in_a_run_directory(tiny, tmp_path, capsys):
    import shutil

    from hybridpg_mj.files.outdir import ResultsDir

    out = tmp_path / "s"
    shutil.copytree(tiny.parent / "ref", out)
    (out / "notes.txt").write_text("mine\n")
    assert main(["sweep", str(tiny), "--out", str(out), "--force", "--quiet"]) == 2
    assert "notes.txt" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine\n"
    run = tmp_path / "run"
    with ResultsDir(run) as d:  # a pendulum-like results directory
        d.json("summary.json", {})
    (run / "notes.txt").write_text("mine\n")
    assert main(["sweep", str(tiny), "--out", str(run), "--force", "--quiet"]) == 2
    assert (run / "notes.txt").read_text() == "mine\n"


def test_resume_refuses_a_units_link_and_keeps_a_users_temp_file(tiny, tmp_path, capsys):
    import shutil

    out, victim = tmp_path / "s", tmp_path / "victim"
    shutil.copytree(tiny.parent / "ref", out)
    victim.mkdir()
    (victim / ".keep.tmp-1").write_text("mine\n")
    shutil.rmtree(out / "units")
    (out / "units").symlink_to(victim)
    assert main(["sweep", str(tiny), "--out", str(out), "--resume", "--quiet"]) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert [p.name for p in victim.iterdir()] == [".keep.tmp-1"]


def test_plot_of_a_sweep_refuses_a_link_a_copy_and_a_held_lock(tiny, tmp_path, capsys):
    import shutil

    from hybridpg_mj.files.outdir import OutLock

    out, victim = tmp_path / "s", tmp_path / "victim"
    shutil.copytree(tiny.parent / "ref", out)
    victim.mkdir()
    (out / "figures").symlink_to(victim)
    assert main(["plot", str(out)]) == 2
    assert "symbolic link" in capsys.readouterr().err and list(victim.iterdir()) == []
    (out / "figures").unlink()
    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy(out / "manifest.json", copy / "manifest.json")  # no marker: not the tool's
    assert main(["plot", str(copy)]) == 2
    assert "not a results directory" in capsys.readouterr().err
    assert sorted(p.name for p in copy.iterdir()) == ["manifest.json"]
    lock = OutLock(out.resolve())
    lock.acquire()  # a sweep still running into it
    try:
        assert main(["plot", str(out)]) == 2
        assert "being written by another" in capsys.readouterr().err
    finally:
        lock.release()
    assert main(["plot", str(out)]) == 0  # and with nothing in its way it draws
    capsys.readouterr()
    assert main(["sweep", str(tiny), "--out", str(out), "--force", "--quiet"]) == 0


def test_a_workers_mujoco_warnings_are_counted_not_printed(monkeypatch, capfd):
    """In a worker, each MuJoCo warning (a failing gain's blown-up acceleration) is counted
    into the unit's timing and nothing is printed; the callback before is put back."""
    import mujoco

    from hybridpg_mj.jobs import backends
    from hybridpg_mj.plants import model_path

    def blows_up(kind, config, threads, cache=True):
        m = mujoco.MjModel.from_xml_path(str(model_path("double_cartpole.xml")))
        for _ in range(3):
            d = mujoco.MjData(m)
            d.qvel[:] = 1e300
            mujoco.mj_step(m, d)
        return {"summary": None, "error": None, "timing": {"wall_s": 0.0}}

    monkeypatch.setattr(backends, "execute_unit", blows_up)
    before = mujoco.get_mju_user_warning()
    unit = sweep.Unit("u", "benchmark", 0, "x", 0, {}, {}, {}, 0)
    uid, record = backends._run_in_worker((unit, 1, True))
    assert uid == "u" and record["timing"]["mujoco_warnings"] == 3
    assert mujoco.get_mju_user_warning() is before
    out, err = capfd.readouterr()
    assert "WARNING" not in out + err


def test_a_killed_worker_fails_its_unit_and_the_sweep_goes_on(tiny, tmp_path):
    """SIGKILL of a worker (as the OOM killer would): its unit is failed with the reason,
    the others finish, the lock is released, exit status 3; --resume runs it again.

    From outside, a worker between two units (its result sent, the next not yet given) is
    not told apart from a busy one; a kill that lands there fails no unit, which is seen
    (exit 0, every unit done) and the sweep is run again, at most three times."""
    out = tmp_path / "s"
    for attempt in range(3):
        proc = subprocess.Popen([sys.executable, "-m", "hybridpg_mj", "sweep", str(tiny),
                                 "--out", str(out), "--quiet", "--workers", "2",
                                 *(["--force"] if attempt else [])],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while not (out / "units").is_dir() or not _children(proc.pid, True):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        os.kill(_children(proc.pid, True)[0], signal.SIGKILL)
        err = proc.communicate(timeout=300)[1]
        if proc.returncode != 0:
            break
        assert len(list((out / "units").glob("*.json"))) == TINY_UNITS, err
    assert proc.returncode == 3, err
    summary = json.loads((out / "summary.json").read_text())
    failed = [p for p in summary["points"] if p["error"] is not None]
    assert len(failed) == 1 and "killed by SIGKILL" in failed[0]["error"]
    assert failed[0]["unit"] in err and not (tmp_path / ".s.lock").exists()
    assert main(["sweep", str(tiny), "--out", str(out), "--resume", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")


def test_a_damaged_unit_file_is_run_again_on_resume(tiny, tmp_path):
    import shutil

    out = tmp_path / "s"
    shutil.copytree(tiny.parent / "ref", out)
    unit = sorted((out / "units").glob("*.json"))[0]
    rec = json.loads(unit.read_text())
    rec["summary"] = {}  # edited by hand: not a summary of its kind
    unit.write_text(json.dumps(rec))
    assert main(["sweep", str(tiny), "--out", str(out), "--resume", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")


def test_ray_missing_is_one_line_naming_the_extra(tiny, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    assert main(["sweep", str(tiny), "--out", str(tmp_path / "o"), "--backend", "ray"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'hybridpg_mj[ray]'" in err
    assert not (tmp_path / "o").exists()


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.ray
def test_ray_gives_the_local_summary(tiny, tmp_path, local_ray):
    out = tmp_path / "ray"
    assert main(["sweep", str(tiny), "--out", str(out), "--backend", "ray", "--quiet"]) == 0
    assert _summary(out) == _summary(tiny.parent / "ref")
    assert local_ray.is_initialized()  # a running instance is joined, not shut down
    timing = json.loads((out / "timing.json").read_text())
    assert timing["backend"] == "ray" and timing["units_run"] == TINY_UNITS


# a leaderboard split by task: two units of a few seconds (one card each, two methods)
BOARD = """\
[[experiment]]
kind = "benchmark"
name = "board"
seeds = [0]
runs = 1
budget = 9600
init_batch = 512
methods = [{ name = "zo-natural" }, { name = "nelder-mead" }]
grid = { tasks = [["cartpole-analytic"], ["cartpole"]] }
"""


@pytest.fixture(scope="module")
def board(tmp_path_factory) -> Path:
    """The leaderboard sweep file and its run on two local workers."""
    d = tmp_path_factory.mktemp("board")
    path = _file(d, BOARD)
    assert main(["sweep", str(path), "--out", str(d / "ref"), "--workers", "2", "--quiet"]) == 0
    return path


def test_a_leaderboard_unit_equals_the_benchmark_command(board, tmp_path):
    """Each unit's summary is ``hybridpg benchmark``'s ``summary.json`` for its task, and
    ``summary.parquet`` has its rows: task x method x start."""
    import pyarrow.parquet as pq

    summary = json.loads(_summary(board.parent / "ref"))
    assert [p["grid"] for p in summary["points"]] == [{"tasks": ["cartpole-analytic"]},
                                                      {"tasks": ["cartpole"]}]
    for p, task in zip(summary["points"], ("cartpole-analytic", "cartpole"), strict=True):
        out = tmp_path / task
        assert main(["benchmark", "--seeds", "0", "--runs", "1", "--quiet", "--out", str(out),
                     "--set", f'tasks=["{task}"]', "--set", "budget=9600",
                     "--set", "init_batch=512", "--set",
                     'methods=[{"name": "zo-natural"}, {"name": "nelder-mead"}]']) == 0
        assert p["error"] is None
        assert json.dumps(p["summary"]) == json.dumps(json.loads(_summary(out)))
    rows = pq.read_table(board.parent / "ref" / "summary.parquet").to_pylist()
    board_rows = [r for p in summary["points"] for r in p["summary"]["leaderboard"]]
    assert [(r["task"], r["method"], r["start"]) for r in rows] == \
        [(r["task"], r["method"], r["start"]) for r in board_rows]
    assert len(rows) == 2 * 2 * 2
    for mine, theirs in zip(rows, board_rows, strict=True):
        assert mine["stabilised_rate"] == theirs["stabilised_rate"]
        gap = theirs["final_gap"]
        assert mine["final_gap_median"] == (float("inf") if gap is None else gap)
    timing = json.loads((board.parent / "ref" / "timing.json").read_text())
    # the samples every run received: 2 methods x 2 starts x 1 seed x 1 run, 9 600 at most
    assert 0 < timing["samples"] <= 2 * 4 * 9600 and timing["eval_samples"] == 0


def test_a_leaderboard_sweep_plans_and_plots(board, tmp_path, capsys):
    assert main(["sweep", str(board), "--out", str(tmp_path / "p"), "--print-plan"]) == 0
    plan = capsys.readouterr().out.splitlines()
    # runs: 2 methods x 2 starts; budget: 9 600 samples each
    runs = "runs=1 per task, method, start and seed (4 in all)  budget=38,400"
    assert runs in plan[0] and runs in plan[1]
    assert plan[-1].startswith("2 units, sample budget 76,800")
    out = board.parent / "ref"
    assert main(["plot", str(out)]) == 0
    text = (out / "figures" / "leaderboard.md").read_text()
    assert text.startswith("## Condition `paper`\n")
    lines = text.splitlines()
    head = lines.index("| method | start | cartpole-analytic | cartpole |")
    assert [line.split(" | ")[:2] for line in lines[head + 2:head + 6]] == [
        ["| zo-natural", "k_lin"], ["| zo-natural", "box"], ["| nelder-mead", "k_lin"],
        ["| nelder-mead", "box"]]
    assert (out / "figures" / "board_vs_tasks.png").stat().st_size > 0


def test_the_sweep_leaderboard_keeps_each_condition_apart(board):
    """Two conditions of the same tasks and methods: one section each, no cell of one
    overwritten by the other's."""
    import copy

    from hybridpg_mj.report.sweep import boards

    summary = json.loads(_summary(board.parent / "ref"))
    other = copy.deepcopy(summary["points"])
    for p in other:
        p["summary"]["condition"]["name"] = "spread"
        for r in p["summary"]["leaderboard"]:
            r["stabilised_rate"] = 0.25
    text = boards({"points": summary["points"] + other})
    paper, spread = text.split("## Condition `spread`")
    assert paper.startswith("## Condition `paper`")
    assert " 25 % ·" not in paper and paper.count(" 100 % ·") + paper.count(" 0 % ·") >= 8
    assert spread.count(" 25 % ·") == 8
    # pooled over the two tasks: counts of runs, here 2 per method and start
    spread, side = spread.split("## The conditions side by side")
    assert "| zo-natural | k_lin | " in spread and spread.count(" | 0/2 |") >= 4
    # and the two side by side: a column per condition, the same counts as each section's
    assert "| method | `paper` | `spread` |" in side
    for line in side.splitlines():
        if line.startswith("| zo-natural |"):
            cells = [c.strip() for c in line.strip("|").split("|")[1:]]
            assert len(cells) == 2 and all(c.endswith(" of 2") for c in cells)


@pytest.mark.ray
@pytest.mark.slow  # the Ray backend is checked on every run by test_ray_gives_the_local_summary
def test_ray_gives_the_local_leaderboard(board, tmp_path, local_ray):
    out = tmp_path / "ray"
    assert main(["sweep", str(board), "--out", str(out), "--backend", "ray", "--quiet"]) == 0
    assert _summary(out) == _summary(board.parent / "ref")


def test_a_pendulum_unit_does_not_depend_on_rollout_threads():
    """The pendulum's MuJoCo rollouts are threaded: a unit's summary is the same on 1 and 2
    threads (so on any worker count)."""
    from hybridpg_mj.config import from_dict, to_dict
    from hybridpg_mj.experiments.pendulum import PendulumConfig
    from hybridpg_mj.jobs.units import execute_unit

    doc = {"experiment": "pendulum", **to_dict(from_dict(
        PendulumConfig, {"plant": "cartpole", "runs": 2, "search": {"M": 3},
                         "init_batch": 512}))}
    one = execute_unit("pendulum", doc, 1)
    two = execute_unit("pendulum", doc, 2)
    assert one["error"] is None and one["timing"]["threads"] == 1
    assert two["timing"]["threads"] == 2
    assert json.dumps(one["summary"]) == json.dumps(two["summary"])


MAPS = """\
[[experiment]]
kind = "synthetic"
name = "synthetic/two_point"
runs = 1
ells = [0.04]
set = { "search.M" = 5 }
grid = { "search.eta" = [1e-3, 1e-2], "search.r" = [1e-3, 1e-2] }
[[experiment]]
kind = "synthetic"
name = "synthetic/J"
runs = 1
ells = [0.04]
set = { "search.M" = 5 }
grid = { "search.J" = [2] }
"""


@pytest.mark.slow  # a runner over the maps that test_a_leaderboard_sweep_plans_and_plots draws
def test_sensitivity_runner_draws_the_maps(tmp_path):
    path = _file(tmp_path, MAPS)
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, str(root / "runners" / "sensitivity.py"), "--sweep",
                           str(path), "--out", str(tmp_path / "s"), "--workers", "1",
                           "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    names = sorted(Path(line).name for line in proc.stdout.split())
    assert names == ["synthetic_J_T.png", "synthetic_two_point_eta_r.png"]
    assert all((tmp_path / "s" / "figures" / n).stat().st_size > 0 for n in names)


def test_plot_partial_prints_the_finished_units_and_writes_nothing(board, tmp_path, capsys):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(board.parent / "ref", copy)
    first = sorted((copy / "units").iterdir())[0]
    first.unlink()  # as if that unit had not finished yet
    before = sorted(p.relative_to(copy) for p in copy.rglob("*"))
    assert main(["plot", str(copy), "--partial"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("1 of 2 units finished (") and "## Condition `paper`" in out
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before
    assert main(["plot", str(tmp_path), "--partial"]) == 2


def test_a_map_cell_is_the_mean_rate_and_the_median_samples_of_a_points_rows():
    """The sensitivity maps' cell: a synthetic point pools its ℓ rows (its report's
    SweepFace names their samples), a pendulum point has one row per method."""
    from hybridpg_mj.report.sweep import cell_metrics

    syn = {"methods": {
        "hybrid": [{"stabilised_rate": 1.0, "samples_median": 300.0},
                   {"stabilised_rate": 0.5, "samples_median": 100.0},
                   {"stabilised_rate": 0.0, "samples_median": None}],
        "model_free": [{"stabilised_rate": 0.25, "samples_median": None}]}}
    assert cell_metrics("synthetic", syn) == {"hybrid": (0.5, 300.0),
                                              "model_free": (0.25, float("inf"))}
    pend = {"methods": {"hybrid": {"stabilised_rate": 0.75, "samples_to_98pct_median": 9.0},
                        "model_free": {"stabilised_rate": 0.0,
                                       "samples_to_98pct_median": None}}}
    assert cell_metrics("pendulum", pend) == {"hybrid": (0.75, 9.0),
                                              "model_free": (0.0, float("inf"))}
