"""Progress of the long commands, fed by the search callback (or one call per sweep unit).

On a terminal: a tqdm bar that starts when the work starts (the first iterate, after the
set-up), so its rate and ETA are the search's, with labelled fields.  Off a terminal (a log
file, ``| tee``, CI, a batch scheduler): one plain line on stderr every 10 % of the work or
every 30 s, whichever comes first, with done/total, elapsed time and ETA.  ``quiet``: nothing.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

LINE_EVERY_S = 30.0
"""Off a terminal, at most this long between two progress lines."""
LINE_EVERY_FRACTION = 0.1
"""Off a terminal, a line at least every this fraction of the work."""


def _is_terminal(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # closed
        return False


def _duration(s: float) -> str:
    s = max(0, int(round(s)))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else \
        f"{s // 60}:{s % 60:02d}"


class Ticker:
    """Counts ``total`` steps of work and shows them as a bar or as lines (see the module)."""

    def __init__(self, total: int, quiet: bool, desc: str, unit: str, *, done: int = 0,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        self.total, self.desc, self.unit, self.done = total, desc, unit, done
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.mode = None if quiet or total <= 0 else (
            "bar" if _is_terminal(self.stream) else "lines")
        self.bar = None
        self.t0: float | None = None
        self.start_done = done
        self.last_line_t = 0.0
        self.next_line_done = 0

    def start(self) -> None:
        """The work starts now (the rate and ETA count from here)."""
        if self.t0 is not None or self.mode is None:
            return
        self.t0 = self.last_line_t = self.clock()
        self.next_line_done = self.done + max(1, round(LINE_EVERY_FRACTION * self.total))
        if self.mode == "bar":
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=self.done, desc=self.desc,
                            unit=self.unit, file=self.stream, leave=True, dynamic_ncols=True,
                            smoothing=0)

    def step(self, fields: str = "") -> None:
        """One step of work done; ``fields``: labelled numbers to show beside the count."""
        if self.mode is None:
            return
        self.start()
        self.done += 1
        if self.bar is not None:
            if fields:
                self.bar.set_postfix_str(fields, refresh=False)
            self.bar.update(1)
            return
        now = self.clock()
        if (self.done >= self.next_line_done or now - self.last_line_t >= LINE_EVERY_S
                or self.done >= self.total):
            self._line(now, fields)

    def _line(self, now: float, fields: str) -> None:
        elapsed = now - self.t0
        rate = (self.done - self.start_done) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        text = (f"{self.desc}: {self.done}/{self.total} {self.unit}s "
                f"({100 * self.done / self.total:.0f} %), elapsed {_duration(elapsed)}, "
                f"ETA {_duration(eta) if eta == eta else '?'}")
        print(text + (f", {fields}" if fields else ""), file=self.stream, flush=True)
        self.last_line_t = now
        self.next_line_done = self.done + max(1, round(LINE_EVERY_FRACTION * self.total))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class Progress:
    """``Progress(total, quiet, desc)``: the search callback's progress over ``total``
    iterations (or an experiment's stages); call it with each iterate, then :meth:`close`."""

    def __init__(self, total: int, quiet: bool, desc: str, *, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.ticker = Ticker(total, quiet, desc, "iteration", stream=stream, clock=clock)

    @property
    def bar(self):
        return self.ticker.bar

    def __call__(self, it) -> None:
        if it.m == 0:  # K_0 is judged: the set-up is over, the iterations start
            self.ticker.start()
            return
        active = getattr(it, "active", None)  # a search iterate, or a Stage
        self.ticker.step(f"runs searching {int(active.sum())}/{active.size}"
                         if active is not None else f"next: {it.label}")

    def close(self) -> None:
        self.ticker.close()


class UnitProgress:
    """Progress over the units of a sweep (env-steps/s beside the count)."""

    def __init__(self, total: int, done: int, quiet: bool, desc: str, *,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        self.ticker = Ticker(total, quiet, desc, "unit", done=done, stream=stream, clock=clock)
        self.samples = 0
        self.ticker.start()

    def update(self, steps: int) -> None:
        self.samples += steps
        elapsed = max(self.ticker.clock() - (self.ticker.t0 or 0.0), 1e-9)
        self.ticker.step(f"{self.samples / elapsed:,.0f} env-steps/s")

    def close(self) -> None:
        self.ticker.close()
