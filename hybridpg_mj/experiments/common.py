"""What the experiments share: the methods, the improvement metric, versions and timing."""

from __future__ import annotations

import numpy as np

from hybridpg_mj.errors import InputError

METHODS = ("hybrid", "model_free")
"""The two methods of every experiment: ``K_0 = K_lin`` and a model-free start."""


def improvement(c_lin: np.ndarray | float, cost: np.ndarray | float) -> np.ndarray:
    """``(C(K_lin) − C) / C(K_lin)`` elementwise; ``−inf`` where ``C`` is infinite (a failed
    run); ``1`` where only ``C(K_lin)`` is infinite (the limit of the ratio); ``nan`` where
    ``C(K_lin) = 0`` (no improvement is defined)."""
    c_lin = np.asarray(c_lin, dtype=float)
    cost = np.asarray(cost, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.where(c_lin > 0, (c_lin - cost) / np.where(c_lin > 0, c_lin, 1.0), np.nan)
    out = np.where(np.isfinite(c_lin), ratio, 1.0)
    return np.where(np.isfinite(cost), out, -np.inf)


def versions() -> dict[str, str]:
    """Versions of this package and of the libraries that shape its numbers."""
    import mujoco
    import scipy

    import hybridpg_mj

    return {"hybridpg_mj": hybridpg_mj.__version__, "mujoco": mujoco.__version__,
            "numpy": np.__version__, "scipy": scipy.__version__}


def timing_record(wall_time: dict, samples: np.ndarray, eval_samples: np.ndarray) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent).

    ``samples``: ``(runs,)`` search samples; ``eval_samples``: ``(runs,)`` evaluation ones.
    """
    steps = int(np.sum(samples) + np.sum(eval_samples))
    return {**wall_time, "search_env_steps": steps,
            "search_env_steps_per_s": steps / max(wall_time["search_s"], 1e-9)}


MEMORY_LIMIT = 8 * 2**30
"""Refuse configs whose histories would need more than this (a third of this machine)."""


def check_memory(what: str, runs: int, iterations: int, d: int) -> None:
    """Raise :class:`InputError` before work starts if ``runs`` histories of ``iterations``
    gains with ``d`` entries (plus cost, outcome, ρ, samples) would exceed
    :data:`MEMORY_LIMIT`."""
    from hybridpg_mj.errors import InputError

    need = runs * (iterations + 1) * (8 * (d + 4) + 36)
    if need > MEMORY_LIMIT:
        raise InputError(f"{what}: {runs} runs x {iterations} iterations need about "
                         f"{need / 2**30:.1f} GiB for their histories (limit "
                         f"{MEMORY_LIMIT / 2**30:.0f} GiB); use fewer runs or iterations")


def check_run_settings(runs: int, seed: int, search) -> None:
    """The settings every experiment shares: ``runs >= 1``, ``seed >= 0``, a valid search."""
    if runs < 1:
        raise InputError(f"runs must be >= 1, got {runs}")
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    try:
        search.validate()
    except ValueError as err:
        raise InputError(str(err)) from None


def quantile(values: np.ndarray, q: float) -> float:
    """Quantile without interpolation (a value of some run; ``±inf`` values allowed)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan")
    return float(np.quantile(values, q, method="inverted_cdf"))
