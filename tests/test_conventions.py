"""What users expect of a command-line tool (issue 9, item 7): ``--version``, ``python -m``,
a progress bar only on a terminal, a licence that matches the metadata."""

import fcntl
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
from hybridpg_mj.experiments.progress import Progress

ROOT = Path(__file__).resolve().parents[1]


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


def test_progress_is_silent_unless_stderr_is_a_terminal(capsys, monkeypatch):
    bar = Progress(3, quiet=False, desc="x")  # pytest's stderr is not a terminal
    for m in range(4):
        bar(iterate(m))
    bar.close()
    assert capsys.readouterr() == ("", "")
    primary, secondary = os.openpty()
    fcntl.ioctl(secondary, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    with os.fdopen(secondary, "w") as tty:
        monkeypatch.setattr(sys, "stderr", tty)
        quiet = Progress(3, quiet=True, desc="x")
        assert quiet.bar is None
        bar = Progress(3, quiet=False, desc="pendulum")
        for m in range(4):
            bar(iterate(m))
        bar.close()
        tty.flush()
        drawn = os.read(primary, 65536).decode()
    os.close(primary)
    assert "pendulum" in drawn and "3/3" in drawn and "active=1/2" in drawn
