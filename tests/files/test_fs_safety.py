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


def test_links_planted_inside_a_partial_directory_are_never_written_through(tmp_path):
    """While a run writes its hidden partial directory, a link at a file's name is replaced
    and a link at a subdirectory's name is refused: nothing outside is written."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    victim = tmp_path / "victim.json"
    victim.write_text("keep me\n")
    with pytest.raises(InputError, match="symbolic link"):
        with ResultsDir(tmp_path / "out") as d:
            (d.path / "summary.json").symlink_to(victim)
            d.json("summary.json", {"a": 1})
            d.parquet("runs.parquet", [{"a": 1}])
            assert not (d.path / "summary.json").is_symlink()
            (d.path / "theory").symlink_to(elsewhere)
            d.sub("theory")
    assert victim.read_text() == "keep me\n" and list(elsewhere.iterdir()) == []
    assert not (tmp_path / "out").exists()


def test_a_directory_swapped_for_a_link_mid_write_sends_nothing_to_the_link(tmp_path):
    from hybridpg_mj.files import fs

    out, moved, victim = tmp_path / "out", tmp_path / "moved", tmp_path / "victim"
    victim.mkdir()
    with ResultsDir(out) as d:
        d.json("a.json", {"a": 1})
        d.path.rename(moved)  # swapped under the run for a link to another directory
        d.path.symlink_to(victim)
        fs.write_bytes(d.file("b.json"), b"{}\n")  # through the held descriptor
        assert (moved / "b.json").read_bytes() == b"{}\n" and list(victim.iterdir()) == []
        d.path.unlink()
        moved.rename(d.path)
    assert (out / "b.json").is_file() and list(victim.iterdir()) == []


def test_results_swapped_out_by_a_run_killed_before_its_rename_are_removed_later(tmp_path,
                                                                                 capsys):
    """SIGKILL right after the exchange leaves the old results under the new run's token;
    their marker lists every file, so the next run removes them (a user's files, never)."""
    dead = subprocess.Popen(["true"])
    dead.wait()
    out = tmp_path / "out"
    with ResultsDir(out) as d:
        d.json("summary.json", {"old": 1})
    leftover = tmp_path / f".out.partial-{dead.pid}-0123abcd"  # another token than its own
    shutil_copy = __import__("shutil").copytree
    shutil_copy(out, leftover)
    kept = tmp_path / f".out.partial-{dead.pid}-89abcdef"
    shutil_copy(out, kept)
    (kept / "notes.txt").write_text("mine\n")
    check_out_dir(out, True)
    release_out_lock(out.resolve())
    err = capsys.readouterr().err
    assert not leftover.exists() and (kept / "notes.txt").read_text() == "mine\n"
    assert "kept" in err


def test_a_users_file_created_during_the_swap_is_kept(tmp_path, monkeypatch, capsys):
    from hybridpg_mj.files import outdir

    out = tmp_path / "out"
    with ResultsDir(out) as d:
        d.json("summary.json", {"old": 1})
    swap = outdir._exchange

    def late_user(a, b):  # a user's file arrives after the foreign-file check
        (b / "notes.txt").write_text("mine\n")
        return swap(a, b)

    monkeypatch.setattr(outdir, "_exchange", late_user)
    with ResultsDir(out, force=True) as d:
        d.json("summary.json", {"new": 1})
    kept = [p for p in tmp_path.iterdir() if p.name.startswith(".out.trash-")]
    assert len(kept) == 1 and (kept[0] / "notes.txt").read_text() == "mine\n"
    assert json.loads((out / "summary.json").read_text()) == {"new": 1}
    assert "kept the replaced results" in capsys.readouterr().err


def test_plot_refuses_a_planted_fifo_or_device_in_one_line(tmp_path, capsys):
    from hybridpg_mj.cli import main

    out = tmp_path / "out"
    assert main([*TINY, "--out", str(out)]) == 0
    capsys.readouterr()
    (out / "summary.json").unlink()
    os.mkfifo(out / "summary.json")  # a read would block forever
    assert main(["plot", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "summary.json" in err
    (out / "summary.json").unlink()
    (out / "summary.json").symlink_to("/dev/zero")
    assert main(["plot", str(out)]) == 2
    assert "summary.json" in capsys.readouterr().err
