"""Rerun recordings of the experiments (``--rerun``); only the CLI and runners call these."""

from hybridpg_mj.record.landscape import landscape_recording
from hybridpg_mj.record.pendulum import pendulum_recording
from hybridpg_mj.record.synthetic import synthetic_recording

__all__ = ["landscape_recording", "pendulum_recording", "synthetic_recording"]
