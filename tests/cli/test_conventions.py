"""What users expect of a command-line tool (issue 9, item 7): ``--version``, ``python -m``,
a progress bar only on a terminal, a licence that matches the metadata."""

import fcntl
import io
import os
import struct
import subprocess
import sys
import termios
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np

import hybridpg_mj
from hybridpg_mj.jobs.progress import Progress

ROOT = Path(__file__).resolve().parents[2]


def test_version_is_the_package_version():
    proc = subprocess.run([sys.executable, "-m", "hybridpg_mj", "--version"],
                          capture_output=True, text=True, timeout=60)
    assert (proc.returncode, proc.stdout, proc.stderr) == (
        0, f"hybridpg {hybridpg_mj.__version__}\n", "")
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["version"] == hybridpg_mj.__version__


def test_python_dash_m_is_the_command_line():
    proc = subprocess.run([sys.executable, "-m", "hybridpg_mj", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == ""
    assert proc.stdout.startswith("usage: hybridpg ")
    for command in ("linearize", "cost", "bench", "pendulum", "synthetic", "landscape"):
        assert command in proc.stdout


def test_licence_file_matches_the_metadata():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"] == "Apache-2.0" and meta["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert "END OF TERMS AND CONDITIONS" in text


def iterate(m):
    return SimpleNamespace(m=m, active=np.array([True, False]))


def read_until_closed(fd: int) -> str:
    """Everything written to a pty whose other side is closed (Linux: EIO at the end)."""
    chunks = []
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError:  # EIO: the writer is gone and the buffer is drained
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks).decode()


def test_progress_off_a_terminal_is_plain_lines_every_tenth_or_30_s():
    clock = iter(float(t) for t in [0, *range(1, 100)])  # setup ends at t = 0, 1 s per step
    out = io.StringIO()  # not a terminal
    bar = Progress(20, quiet=False, desc="pendulum default", stream=out,
                   clock=lambda: next(clock))
    for m in range(21):
        bar(iterate(m))
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 10  # every 10 % of 20 iterations
    assert lines[0] == ("pendulum default: 2/20 iterations (10 %), elapsed 0:02, ETA 0:18, "
                        "runs searching 1/2")
    assert lines[-1].startswith("pendulum default: 20/20 iterations (100 %), elapsed 0:20, "
                                "ETA 0:00")
    slow = iter([0.0, 45.0, 46.0])  # 45 s for the first of 100 iterations: a line at once
    out = io.StringIO()
    bar = Progress(100, quiet=False, desc="x", stream=out, clock=lambda: next(slow))
    bar(iterate(0))
    bar(iterate(1))
    assert out.getvalue().startswith("x: 1/100 iterations (1 %), elapsed 0:45, ETA 1:14:15")


def test_progress_is_silent_when_quiet(capsys):
    out = io.StringIO()
    bar = Progress(3, quiet=True, desc="x", stream=out)
    for m in range(4):
        bar(iterate(m))
    bar.close()
    assert out.getvalue() == "" and capsys.readouterr() == ("", "")


def test_progress_on_a_terminal_is_a_labelled_bar():
    primary, secondary = os.openpty()
    fcntl.ioctl(secondary, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    with os.fdopen(secondary, "w") as tty:
        bar = Progress(3, quiet=False, desc="pendulum", stream=tty)
        assert bar.bar is None  # nothing drawn before the work starts
        for m in range(4):
            bar(iterate(m))
        bar.close()
    drawn = read_until_closed(primary)  # the writer is closed: read to the end
    os.close(primary)
    assert "pendulum" in drawn and "3/3" in drawn and "runs searching 1/2" in drawn


def test_progress_of_an_experiment_without_iterations_counts_its_stages():
    """``landscape`` reports stages (no search): the same lines, with the next stage."""
    from hybridpg_mj.experiments.protocol import Stage

    clock = iter([0.0, 13.0, 14.0])
    out = io.StringIO()
    bar = Progress(2, quiet=False, desc="landscape default", stream=out,
                   clock=lambda: next(clock))
    for stage in (Stage(0, "landscape"), Stage(1, "step sweep"), Stage(2, "done")):
        bar(stage)
    assert out.getvalue().splitlines() == [
        "landscape default: 1/2 iterations (50 %), elapsed 0:13, ETA 0:13, next: step sweep",
        "landscape default: 2/2 iterations (100 %), elapsed 0:14, ETA 0:00, next: done"]
