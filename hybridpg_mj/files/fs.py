"""The one file layer every writer uses: no link followed, nothing half-written, nothing
removed that the tool did not make.

A directory the tool writes holds its marker (``.hybridpg-results``); the tool never
creates a link, so a symbolic link found *below* such a directory was planted and is never
followed:

* :func:`open_dir` opens a directory from the nearest marked directory above it one
  component at a time with ``O_NOFOLLOW``; a link on the way is refused with one line
  (the path down to the marked directory is the user's, opened as named);
* :func:`write_aside` writes a file beside its name (``.NAME.tmp-PID-TOKEN``, created with
  ``O_EXCL | O_NOFOLLOW`` inside the opened parent) and renames it over the name, with
  SIGINT and SIGTERM held back: the file is whole or absent, and a link at its name is
  replaced, never written through;
* :func:`make_dir` and :func:`remove_tree` work relative to the opened parent
  (``dir_fd``); ``shutil.rmtree`` with ``dir_fd`` never follows a link;
* the tool's own temporary files are recognised by their name (:func:`is_own_temp`: the
  writer's PID and an 8-hex-digit token), and only those whose writer is dead are removed
  (:func:`remove_dead_temps`): a user's ``.keep.tmp-1`` is never touched;

POSIX only.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

from hybridpg_mj.errors import InputError
from hybridpg_mj.interrupts import deferred

_TEMP = re.compile(r"\.(?P<name>.+)\.tmp-(?P<pid>\d+)-(?P<token>[0-9a-f]{8})")
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)

def temp_name(name: str) -> str:
    """A fresh temporary name for ``name`` in the same directory: ``.NAME.tmp-PID-TOKEN``."""
    return f".{name}.tmp-{os.getpid()}-{secrets.token_hex(4)}"


def is_own_temp(name: str) -> bool:
    """Whether ``name`` is one of this tool's temporary names (:func:`temp_name`)."""
    return _TEMP.fullmatch(name) is not None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (someone else's process counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


MARKER = ".hybridpg-results"
"""The file that marks a directory this tool wrote (:mod:`hybridpg_mj.files.outdir`)."""


def results_root(path: Path) -> Path | None:
    """The nearest directory at or above ``path`` that holds the tool's marker and is not
    itself a link (None: ``path`` is not inside a results directory)."""
    path = Path(os.path.abspath(path))
    for a in (path, *path.parents):
        try:
            if stat.S_ISLNK(os.lstat(a).st_mode):
                continue
            if stat.S_ISREG(os.lstat(a / MARKER).st_mode):
                return a
        except OSError:
            continue
    return None


_HELD: dict[Path, int] = {}
"""Directories the tool holds open while it writes them (:func:`held`), by path: a write
below one walks from its descriptor, so swapping the directory for a link mid-run sends
nothing to the link's target."""


@contextlib.contextmanager
def held(path: Path) -> Iterator[int]:
    """Hold the directory ``path`` open for the block (opened without following a link at
    its own name); every write below it goes through this descriptor."""
    path = Path(os.path.abspath(path))
    with open_dir(path) as fd:
        st = os.fstat(fd)
        try:
            same = os.path.samestat(st, os.stat(path, follow_symlinks=False))
        except OSError:
            same = False
        if not same:
            raise InputError(f"{path} is a symbolic link: hybridpg does not follow links inside "
                             f"a directory it writes; remove it")
        keep = os.dup(fd)
    _HELD[path] = keep
    try:
        yield keep
    finally:
        if _HELD.get(path) == keep:
            del _HELD[path]
        os.close(keep)


def _held_root(path: Path) -> tuple[Path, int] | None:
    for a in (path, *path.parents):
        if a in _HELD:
            return a, _HELD[a]
    return None


@contextlib.contextmanager
def open_dir(path: Path) -> Iterator[int]:
    """A file descriptor of the directory ``path``.  Below a directory the tool holds
    (:func:`held`) the walk starts from its descriptor; inside a results directory (one
    that holds the marker, :func:`results_root`) from that directory; every component below
    the start is opened without following a link, so a planted link is refused with one
    :class:`InputError`.  The path down to the start, or a directory outside any, is the
    user's and opened as named."""
    path = Path(os.path.abspath(path))
    hold = _held_root(path)
    if hold is not None:
        start, below = hold[0], path.parts[len(hold[0].parts):]
        fd = os.dup(hold[1])
    else:
        root = results_root(path)
        start, below = (path, ()) if root is None else (root, path.parts[len(root.parts):])
        try:
            fd = os.open(start, _DIR_FLAGS & ~os.O_NOFOLLOW)
        except OSError as err:
            raise _refusal(start, err) from None
    try:
        walked = start
        for part in below:
            walked = walked / part
            try:
                nxt = os.open(part, _DIR_FLAGS, dir_fd=fd)
            except OSError as err:
                raise _refusal(walked, err) from None
            os.close(fd)
            fd = nxt
        yield fd
    finally:
        os.close(fd)


def _refusal(path: Path, err: OSError) -> Exception:
    """The one-line error of a component that could not be opened as a directory."""
    if err.errno == errno.ELOOP or (err.errno == errno.ENOTDIR and path.is_symlink()):
        return InputError(f"{path} is a symbolic link: hybridpg does not follow links inside "
                          f"a directory it writes; remove it")
    if err.errno == errno.ENOTDIR:
        return InputError(f"{path} is not a directory")
    return OSError(err.errno, err.strerror, str(path))


def write_aside(path: Path, write: Callable[[BinaryIO], None], *, sync: bool = False) -> None:
    """Write ``path`` whole or not at all: ``write(fh)`` fills a temporary file beside it,
    which is then renamed over ``path`` (a link at ``path`` is replaced, never followed);
    ``sync``: ``fsync`` before the rename (files that must survive a power cut)."""
    path = Path(os.path.abspath(path))
    with open_dir(path.parent) as dfd:
        tmp = temp_name(path.name)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                     | getattr(os, "O_CLOEXEC", 0), 0o644, dir_fd=dfd)
        try:
            with os.fdopen(fd, "wb") as fh:
                write(fh)
                fh.flush()
                if sync:
                    os.fsync(fh.fileno())
            with deferred():
                os.replace(tmp, path.name, src_dir_fd=dfd, dst_dir_fd=dfd)
                tmp = None
        finally:
            if tmp is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp, dir_fd=dfd)


def write_bytes(path: Path, data: bytes | str, *, sync: bool = False) -> None:
    """:func:`write_aside` of ``data`` (text is written as UTF-8)."""
    blob = data.encode() if isinstance(data, str) else data
    write_aside(path, lambda fh: fh.write(blob), sync=sync)


def write_json(path: Path, obj) -> None:
    """:func:`write_bytes` of ``obj`` as strict, indented JSON."""
    from hybridpg_mj.jsonio import dumps

    write_bytes(path, dumps(obj, indent=2) + "\n")


def make_dir(path: Path) -> None:
    """Create the directory ``path`` if it is missing (its parent must exist); an existing
    link or file at ``path`` is refused, never followed."""
    path = Path(os.path.abspath(path))
    with open_dir(path.parent) as dfd:
        try:
            os.mkdir(path.name, 0o755, dir_fd=dfd)
        except FileExistsError:
            pass
        try:
            os.close(os.open(path.name, _DIR_FLAGS, dir_fd=dfd))
        except OSError as err:
            raise _refusal(path, err) from None


def remove_tree(path: Path) -> None:
    """Remove ``path`` (a directory tree, or a file or link) without following any link."""
    path = Path(os.path.abspath(path))
    with open_dir(path.parent) as dfd, deferred():
        try:
            st = os.stat(path.name, dir_fd=dfd, follow_symlinks=False)
        except FileNotFoundError:
            return
        if stat.S_ISDIR(st.st_mode):
            shutil.rmtree(path.name, dir_fd=dfd)
        else:
            os.unlink(path.name, dir_fd=dfd)


def remove_dead_temps(path: Path) -> list[str]:
    """Remove this tool's temporary files in the directory ``path`` whose writer is dead;
    returns their names.  Nothing else is touched."""
    removed = []
    with open_dir(path) as dfd:
        for name in os.listdir(dfd):
            m = _TEMP.fullmatch(name)
            if m is None or pid_alive(int(m.group("pid"))):
                continue
            st = os.stat(name, dir_fd=dfd, follow_symlinks=False)
            if stat.S_ISREG(st.st_mode) or stat.S_ISLNK(st.st_mode):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(name, dir_fd=dfd)
                removed.append(name)
    return removed


def read_own_json(path: Path, limit: int = 64 * 2**20):
    """A JSON file this tool wrote (a marker, a manifest, a unit's record), or ``None`` if
    it is missing, not a regular file (a link, a FIFO, ``/dev/zero``), larger than
    ``limit`` bytes, or not JSON: such a file is never the tool's."""
    import json

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK
                     | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
            return None
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(limit + 1)
    except OSError:
        return None
    finally:
        os.close(fd)
    if len(data) > limit:
        return None
    try:
        return json.loads(data)
    except (ValueError, RecursionError):
        return None


def own_file(path: Path, limit: int = 1 << 30) -> Path:
    """``path`` if it is a regular file (not a link, a FIFO or a device) of at most
    ``limit`` bytes, as the files this tool writes are; else one :class:`InputError`."""
    try:
        st = os.lstat(path)
    except OSError as err:
        raise InputError(f"{path}: {err.strerror or err}") from None
    if not stat.S_ISREG(st.st_mode) or st.st_size > limit:
        raise InputError(f"{path} is not a file hybridpg wrote (not a regular file, or "
                         f"larger than {limit:,} bytes)")
    return Path(path)


def own_json(path: Path):
    """:func:`read_own_json` of a file that must be there: one :class:`InputError` if it
    is not a readable JSON file the tool wrote."""
    data = read_own_json(path)
    if data is None:
        raise InputError(f"{path} is not a readable JSON file written by hybridpg")
    return data
