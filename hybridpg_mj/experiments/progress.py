"""The progress bar of the experiment commands: tqdm over iterations, on a terminal only.

It is fed by the search callback, and drawn only when stderr is a terminal and the run is not
quiet: a log file that stderr is redirected to stays free of redraws.
"""

from __future__ import annotations

import sys


def _stderr_is_terminal() -> bool:
    isatty = getattr(sys.stderr, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # closed
        return False


class Progress:
    """``Progress(total, quiet, desc)``: call it with each iterate, then :meth:`close`.

    Silent (and tqdm not imported) when ``quiet`` or when stderr is not a terminal.
    """

    def __init__(self, total: int, quiet: bool, desc: str):
        self.bar = None
        if not quiet and _stderr_is_terminal():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="it", file=sys.stderr, leave=True,
                            dynamic_ncols=True)

    def __call__(self, it) -> None:
        if self.bar is not None and it.m > 0:
            self.bar.update(1)
            self.bar.set_postfix(active=f"{int(it.active.sum())}/{it.active.size}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
