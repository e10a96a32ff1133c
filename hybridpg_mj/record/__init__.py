"""Rerun recordings of the experiments (``--rerun``); only the CLI and runners call these.

Live: ``add_rerun_flags(parser)``, ``sinks_from_args(args, out_dir)``, then a recorder
(``PendulumRecorder.for_config``, ``SyntheticRecorder.for_config``) as the search's
progress callback and its ``finish(...)`` at the end.  After the fact:
``pendulum_recording``, ``synthetic_recording``, ``landscape_recording``.
``read_properties(path)`` reads a recording's properties back.
"""

from hybridpg_mj.record.landscape import landscape_recording
from hybridpg_mj.record.live import LiveRecorder
from hybridpg_mj.record.pendulum import PendulumRecorder, pendulum_recording
from hybridpg_mj.record.properties import read_properties
from hybridpg_mj.record.sinks import RerunSinks, add_rerun_flags, sinks_from_args
from hybridpg_mj.record.synthetic import SyntheticRecorder, synthetic_recording

__all__ = [
    "LiveRecorder",
    "PendulumRecorder",
    "RerunSinks",
    "SyntheticRecorder",
    "add_rerun_flags",
    "landscape_recording",
    "pendulum_recording",
    "read_properties",
    "sinks_from_args",
    "synthetic_recording",
]
