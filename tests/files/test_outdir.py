"""``--out`` cannot eat data: a lock per directory, a marker for ``--force``, an atomic swap,
and cleanup after Ctrl-C, SIGTERM and SIGKILL (issue 9, item 5).

The subprocess runs are tiny; the ones that must be caught while writing use
``landscape --quick``, whose results directory is open during its computation.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hybridpg_mj.cli import main
from hybridpg_mj.files import outdir as results
from hybridpg_mj.files.outdir import (
    MARKER,
    ResultsDir,
    check_out_dir,
    is_results_dir,
    release_out_locks,
)

HYBRIDPG = [sys.executable, "-m", "hybridpg_mj"]
PENDULUM = [*HYBRIDPG, "pendulum", "--runs", "2", "--iterations", "50", "--quiet"]
LANDSCAPE = [*HYBRIDPG, "landscape", "--example", "1", "--quick", "--quiet"]


@pytest.fixture(autouse=True)
def _no_locks_left():
    yield
    release_out_locks()


def old_result(out: Path) -> str:
    """A finished results directory (written by this tool, so it has the marker)."""
    text = '{"old": true}\n'
    with ResultsDir(out) as d:
        d.file("summary.json").write_text(text)
    return text


def wait_for(pattern: str, where: Path, proc: subprocess.Popen, timeout: float = 60) -> None:
    """Poll until a directory entry matching ``pattern`` appears (the run is writing)."""
    end = time.monotonic() + timeout
    while not list(where.glob(pattern)):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"no {pattern} in {where}"
        time.sleep(0.005)


def test_second_run_into_a_locked_out_is_refused_at_start(tmp_path):
    out = tmp_path / "res"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\n"
         "from hybridpg_mj.files.outdir import check_out_dir\n"
         f"check_out_dir({str(out)!r}, False)\nprint('locked', flush=True)\ntime.sleep(60)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        start = time.monotonic()
        proc = subprocess.run([*PENDULUM, "--iterations", "1000", "--out", str(out)],
                              capture_output=True, text=True, timeout=60)
        elapsed = time.monotonic() - start
    finally:
        holder.kill()
        holder.wait()
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "another hybridpg run" in lines[0] and f"pid {holder.pid}" in lines[0]
    assert elapsed < 30  # refused at start: 1000 iterations would take minutes
    assert not out.exists()
    # the holder was killed: its lock file is left, but it no longer stops anyone
    assert (tmp_path / ".res.lock").exists()
    check_out_dir(out, False)
    release_out_locks()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [["pendulum", "--runs", "1", "--iterations", "1"],
                                     ["landscape", "--example", "1", "--quick"]])
def test_force_never_replaces_a_foreign_directory(capsys, tmp_path, monkeypatch, command):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    for out in (str(mine), "."):
        monkeypatch.chdir(mine)
        code = main([*command, "--out", out, "--force", "--quiet"])
        _, err = capsys.readouterr()
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "not written by hybridpg" in err
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_marked_results_need_force(capsys, tmp_path):
    out = tmp_path / "res"
    old_result(out)
    code = main(["landscape", "--example", "1", "--quick", "--out", str(out), "--quiet"])
    _, err = capsys.readouterr()
    assert code == 2 and "pass --force" in err and len(err.strip().splitlines()) == 1
    assert (out / "summary.json").read_text() == '{"old": true}\n'


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2", "two-renames"])
def test_force_replaces_a_marked_directory_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(results, "_exchange", lambda a, b: False)
    out = tmp_path / "res"
    old_result(out)
    assert is_results_dir(out)
    with ResultsDir(out, force=True) as d:
        d.json("new.json", {"new": True})
        assert out.joinpath("summary.json").exists()  # the old one stays until the end
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "new.json"]
    assert json.loads((out / MARKER).read_text())["tool"] == "hybridpg_mj"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_an_exception_while_writing_leaves_nothing(tmp_path):
    out = tmp_path / "a" / "b" / "res"
    with pytest.raises(KeyboardInterrupt), ResultsDir(out) as d:
        d.json("summary.json", {})
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []  # nor the parents it made, nor the lock file


def test_sigkill_while_writing_keeps_the_old_result_and_the_next_run_cleans_up(
        capsys, tmp_path):
    """A run killed (SIGKILL) while it writes into ``--force``'s partial directory: the run
    says when it is in there with a file written, so the kill is never too late."""
    out = tmp_path / "res"
    text = old_result(out)
    proc = subprocess.Popen(
        [sys.executable, "-c", "import time\n"
         "from hybridpg_mj.files.outdir import ResultsDir\n"
         f"with ResultsDir({str(out)!r}, True) as d:\n"
         "    d.json('summary.json', {'new': 'half'})\n"
         "    print('writing', flush=True)\n"
         "    time.sleep(600)"], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "writing\n"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert (out / "summary.json").read_text() == text
    stray = [p.name for p in tmp_path.glob(".res.partial-*")]
    assert len(stray) == 1 and str(proc.pid) in stray[0]
    # the next run into the same directory removes it, in one line, and writes
    with ResultsDir(out, force=True) as d:
        d.json("summary.json", {"new": True})
    _, err = capsys.readouterr()
    assert err.count("\n") == 1 and stray[0] in err and "removed" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
    assert json.loads((out / "summary.json").read_text()) == {"new": True}


def test_a_trash_directory_is_put_back_when_out_is_missing(capsys, tmp_path):
    """A run killed between the two renames of a swap without RENAME_EXCHANGE."""
    dead = subprocess.Popen(["true"])
    dead.wait()
    out = tmp_path / "res"
    old_result(out)
    token = json.loads((out / ".hybridpg-results").read_text())["token"]
    out.rename(tmp_path / f".res.trash-{dead.pid}-{token}")
    check_out_dir(out, True)
    _, err = capsys.readouterr()
    assert "restored" in err and err.count("\n") == 1
    assert (out / "summary.json").exists() and is_results_dir(out)


def importing_numpy(proc: subprocess.Popen) -> bool:
    """Whether the interpreter has started and is loading numpy (Linux ``/proc``)."""
    try:
        return "numpy" in Path(f"/proc/{proc.pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.parametrize(("sig", "when", "status", "line"), [
    (signal.SIGINT, "imports", 130, "hybridpg: interrupted"),
    (signal.SIGINT, "computing", 130, "hybridpg: interrupted"),
    (signal.SIGTERM, "imports", 143, "hybridpg: terminated"),
    (signal.SIGTERM, "computing", 143, "hybridpg: terminated"),
])
def test_a_signal_gives_one_line_and_writes_nothing(tmp_path, sig, when, status, line):
    """While it imports, or once it computes (its partial directory is there; K* computed
    afresh, so the run is seconds from its end whatever the machine's speed)."""
    proc = subprocess.Popen([*PENDULUM, "--no-cache", "--out", str(tmp_path / "res")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if when == "imports" and Path("/proc/self/maps").exists():
        end = time.monotonic() + 30
        while not importing_numpy(proc) and time.monotonic() < end and proc.poll() is None:
            time.sleep(0.001)
    else:
        wait_for(".res.partial-*", tmp_path, proc)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert (proc.returncode, out, err) == (status, "", line + "\n")
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_while_writing_keeps_the_old_result_and_leaves_nothing_else(tmp_path):
    out = tmp_path / "res"
    text = old_result(out)
    proc = subprocess.Popen([*LANDSCAPE, "--out", str(out), "--force"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(".res.partial-*", tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    stdout, err = proc.communicate(timeout=60)
    assert (proc.returncode, stdout, err) == (130, "", "hybridpg: interrupted\n")
    assert (out / "summary.json").read_text() == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_signals_are_held_back_during_the_swap(tmp_path, monkeypatch):
    """Ctrl-C that arrives while the directories are being renamed is delivered after."""
    out = tmp_path / "res"
    old_result(out)
    real = results._exchange

    def interrupted_exchange(a, b):
        os.kill(os.getpid(), signal.SIGINT)
        return real(a, b)

    monkeypatch.setattr(results, "_exchange", interrupted_exchange)
    with pytest.raises(KeyboardInterrupt), ResultsDir(out, force=True) as d:
        d.json("new.json", {})
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "new.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
