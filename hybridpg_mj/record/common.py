"""Shared pieces of the Rerun recordings: the stream, the config document, scalar series.

Everything is written headless to a file (``RecordingStream.save``); no viewer is
spawned.  Bulk data goes through ``send_columns``: one call per entity, not per step.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import rerun as rr

from hybridpg_mj.jsonio import jsonable


def open_recording(application_id: str, path: Path) -> rr.RecordingStream:
    """A new recording stream that writes to ``path`` (never spawns a viewer)."""
    rec = rr.RecordingStream(application_id)
    rec.save(str(path))
    return rec


def log_config(rec: rr.RecordingStream, config: dict) -> None:
    """Every setting and version, as a static markdown document at ``config``."""
    text = json.dumps(jsonable(config), indent=2, allow_nan=False)
    rec.log("config", rr.TextDocument(f"```json\n{text}\n```", media_type=rr.MediaType.MARKDOWN),
            static=True)


def finite_or_nan(values: np.ndarray) -> np.ndarray:
    """Non-finite values become NaN, which Rerun draws as a gap in a line."""
    values = np.asarray(values, dtype=float)
    return np.where(np.isfinite(values), values, np.nan)


def send_series(rec: rr.RecordingStream, path: str, timeline: str, index: np.ndarray,
                values: np.ndarray, names: list[str] | None = None, duration: bool = False) -> None:
    """Scalars ``values: (T,)`` or ``(T, k)`` on ``timeline`` at ``index: (T,)`` in one call."""
    values = np.asarray(values, dtype=float)
    if names is not None:
        rec.log(path, rr.SeriesLines(names=names), static=True)
    time = (rr.TimeColumn(timeline, duration=index) if duration
            else rr.TimeColumn(timeline, sequence=np.asarray(index, dtype=np.int64)))
    rec.send_columns(path, indexes=[time], columns=rr.Scalars.columns(scalars=values))
