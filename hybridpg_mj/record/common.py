"""Shared pieces of the Rerun recordings: the outcome palette, versions, scalar series.

Nothing spawns a viewer.  Bulk data goes through ``send_columns`` (one call per entity);
live data through one ``log`` per group of runs and quantity per iteration.
"""

from __future__ import annotations

import platform

import numpy as np
import rerun as rr

from hybridpg_mj.record.sinks import TeeStream

OUTCOMES = ("converged", "slow", "fell", "unstable", "diverged")
"""The verdict's outcome classes, in the order of their legend."""

# Okabe–Ito colour-blind-safe palette, fixed so recordings compare across runs.
PALETTE: dict[str, list[int]] = {
    "converged": [0, 158, 115],    # bluish green
    "slow": [86, 180, 233],        # sky blue
    "fell": [230, 159, 0],         # orange
    "unstable": [213, 94, 0],      # vermillion
    "diverged": [204, 121, 167],   # reddish purple
    # without outcome classes (older runs.jsonl): the stability test's two answers
    "stabilised": [0, 158, 115],   # as converged
    "failed": [213, 94, 0],        # as unstable
    # while a run is still being searched and no class is known yet
    "running": [170, 170, 170],    # grey
}
MAGENTA, GREEN = [255, 0, 255], [0, 200, 0]


def legend_markdown() -> str:
    """The palette as a markdown table (shown beside the curves)."""
    rows = "\n".join(f"| {name} | rgb{tuple(PALETTE[name])} |"
                     for name in (*OUTCOMES, "stabilised", "failed", "running"))
    return ("**Runs are coloured by outcome** (Okabe–Ito palette):\n\n| outcome | colour |\n"
            "|---|---|\n" + rows + "\n\n`stabilised`/`failed` are used when a run has no "
            "outcome class; `running` while the search is live and no class is known.")


def outcome_of(record: dict) -> str:
    """A run record's outcome class, falling back to ``stabilised``/``failed``."""
    outcome = record.get("outcome")
    if outcome in PALETTE:
        return outcome
    return "stabilised" if record.get("stabilised") else "failed"


def versions() -> dict:
    """Versions that shape a recording (the experiment's own are in its config)."""
    import hybridpg_mj

    return {"hybridpg_mj": hybridpg_mj.__version__, "rerun_sdk": rr.__version__,
            "python": platform.python_version()}


def finite_or_nan(values: np.ndarray) -> np.ndarray:
    """Non-finite values become NaN, which Rerun draws as a gap in a line."""
    values = np.asarray(values, dtype=float)
    return np.where(np.isfinite(values), values, np.nan)


def send_series(rec: TeeStream, path: str, timeline: str, index: np.ndarray,
                values: np.ndarray, names: list[str] | None = None, duration: bool = False,
                extra: dict[str, np.ndarray] | None = None) -> None:
    """Scalars ``values: (T,)`` or ``(T, k)`` on ``timeline`` at ``index: (T,)`` in one call
    (``extra``: more sequence timelines, name → ``(T,)``)."""
    values = np.asarray(values, dtype=float)
    if names is not None:
        rec.log(path, rr.SeriesLines(names=names), static=True)
    time = (rr.TimeColumn(timeline, duration=index) if duration
            else rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64)))
    indexes = [time] + [rr.TimeColumn(k, sequence=np.asarray(v, dtype=np.int64))
                        for k, v in (extra or {}).items()]
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=values))
