"""What the experiments share: the methods, the improvement metric, versions and timing."""

from __future__ import annotations

import contextvars
import hashlib
import json
import math
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import jsonable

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
"""Refuse configs whose estimated peak memory exceeds this (a third of this machine)."""
ROW_BYTES = 4096
"""Memory of one loop of the rollout engine: a ``mujoco.batch`` simulation's state (0.35 KB
measured on the cart-pole) and the engine's numpy rows (feedback, cost, bound: 0.3 KB at
n = 4), with room for larger plants."""
HISTORY_BYTES = 36
"""Per run and iterate beside the gain's entries: cost, outcome, ρ, samples, ratio."""


def history_bytes(runs: int, iterations: int, d: int) -> float:
    """Memory of ``runs`` histories of ``iterations + 1`` gains with ``d`` entries."""
    return float(runs) * (iterations + 1) * (8 * (d + 4) + HISTORY_BYTES)


MAX_ENV_STEPS = 2e10
"""Default limit on a config's estimated env-steps (about 9 h at 600 k steps/s)."""
ESTIMATE_DT = 0.04
"""The step (s) the estimate turns horizons in seconds into steps with (the shortest
control step of the task cards)."""


def estimated_steps(runs: int, search, verdict) -> float:
    """Env-steps of ``runs`` runs of ``search`` judged by ``verdict``: every iteration's
    rollouts and one verdict horizon per iterate (the verdict may extend it)."""
    T = search_steps(search)
    judge = verdict.horizon_s / ESTIMATE_DT
    return float(runs) * (search.M * (search.rollouts_per_iteration * T + judge) + judge)


def search_steps(search) -> float:
    """The search's rollout horizon in steps (``horizon_s`` at :data:`ESTIMATE_DT`)."""
    return float(search.T if search.horizon_s is None else search.horizon_s / ESTIMATE_DT)


def search_rows(runs: int, search, verdict, support: int = 1) -> float:
    """Loops of the rollout engine that ``runs`` runs of the policy search hold at once:
    each run's rollouts and its verdict slots (:func:`~hybridpg_mj.search.policy_search`)."""
    depth = min(math.ceil(verdict.horizon_s / ESTIMATE_DT / max(1.0, search_steps(search))) + 2,
                search.M + 1)
    return float(runs) * (search.rollouts_per_iteration + support * depth)


def check_footprint(what: str, env_steps: float, memory_bytes: float, limit: float) -> None:
    """Refuse, before any work, a config whose estimated env-steps exceed ``limit`` (its
    ``max_env_steps``) or whose estimated peak memory exceeds :data:`MEMORY_LIMIT`: one
    line with the estimate and what to change."""
    if not (math.isfinite(limit) and limit > 0):
        raise InputError(f"max_env_steps must be finite and > 0, got {limit}")
    if memory_bytes > MEMORY_LIMIT:
        raise InputError(f"{what}: needs about {memory_bytes / 2**30:.3g} GiB of memory (limit "
                         f"{MEMORY_LIMIT / 2**30:.0f} GiB); use fewer runs, iterations, "
                         f"candidates or a smaller population")
    if env_steps > limit:
        raise InputError(f"{what}: about {env_steps:.2g} env-steps (~{env_steps / 6e5 / 3600:.1f} "
                         f"h at 600 k steps/s), above max_env_steps = {limit:.2g}; make it "
                         f"smaller or pass --set max_env_steps={env_steps:.2g}")


def check_positive(name: str, value: float) -> None:
    """:class:`InputError` unless ``value`` is finite and > 0."""
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be finite and > 0, got {value}")


def check_range(name: str, bounds: tuple[float, float]) -> None:
    """:class:`InputError` unless ``bounds`` is a finite ``(lo, hi)`` with ``lo < hi``."""
    lo, hi = bounds
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(f"{name} must be finite with lo < hi, got {list(bounds)}")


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


# ----------------------------------------------------------------------------- K* memo


class Memo(Protocol):
    """Where a computed reference optimum is kept between runs (the jobs hand one in: the
    user's cache directory, :mod:`hybridpg_mj.files.cache`)."""

    def get(self, key: str) -> dict | None: ...

    def put(self, key: str, value: dict) -> None: ...


OPTIMUM_MEMO: contextvars.ContextVar[Memo | None] = contextvars.ContextVar("optimum_memo",
                                                                            default=None)
"""The memo of :func:`remembered_optimum` for the current job (None: compute every time)."""


def optimum_key(plant, problem, K0: np.ndarray, scales, always: bool) -> dict:
    """What determines ``multistart`` of the exact cost of ``problem`` from ``K0``: the plant
    (its description and its linearisation and remainder bound, which pin the physics), the
    task (Q, R, the initial states), the verdict, the start and the multistart's settings."""
    m = problem.model
    describe = {k: v for k, v in plant.describe().items() if k != "mjcf_path"}
    return {"plant": type(plant).__name__, "describe": describe,
            "model_file": getattr(plant, "model_sha256", None),
            "A": m.A.tolist(), "B": m.B.tolist(), "gamma": m.gamma.tolist(),
            "Q": np.asarray(problem.Q).tolist(), "R": np.asarray(problem.R).tolist(),
            "x0s": np.asarray(problem.x0s).tolist(),
            "verdict": {k: getattr(problem.verdict, k) for k in (
                "horizon_s", "max_horizon_s", "chunk_s", "min_contraction", "bound",
                "safety")},
            "K0": np.asarray(K0, float).tolist(), "scales": [float(s) for s in scales],
            "always": bool(always)}


def remembered_optimum(what: dict, compute: Callable[[], Any]) -> tuple[Any, bool]:
    """``(compute(), False)``, or the optimum the current memo holds for ``what`` and
    ``True``; a computed one is put in the memo.  The optimum is stored whole (every float
    exactly), so a run from the memo writes the same bytes as one that computed it."""
    from hybridpg_mj.search.reference import Optimum

    memo = OPTIMUM_MEMO.get()
    key = hashlib.sha256(json.dumps(jsonable(what), sort_keys=True,
                                    separators=(",", ":")).encode()).hexdigest()
    if memo is not None:
        hit = memo.get(key)
        try:
            if hit is not None:
                return Optimum(K=np.array(hit["K"], dtype=float), cost=float(hit["cost"]),
                               grad_norm=float("nan" if hit["grad_norm"] is None
                                               else hit["grad_norm"]),
                               iterations=int(hit["iterations"]), message=str(hit["message"]),
                               converged=bool(hit["converged"]), start=str(hit["start"])), True
        except (KeyError, TypeError, ValueError):
            pass  # not a record of ours: computed again and replaced
    o = compute()
    if memo is not None:
        memo.put(key, {"K": o.K.tolist(), "cost": o.cost,
                       "grad_norm": o.grad_norm if math.isfinite(o.grad_norm) else None,
                       "iterations": o.iterations, "message": o.message,
                       "converged": o.converged, "start": o.start})
    return o, False
