"""Ctrl-C and SIGTERM as exceptions, and sections that they cannot cut in half.

Python turns SIGINT into ``KeyboardInterrupt``; :func:`sigterm_raises` turns SIGTERM into
:class:`Terminated`, so that ``with`` blocks and ``finally`` clauses clean up after either.
:func:`deferred` holds both back for a few lines (a rename, a removal) and delivers them at
its end.  Standard library only: the console script uses it before importing numpy or MuJoCo.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(BaseException):
    """SIGTERM, raised in the main thread (a ``BaseException``, like ``KeyboardInterrupt``)."""


def _raise_terminated(signum, frame) -> None:
    raise Terminated


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (only in the main thread)."""
    if not _main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """SIGINT and SIGTERM that arrive within the block are delivered when it ends.

    The Python-level handlers are swapped for one that only records the signal (whichever
    thread the operating system delivers it to, Python runs handlers in the main thread), and
    the first recorded signal is replayed to the handler that was in place before.
    """
    if not _main_thread():
        yield
        return
    pending: list[int] = []
    previous = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if pending:
            handler = previous[pending[0]]
            if callable(handler):
                handler(pending[0], None)
            elif handler in (signal.SIG_DFL, None):
                signal.raise_signal(pending[0])


def interrupt_status(err: BaseException) -> int | None:
    """130 or 143 if ``err`` is, or was caused by, Ctrl-C or SIGTERM; else ``None``.

    A C extension whose import is interrupted (MuJoCo's, for one) raises ``ImportError``
    from the ``KeyboardInterrupt``; this finds the interrupt behind it.
    """
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, KeyboardInterrupt):
            return 130
        if isinstance(err, Terminated):
            return 143
        err = err.__cause__ or err.__context__
    return None


def report_interrupt(err: BaseException) -> int:
    """The exit status of an interrupt behind ``err`` (130 or 143), after one line on
    stderr; re-raises ``err`` when no interrupt is behind it."""
    import sys

    status = interrupt_status(err)
    if status is None:
        raise err
    print("hybridpg: interrupted" if status == 130 else "hybridpg: terminated",
          file=sys.stderr)
    return status


def import_whole(name: str):
    """``importlib.import_module(name)`` with SIGINT and SIGTERM held back until it is done:
    a module imported where it is first used (scipy) is never left half-initialised by a
    signal (which would surface later as an ``AttributeError`` or ``ImportError``)."""
    import importlib

    with deferred():
        return importlib.import_module(name)


def exit_description(exitcode: int | None) -> str:
    """A child process's end in words: "exit status 3", "killed by SIGKILL"."""
    if exitcode is None:
        return "no exit status"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit status {exitcode}"
