"""Nothing is written through a link the tool did not create, nothing the tool did not
write is removed, and nothing escapes the directory the user named."""

import json
import os
import subprocess
import sys

import pytest

from hybridpg_mj.errors import InputError
from hybridpg_mj.files.outdir import MARKER, ResultsDir, check_out_dir, release_out_lock

LANDSCAPE = [sys.executable, "-m", "hybridpg_mj", "landscape", "--example", "1", "--quick",
             "--quiet"]
TINY = ["pendulum", "--plant", "cartpole-analytic", "--runs", "1", "--iterations", "1",
        "--set", "init_batch=256", "--set", "verdict.horizon_s=20", "--set",
        "verdict.max_horizon_s=20", "--quiet"]
"""A run of a few seconds with figures (the analytic plant, a short horizon)."""


def test_a_planted_lock_link_is_refused_and_its_target_untouched(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    (tmp_path / ".out.lock").symlink_to(victim)
    p = subprocess.run([*LANDSCAPE, "--out", str(tmp_path / "out")], capture_output=True,
                       text=True)
    assert p.returncode == 2 and "symbolic link" in p.stderr and p.stderr.count("\n") == 1
    assert victim.read_text() == "keep me\n"
    assert not (tmp_path / "out").exists()


def test_plot_replaces_a_planted_figure_link_instead_of_writing_through_it(tmp_path):
    out = tmp_path / "out"
    subprocess.run([sys.executable, "-m", "hybridpg_mj", *TINY, "--out", str(out)], check=True)
    victim = tmp_path / "victim.png"
    victim.write_text("keep me\n")
    figure = out / "fig4a_learning_curves.png"
    figure.unlink()
    figure.symlink_to(victim)
    p = subprocess.run([sys.executable, "-m", "hybridpg_mj", "plot", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert victim.read_text() == "keep me\n"
    assert not figure.is_symlink() and figure.read_bytes()[:4] == b"\x89PNG"
    assert [q.name for q in out.iterdir() if q.name.startswith(".") and q.name != MARKER] == []


def test_plot_refuses_a_directory_it_did_not_write(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"experiment": "landscape"}))
    p = subprocess.run([sys.executable, "-m", "hybridpg_mj", "plot", str(tmp_path)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "not a results directory" in p.stderr


def test_a_users_directory_named_like_a_leftover_is_kept(tmp_path, capsys):
    dead = subprocess.Popen(["true"])
    dead.wait()
    mine = tmp_path / f".out.partial-{dead.pid}-0123abcd"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine\n")
    empty = tmp_path / f".out.partial-{dead.pid}-89abcdef"
    empty.mkdir()
    check_out_dir(tmp_path / "out", False)
    release_out_lock((tmp_path / "out").resolve())
    err = capsys.readouterr().err
    assert (mine / "notes.txt").read_text() == "mine\n" and "kept" in err
    assert not empty.exists()  # an empty one loses nothing


def test_force_refuses_a_results_directory_holding_a_users_file(tmp_path):
    out = tmp_path / "out"
    with ResultsDir(out) as d:
        d.json("summary.json", {"a": 1})
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(InputError, match="notes.txt"):
        check_out_dir(out, True)
    assert (out / "notes.txt").read_text() == "mine\n"
    os.unlink(out / "notes.txt")
    with ResultsDir(out, force=True) as d:
        d.json("summary.json", {"a": 2})
    assert json.loads((out / "summary.json").read_text()) == {"a": 2}


def test_a_preset_that_is_a_path_is_refused_before_anything_is_written(tmp_path):
    cwd = tmp_path / "a" / "b" / "cwd"
    cwd.mkdir(parents=True)
    p = subprocess.run([sys.executable, "-m", "hybridpg_mj", "pendulum", "--set",
                        "preset=../../../ESCAPED", "--runs", "1", "--iterations", "1"],
                       cwd=cwd, capture_output=True, text=True)
    assert p.returncode == 2 and "preset" in p.stderr
    assert sorted(q.name for q in tmp_path.rglob("*")) == ["a", "b", "cwd"]


def test_a_taken_serve_port_is_one_line_before_anything_starts():
    import socket

    from hybridpg_mj.record.sinks import check_free

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(InputError, match=f"port {port}"):
            check_free(port, "gRPC server")


# ----------------------------------------------------------------------- locks and markers


def test_a_hard_link_as_any_lock_is_refused_and_its_target_untouched(tmp_path):
    from hybridpg_mj.files.outdir import OutLock

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    for name in ("out", "res", "sw"):  # a run's, plot's and a sweep's lock are one class
        os.link(victim, tmp_path / f".{name}.lock")
        with pytest.raises(InputError, match="2 links|3 links|4 links"):
            OutLock(tmp_path / name).acquire()
    assert victim.read_text() == "keep me\n"


def test_a_lock_name_holding_other_data_is_never_truncated(tmp_path):
    (tmp_path / ".out.lock").write_text("my notes\n")
    with pytest.raises(InputError, match="not a lock of hybridpg"):
        check_out_dir(tmp_path / "out", False)
    assert (tmp_path / ".out.lock").read_text() == "my notes\n"


def test_force_treats_a_marker_without_a_file_list_as_vouching_for_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text(json.dumps({"tool": "hybridpg_mj", "version": "0.0"}) + "\n")
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(InputError, match="notes.txt.*lists no files"):
        check_out_dir(out, True)
    assert (out / "notes.txt").read_text() == "mine\n"


def test_a_dead_writers_temporary_file_is_removed_and_a_users_kept(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    out = tmp_path / "out"
    with ResultsDir(out) as d:
        d.json("summary.json", {"a": 1})
    ours = out / f".fig.png.tmp-{dead.pid}-0123abcd"  # left by a plot killed mid-write
    ours.write_bytes(b"half a figure")
    with ResultsDir(out, force=True) as d:  # not refused as a file hybridpg did not write
        d.json("summary.json", {"a": 2})
    assert not ours.exists()
    (out / ".keep.tmp-1").write_text("mine\n")  # a user's, not of the tool's pattern
    with pytest.raises(InputError, match="keep.tmp-1"):
        check_out_dir(out, True)
    assert (out / ".keep.tmp-1").read_text() == "mine\n"


def test_no_link_below_a_results_directory_is_followed(tmp_path):
    from hybridpg_mj.files import fs

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    out = tmp_path / "out"
    with ResultsDir(out) as d:
        d.json("summary.json", {})
    (out / "figures").symlink_to(elsewhere)
    with pytest.raises(InputError, match="symbolic link"):
        fs.write_bytes(out / "figures" / "x.png", b"x")
    with pytest.raises(InputError, match="symbolic link"):
        fs.make_dir(out / "figures")
    assert list(elsewhere.iterdir()) == []
    fs.write_bytes(out / "new.txt", b"ok")  # outside the link all is as usual
    assert (out / "new.txt").read_bytes() == b"ok"


def test_a_signal_after_the_swap_reports_the_results_written(tmp_path, monkeypatch, capsys):
    """Ctrl-C held back during the swap and delivered after it: the new results are in
    place, so the exit status is 0 and the line says so (not "interrupted", 130)."""
    import signal as sig

    from hybridpg_mj.cli import main
    from hybridpg_mj.files import outdir

    out = tmp_path / "out"
    swap = outdir._exchange

    def exchange_then_ctrl_c(a, b):
        done = swap(a, b)
        sig.raise_signal(sig.SIGINT)  # arrives inside the deferred block of the swap
        return done

    monkeypatch.setattr(outdir, "_exchange", exchange_then_ctrl_c)
    argv = [*TINY, "--out", str(out)]
    assert main(argv) == 0  # first run: nothing to swap with
    assert main([*argv, "--force"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted after the results were written" in err
    assert (out / "summary.json").is_file() and not list(tmp_path.glob(".out.*"))
