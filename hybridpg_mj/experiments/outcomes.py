"""Metrics over the verdict shared by the experiments: outcome counts, the sensitivity of
the headline numbers to the fixed-window rule, and the per-run comparison of the methods.
"""

from __future__ import annotations

import numpy as np

from hybridpg_mj.experiments.common import improvement, quantile
from hybridpg_mj.verdict import OUTCOMES, FixedWindows

TOLERANCES = (1e-1, 1e-2, 1e-3, 1e-6)
"""Tolerances of the fixed-window rule ``‖x_T‖ ≤ tol ‖x_0‖`` in the sensitivity table."""
WINDOWS_S = (100.0, 400.0)
"""Horizons (s) of the fixed-window rule in the sensitivity table."""


def outcome_counts(outcomes: np.ndarray) -> dict[str, int]:
    """``{class: count}`` over every class of :data:`OUTCOMES` (zeros included)."""
    outcomes = np.asarray(outcomes)
    return {name: int((outcomes == name).sum()) for name in OUTCOMES}


def median(values: np.ndarray) -> float:
    """Median without interpolation (a value of some run; ``±inf`` allowed)."""
    return quantile(values, 0.5)


def fixed_window_sensitivity(fw: FixedWindows, c_lin: np.ndarray, select: np.ndarray,
                             tolerances: tuple[float, ...] = TOLERANCES) -> list[dict]:
    """Stabilised rate and improvement median of the runs ``select`` under each fixed-window
    rule, applied to each run's final gain.

    ``c_lin`` is ``(b,)`` (per run) or a scalar; the improvement of a gain the rule accepts
    is ``(c_lin − C) / c_lin`` with ``C`` the sum over the first window; ``−inf`` otherwise.
    """
    c_lin = np.broadcast_to(np.asarray(c_lin, dtype=float), fw.cost.shape)
    rows = []
    for j, horizon in enumerate(fw.horizons_s):
        for tol in tolerances:
            ok = fw.stabilised(tol)[:, j] & np.isfinite(fw.cost)
            with np.errstate(invalid="ignore", divide="ignore"):  # c_lin = inf: K_lin fails
                imp = np.where(ok, improvement(c_lin, fw.cost), -np.inf)
            rows.append({"rule": f"|x_T| <= {tol:g} |x_0| at T = {horizon:g} s",
                         "T_s": horizon, "tol": tol,
                         "stabilised_rate": float(ok[select].mean()),
                         "improvement_median": median(imp[select])})
    return rows


def hybrid_better_fraction(hybrid: np.ndarray, model_free: np.ndarray) -> float:
    """Fraction of (hybrid run, model-free run) pairs in which the hybrid's improvement is
    larger (ties count one half; two failed runs are a tie)."""
    h = np.asarray(hybrid, dtype=float)[:, None]
    m = np.asarray(model_free, dtype=float)[None, :]
    if h.size == 0 or m.size == 0:
        return float("nan")
    return float(((h > m).sum() + 0.5 * (h == m).sum()) / (h.size * m.size))


def along_run_sensitivity(ratio: np.ndarray, failed_at: np.ndarray, final_cost: np.ndarray,
                          c_lin: np.ndarray, select: np.ndarray, horizon_s: float,
                          tolerances: tuple[float, ...] = TOLERANCES) -> list[dict]:
    """What the fixed-window rule ``‖x_T‖ ≤ tol ‖x_0‖`` at the verdict's horizon would have
    concluded had it ended runs (the old semantics: a run fails at its first iterate the
    rule rejects), from the per-iterate ratios ``(runs, M + 1)`` the search recorded.

    Exact for every run the verdict let finish.  A run the verdict ended at iterate ``m``
    whose iterates up to ``m`` all pass the rule would have gone on under it: its fate is
    unknown, it counts as failed here and is reported as ``undetermined`` (it is a gain the
    verdict caught and the rule let through, e.g. ``ρ ≥ 1`` passing near the origin).
    """
    c_lin = np.broadcast_to(np.asarray(c_lin, dtype=float), final_cost.shape)
    rows = []
    for tol in tolerances:
        passes = ratio <= tol  # (runs, M + 1); inf after a verdict failure
        ended = failed_at >= 0
        # a run ended by the verdict at m: the rule's verdict on iterates 0..m
        upto = np.array([passes[i, : (failed_at[i] + 1 if ended[i] else passes.shape[1])].all()
                         for i in range(len(passes))])
        survive = upto & ~ended
        undetermined = upto & ended
        imp = np.where(survive, improvement(c_lin, final_cost), -np.inf)
        rows.append({"rule": f"|x_T| <= {tol:g} |x_0| at T = {horizon_s:g} s, along the run",
                     "T_s": horizon_s, "tol": tol,
                     "stabilised_rate": float(survive[select].mean()),
                     "improvement_median": median(imp[select]),
                     "undetermined": int(undetermined[select].sum())})
    return rows


# ----------------------------------------------------------------------------- intervals

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile."""
BOOTSTRAP = 2000
"""Resamples of a bootstrap interval."""


def wilson(successes: int, trials: int, z: float = Z95) -> list[float]:
    """Wilson's 95 % score interval ``[lo, hi]`` of a proportion (``[0, 1]`` for no trials)."""
    if trials == 0:
        return [0.0, 1.0]
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * np.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends, not rounded ones
    hi = 1.0 if successes == trials else min(1.0, centre + half)
    return [float(lo), float(hi)]


def bootstrap_median(values: np.ndarray, rng: np.random.Generator,
                     resamples: int = BOOTSTRAP) -> list[float]:
    """Percentile-bootstrap 95 % interval ``[lo, hi]`` of the median (medians and interval
    ends are values of actual runs, no interpolation, so ``±inf`` stay what they are)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return [float("nan"), float("nan")]
    idx = rng.integers(0, values.size, (resamples, values.size))
    meds = np.quantile(values[idx], 0.5, axis=1, method="inverted_cdf")
    return [float(np.quantile(meds, 0.025, method="inverted_cdf")),
            float(np.quantile(meds, 0.975, method="inverted_cdf"))]


def rate_intervals(stabilised: np.ndarray, outcomes: np.ndarray) -> dict:
    """Wilson intervals of the stabilised rate, the certified rate and every outcome class's
    share, over the runs given (``(r,)`` bool and str arrays)."""
    n = int(np.size(stabilised))
    outcomes = np.asarray(outcomes)
    return {"stabilised_rate": wilson(int(np.sum(stabilised)), n),
            "certified_rate": wilson(int(np.sum(outcomes == "converged")), n),
            "outcomes": {name: wilson(int(np.sum(outcomes == name)), n) for name in OUTCOMES}}


# ----------------------------------------------------------------------------- curves


def samples_to_fraction(samples: np.ndarray, cost: np.ndarray, c_lin: float, c_star: float,
                        fraction: float = 0.98) -> float:
    """Samples at the first report whose ``C_lin − C`` reaches ``fraction`` of ``C_lin −
    C*`` (``inf`` if none)."""
    reached = (c_lin - cost) >= fraction * (c_lin - c_star)
    return float(samples[np.argmax(reached)]) if reached.any() else np.inf


def on_grid(samples: np.ndarray, cost: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``C`` of the last report at or before each grid point ``(g,)`` (a step function)."""
    idx = np.searchsorted(samples, grid, side="right") - 1
    return np.where(idx >= 0, cost[np.maximum(idx, 0)], np.inf)
