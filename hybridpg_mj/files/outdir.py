"""Results directories that cannot eat data: locked, marked, written aside, swapped in whole.

A run that writes ``OUT`` (``PARENT/NAME``):

1. takes a lock on it at start, before computing (:func:`check_out_dir`): ``flock`` on
   ``PARENT/.NAME.lock``, which holds the owner's PID; a second run into the same directory is
   refused with one line;
2. removes what a killed run left beside it (``.NAME.partial-PID-*`` and ``.NAME.trash-PID-*``
   whose process is dead; a trash directory is put back if ``OUT`` is missing) and says so on
   stderr in one line;
3. writes into ``PARENT/.NAME.partial-PID-XXXXXXXX`` (:class:`ResultsDir`), which first gets
   the marker file ``.hybridpg-results`` (JSON: tool and version);
4. when every file is written, puts it in place in one step: a rename, or for a non-empty
   ``OUT`` an exchange of the two directories (Linux ``renameat2(RENAME_EXCHANGE)``; two
   renames elsewhere); the replaced directory becomes ``.NAME.trash-PID-XXXXXXXX`` and is
   removed.

``force`` replaces only a directory holding the marker (one this tool wrote) or an empty one;
anything else is refused.  An error, Ctrl-C or SIGTERM removes the partial directory, the lock
file and the parent directories the run created; the renames and removals run with SIGINT and
SIGTERM held back (:func:`~hybridpg_mj.interrupts.deferred`), so nothing is half-written or
half-removed.  POSIX only (``fcntl``).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import errno
import fcntl
import json
import os
import re
import secrets
import shutil
import stat
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hybridpg_mj import __version__
from hybridpg_mj.errors import InputError
from hybridpg_mj.files import fs
from hybridpg_mj.interrupts import deferred
from hybridpg_mj.jsonio import dumps

MARKER = fs.MARKER
TOOL = "hybridpg_mj"


def check_out_dir(out: Path, force: bool) -> Path:
    """Check ``out`` and lock it for this process; returns it resolved.

    Refused (``InputError``, one line): the root, a file in its place or on its path, a path
    whose nearest existing ancestor is not writable, a directory that another run holds, a
    non-empty directory without the marker (even with ``force``), and one with the marker
    unless ``force``.  The lock is kept until the :class:`ResultsDir` of the same ``out``
    ends, or until :func:`release_out_locks` (the CLI calls it on the way out), or the process
    ends; calling this again for a locked ``out`` reuses the lock.
    """
    out = _resolve(out)
    lock = _HELD.setdefault(out, OutLock(out))  # registered first: an interrupt releases it
    try:
        if lock.fd is None:
            lock.acquire()
        check_target(out, force)
        _remove_stale(out)
    except BaseException:
        release_out_lock(out)
        raise
    return out


def _resolve(out: Path) -> Path:
    out = Path(out).expanduser().resolve()
    if out.parent == out:
        raise InputError(f"--out {out} is the root of the file system")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    ancestor = out.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"--out {out}: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: {ancestor} is not writable")
    return out


def read_marker(path: Path) -> dict | None:
    """The marker of a directory this tool wrote (tool, version, token, files), or None; a
    marker that is a link is not one."""
    data = fs.read_own_json(Path(path) / MARKER, limit=16 * 2**20)
    return data if isinstance(data, dict) and data.get("tool") == TOOL else None


def is_results_dir(path: Path) -> bool:
    """Whether ``path`` holds the marker of a directory this tool wrote."""
    return read_marker(path) is not None


def foreign_files(path: Path) -> list[str]:
    """Entries of a results directory that the tool did not write: every entry its marker
    does not list (a marker without a list of files, hand-written or from an earlier
    version, vouches for nothing).  The tool's own temporary files (:func:`~hybridpg_mj.
    files.fs.is_own_temp`) are not foreign: :func:`check_target` removes the dead ones."""
    marker = read_marker(path) or {}
    written = marker.get("files")
    known = {MARKER, *(w for w in written if isinstance(w, str))} \
        if isinstance(written, list) else {MARKER}
    return sorted(rel for rel in _tree(path)
                  if rel not in known and not fs.is_own_temp(os.path.basename(rel)))


def _tree(path: Path) -> list[str]:
    """Every file, link and directory under ``path``, relative, without following links."""
    out = []
    for root, dirs, files in os.walk(path, followlinks=False):
        for name in dirs + files:
            out.append(os.path.relpath(os.path.join(root, name), path))
    return out


def check_target(out: Path, force: bool) -> None:
    """Refuse a non-empty ``out`` that has no marker, or that has one when not ``force``."""
    if not out.is_dir():
        return
    if not any(out.iterdir()):
        return
    if not is_results_dir(out):
        raise InputError(f"--out {out} is not empty and was not written by hybridpg (no "
                         f"{MARKER} in it): refusing to replace it, even with --force; "
                         f"choose another --out")
    if not force:
        raise InputError(f"--out {out} holds earlier results; pass --force to replace them")
    refuse_foreign(out)


def refuse_foreign(out: Path) -> None:
    """Remove the tool's dead temporary files under ``out``, then refuse (one line) if
    anything is left that the tool did not write (:func:`foreign_files`)."""
    for root, dirs, _ in os.walk(out, followlinks=False):
        fs.remove_dead_temps(Path(root))
        dirs[:] = [d for d in dirs if not os.path.islink(os.path.join(root, d))]
    foreign = foreign_files(out)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3
                                          else "")
        listed = isinstance((read_marker(out) or {}).get("files"), list)
        why = "" if listed else (f" (its {MARKER} lists no files: it was written by hand or "
                                 f"by an earlier version)")
        raise InputError(f"--out {out} holds files hybridpg did not write ({shown}){why}: move "
                         f"them or choose another --out")


# ----------------------------------------------------------------------------- the lock


class OutLock:
    """An exclusive ``flock`` on ``PARENT/.NAME.lock`` for the output directory ``out``.

    The parents of ``out`` are created if missing (and removed again, if still empty, on
    release).  The lock file is unlinked before the lock is dropped; a run that opened the old
    file meanwhile sees that the path no longer names it and tries again, so two runs never
    both hold a lock on ``out``.
    """

    def __init__(self, out: Path):
        self.out = out
        self.path = out.parent / f".{out.name}.lock"
        self.fd: int | None = None
        self._made: list[Path] = []

    def acquire(self) -> None:
        missing = [a for a in reversed(self.out.parents) if not a.exists()]
        for _ in range(100):
            with deferred():
                self.out.parent.mkdir(parents=True, exist_ok=True)
                self._made = missing
                try:
                    fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW
                                 | os.O_NONBLOCK, 0o644)
                except FileNotFoundError:  # a parent was removed by a run that just ended
                    continue
                except OSError as err:  # ELOOP: a symbolic link planted where the lock goes
                    self._remove_made()
                    raise InputError(f"--out {self.out}: the lock {self.path} is a symbolic "
                                     f"link or not a file ({err.strerror}); remove it") from None
                st = os.fstat(fd)
                if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1:
                    os.close(fd)
                    self._remove_made()
                    what = ("not a regular file" if not stat.S_ISREG(st.st_mode) else
                            f"a file with {st.st_nlink} links (a hard link to another file)")
                    raise InputError(f"--out {self.out}: the lock {self.path} is {what}; "
                                     f"remove it")
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                    os.close(fd)
                    self._remove_made()
                    raise InputError(f"--out {self.out} is being written by another hybridpg "
                                     f"run (pid {holder}); wait for it or choose another --out"
                                     ) from None
                try:
                    same = os.path.samestat(os.stat(self.path), os.fstat(fd))
                except FileNotFoundError:
                    same = False
                if not same:  # its previous holder unlinked it before we locked it
                    os.close(fd)
                    continue
                held = os.pread(fd, 64, 0)
                if held and not re.fullmatch(rb"\d+\n?", held):  # never truncate a user's file
                    os.close(fd)
                    self._remove_made()
                    raise InputError(f"--out {self.out}: {self.path} is not a lock of hybridpg "
                                     f"(it holds other data); move it")
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                self.fd = fd
                return
        raise InputError(f"--out {self.out}: could not take the lock {self.path}")

    def release(self) -> None:
        with deferred():
            if self.fd is not None:
                try:
                    os.unlink(self.path)
                except FileNotFoundError:
                    pass
                os.close(self.fd)
                self.fd = None
            self._remove_made()

    def _remove_made(self) -> None:
        """Remove the parents that :meth:`acquire` created, if nothing else is in them."""
        for made in reversed(self._made):
            try:
                made.rmdir()
            except OSError:
                break
        self._made = []


_HELD: dict[Path, OutLock] = {}

COMMITTED: list[Path] = []
"""Results directories this process has put in place (a signal that arrives after the swap
is reported as "interrupted after the results were written", exit status 0)."""


def release_out_lock(out: Path) -> None:
    """Drop this process's lock on ``out`` (resolved), if it holds one."""
    lock = _HELD.pop(out, None)
    if lock is not None:
        lock.release()


def release_out_locks() -> None:
    """Drop every lock this process holds (a run that failed between check and write)."""
    for out in list(_HELD):
        release_out_lock(out)


atexit.register(release_out_locks)


@contextlib.contextmanager
def updating(path: Path) -> Iterator[Path]:
    """Rewrite files inside a finished results directory (``hybridpg plot``): refused unless
    this tool wrote it, under the same lock as a run into it, with the directory held open
    (:func:`~hybridpg_mj.files.fs.held`); each file is written aside and renamed in."""
    path = Path(path).expanduser().resolve()
    if not path.is_dir() or not is_results_dir(path):
        raise InputError(f"{path} is not a results directory written by hybridpg (no "
                         f"{MARKER} in it)")
    lock = OutLock(path)
    lock.acquire()
    try:
        if not is_results_dir(path):  # replaced while we waited for the lock
            raise InputError(f"{path} is not a results directory written by hybridpg")
        fs.remove_dead_temps(path)
        with fs.held(path):  # every write goes through this descriptor
            yield path
    finally:
        lock.release()


def add_to_marker(path: Path, names: list[str]) -> None:
    """List ``names`` (relative) in the marker of the results directory ``path``, before
    they are written, so that a later ``--force`` knows them as the tool's own."""
    marker = read_marker(path)
    if marker is None:
        raise InputError(f"{path} is not a results directory written by hybridpg")
    files = marker.get("files") if isinstance(marker.get("files"), list) else []
    new = [n for n in names if n not in files]
    if new:
        fs.write_bytes(Path(path) / MARKER, json.dumps({**marker, "files": sorted(
            {*files, *new})}) + "\n")


# ----------------------------------------------------------------------------- leftovers


def _leftover_pattern(name: str) -> re.Pattern:
    """``.NAME.partial-PID-TOKEN`` and ``.NAME.trash-PID-TOKEN``."""
    return re.compile(rf"\.{re.escape(name)}\.(partial|trash)-(\d+)-([0-9a-f]{{8}})")


def _proven(entry: Path, token: str) -> bool:
    """Whether ``entry`` is a directory this tool made: its own marker names its token, or
    (results swapped out by a run killed before it renamed them, under the new run's
    token) its marker lists every file in it."""
    marker = read_marker(entry)
    if marker is None:
        return False
    return marker.get("token") == token or (isinstance(marker.get("files"), list)
                                            and not foreign_files(entry))


def _remove_stale(out: Path) -> None:
    """Remove the partial and trash directories of dead runs beside ``out`` (the caller holds
    the lock, so no live run of this version is writing them); one line on stderr if any."""
    if not out.parent.is_dir():
        return
    pattern = _leftover_pattern(out.name)
    removed, kept, restored = [], [], []
    for entry in sorted(out.parent.iterdir()):
        match = pattern.fullmatch(entry.name)
        if match is None or entry.is_symlink() or not entry.is_dir():
            continue
        kind, pid, token = match.group(1), int(match.group(2)), match.group(3)
        if pid == os.getpid():
            continue
        if fs.pid_alive(pid):
            kept.append(f"{entry.name} (pid {pid} is running)")
            continue
        if not _proven(entry, token):
            try:  # an empty one loses nothing (a run killed before its marker was written)
                entry.rmdir()
                removed.append(entry.name)
            except OSError:
                kept.append(f"{entry.name} (no marker of hybridpg with its token)")
            continue
        with deferred():
            if kind == "trash" and not out.exists() and is_results_dir(entry):
                # killed between the two renames of a swap without RENAME_EXCHANGE
                entry.rename(out)
                restored.append(entry.name)
            else:
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry.name)
    if removed or kept or restored:
        parts = [f"restored {name} as {out.name}" for name in restored]
        if removed:
            parts.append(f"removed {', '.join(removed)} (left by an interrupted run)")
        if kept:
            parts.append(f"kept {', '.join(kept)}")
        print(f"hybridpg: beside {out}: {'; '.join(parts)}", file=sys.stderr)


# ----------------------------------------------------------------------------- the writer


class ResultsDir:
    """Context manager: ``with ResultsDir(out, force) as d: d.json("summary.json", obj)``.

    Takes (or reuses) the lock of :func:`check_out_dir`, writes into a partial directory beside
    ``out`` and, when the block ends without an exception, puts it in place; with an exception
    (``KeyboardInterrupt`` and :class:`~hybridpg_mj.interrupts.Terminated` included) removes
    it.  Either way the lock is released.
    """

    def __init__(self, out: Path, force: bool = False):
        self.out = check_out_dir(out, force)
        self.force = force
        self.path: Path | None = None

    def _sibling(self, kind: str) -> Path:
        self.token = secrets.token_hex(4)
        return self.out.parent / f".{self.out.name}.{kind}-{os.getpid()}-{self.token}"

    def _mark(self, files: list[str] | None = None) -> None:
        """The marker: tool, version, the directory's token and, at commit, its files."""
        assert self.path is not None
        data: dict = {"tool": TOOL, "version": __version__, "token": self.token}
        if files is not None:
            data["files"] = files
        fs.write_bytes(self.path / MARKER, json.dumps(data) + "\n")

    def __enter__(self) -> ResultsDir:
        try:
            with deferred():
                self.path = self._sibling("partial")
                self.path.mkdir()
                self._mark()
            self._hold = fs.held(self.path)  # every write goes through this descriptor
            self._hold.__enter__()
        except BaseException:
            self._discard()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        hold, self._hold = getattr(self, "_hold", None), None
        if hold is not None:
            hold.__exit__(None, None, None)
        try:
            if exc_type is None:
                try:
                    self._commit()
                except BaseException:
                    self._discard()
                    raise
            else:
                self._discard()
        finally:
            release_out_lock(self.out)

    def _discard(self) -> None:
        with deferred():
            if self.path is not None:
                shutil.rmtree(self.path, ignore_errors=True)

    def _commit(self) -> None:
        assert self.path is not None
        check_target(self.out, self.force)  # files may have appeared while we computed
        with deferred():
            self._mark(sorted(rel for rel in _tree(self.path) if rel != MARKER))
            if self.out.is_dir() and any(self.out.iterdir()):
                old = read_marker(self.out) or {}
                trash = self._sibling("trash")
                if old.get("token"):  # the old directory keeps its own token in its name
                    trash = trash.with_name(trash.name[: -len(self.token)] + old["token"])
                if _exchange(self.path, self.out):  # self.path now names the old results
                    self.path.rename(trash)
                else:
                    self.out.rename(trash)
                    self.path.rename(self.out)
                foreign = foreign_files(trash)  # a file put there after the check above
                if foreign:
                    print(f"hybridpg: kept the replaced results as {trash.name} beside "
                          f"{self.out.name}: they hold files hybridpg did not write "
                          f"({', '.join(foreign[:3])})", file=sys.stderr)
                else:
                    shutil.rmtree(trash, ignore_errors=True)
            else:  # absent, or an empty directory (which a rename replaces)
                self.path.rename(self.out)
            self.path = None
            COMMITTED.append(self.out)  # a signal held back till now reports it was written

    def file(self, name: str) -> Path:
        """Path of ``name`` inside the (temporary) directory being written."""
        assert self.path is not None
        return self.path / name

    def json(self, name: str, obj: Any) -> None:
        fs.write_json(self.file(name), obj)

    def jsonl(self, name: str, rows: list[Any]) -> None:
        fs.write_bytes(self.file(name), "".join(dumps(row) + "\n" for row in rows))

    def text(self, name: str, text: str) -> None:
        fs.write_bytes(self.file(name), text)

    def parquet(self, name: str, rows: list[dict]) -> None:
        """A table, one row per dict (see :func:`~hybridpg_mj.files.tables.write_parquet`)."""
        from hybridpg_mj.files.tables import write_parquet

        write_parquet(self.file(name), rows)

    def sub(self, name: str) -> SubDir:
        """The subdirectory ``name`` of the directory being written (created now)."""
        fs.make_dir(self.file(name))
        return SubDir(self, name)


class SubDir:
    """A subdirectory of an open :class:`ResultsDir`: the same writers, names inside it."""

    def __init__(self, parent: ResultsDir, name: str):
        self.parent, self.name = parent, name

    @property
    def path(self) -> Path:
        return self.parent.file(self.name)

    def file(self, name: str) -> Path:
        return self.parent.file(f"{self.name}/{name}")

    def json(self, name: str, obj: Any) -> None:
        self.parent.json(f"{self.name}/{name}", obj)

    def jsonl(self, name: str, rows: list[Any]) -> None:
        self.parent.jsonl(f"{self.name}/{name}", rows)

    def parquet(self, name: str, rows: list[dict]) -> None:
        self.parent.parquet(f"{self.name}/{name}", rows)

    def text(self, name: str, text: str) -> None:
        self.parent.text(f"{self.name}/{name}", text)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two existing paths in one step; ``False`` where the system cannot."""
    renameat2 = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if renameat2 is None:
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def load_jsonl(path: Path) -> list[dict]:
    """Read a ``.jsonl`` file back (for tests and the recording)."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line]
