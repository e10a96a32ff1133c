"""The files and the printed line of the Theorem 1 threshold measurement (``--theory``)."""

from __future__ import annotations

from pathlib import Path

from hybridpg_mj.experiments import theory as th
from hybridpg_mj.experiments.protocol import config_document


def write(res: th.ThresholdResult, d) -> dict:
    """``config.json``, ``threshold.json``, ``timing.json`` into ``d``; returns the summary."""
    s = th.threshold_summary(res)
    d.json("config.json", config_document("theory", res.config))
    d.json("threshold.json", s)
    d.json("timing.json", res.wall_time)
    return s


def table(t: dict, out: Path) -> str:
    """One line: the empirical threshold against the theorem's."""
    return (f"empirical threshold ℓ = {t['empirical_threshold']:.4g}; Theorem 1 "
            f"(constants 1) ℓ = {t['theoretical_threshold']['theorem']:.3g}; ratio "
            f"{t['ratio_empirical_over_theoretical']['theorem']:.3g}")
