"""Rerun recordings of the experiments (``--rerun``), fed by the search callback.

Live: a :class:`~hybridpg_mj.record.sinks.RerunSinks` (``sinks_for`` of a
:class:`~hybridpg_mj.record.addresses.Recording`), then
:func:`~hybridpg_mj.record.recorders.open_recorder` as the search's progress callback and
its ``finish(result, summary, config)`` at the end. After the fact: ``pendulum_recording``,
``synthetic_recording``, ``landscape_recording``. ``read_properties(path)`` reads a
recording's properties back. The names below are imported when first used (``rerun`` is slow
to load and the command line must start fast).
"""

from __future__ import annotations

import importlib

_NAMES = {
    "landscape_recording": "hybridpg_mj.record.landscape",
    "LiveRecorder": "hybridpg_mj.record.live",
    "PendulumRecorder": "hybridpg_mj.record.pendulum",
    "pendulum_recording": "hybridpg_mj.record.pendulum",
    "read_properties": "hybridpg_mj.record.properties",
    "RerunSinks": "hybridpg_mj.record.sinks",
    "sinks_for": "hybridpg_mj.record.sinks",
    "SyntheticRecorder": "hybridpg_mj.record.synthetic",
    "synthetic_recording": "hybridpg_mj.record.synthetic",
    "open_recorder": "hybridpg_mj.record.recorders",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_NAMES[name]), name)
