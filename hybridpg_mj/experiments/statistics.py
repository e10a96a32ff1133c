"""The statistics the leaderboard reports, from each run's anytime curve (compute only).

A run's *curve* is its reports: the samples it had used at each report and ``C(K)`` of the
gain it reported (``inf``: not a controller).  Its *progress* at a report is the fraction of
the available improvement it has reached, ``(C(K_lin) − C(K)) / (C(K_lin) − C*)`` (1: the
best known optimum; 0: where the hybrid starts; −∞ for a gain that is not a controller).

* :func:`hits`: samples to each target fraction (the first report that reaches it, exactly;
  ``inf``: never);
* :func:`ecdf`: a run-length distribution, the fraction of (run, target) pairs reached within
  each sample count (COCO's aggregation over targets and problems);
* :func:`ert`: COCO's expected running time, ``(Σ samples to the target of the runs that
  reached it + Σ samples used by those that did not) / number that reached it``;
* :func:`iqm`, :func:`probability_of_improvement` and :func:`stratified_bootstrap` (Agarwal
  et al. 2021, "Deep RL at the edge of the statistical precipice"; ``rliable``'s
  definitions): the interquartile mean of scores pooled over tasks, ``P(X > Y)`` averaged
  over tasks (ties count ½), and percentile intervals from resampling runs within each task;
* :func:`median_interval`: the distribution-free interval of a median from order
  statistics, with its exact coverage (with 5 runs: [min, max] at 93.75 %).

Everything is numpy; the tests check these against scipy (``trim_mean``,
``mannwhitneyu``, ``binom``) and against loops written out.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

TARGETS = (0.5, 0.9, 0.98, 0.999)
"""Fractions of the available improvement the run-length distributions are taken at."""
FAILED_SCORE = -1.0
"""The lowest score (:func:`score`): a failed run's, and a controller's that is worse than
``K_lin`` by more than the available improvement."""


def progress(cost: np.ndarray, c_lin: float, c_star: float) -> np.ndarray:
    """``(C_lin − cost) / (C_lin − C*)`` elementwise (−∞ where ``cost`` is ∞; ``nan`` if
    nothing is available, ``C_lin ≤ C*``)."""
    cost = np.asarray(cost, dtype=float)
    gap = c_lin - c_star
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        out = (c_lin - cost) / gap if gap > 0 else np.full(cost.shape, np.nan)
    return np.where(np.isinf(cost), -np.inf, out)


def hits(samples: np.ndarray, cost: np.ndarray, c_lin: float, c_star: float,
         targets: Sequence[float] = TARGETS) -> np.ndarray:
    """``(len(targets),)`` samples at the first report whose progress reaches each target
    (``inf``: never)."""
    prog = progress(cost, c_lin, c_star)
    samples = np.asarray(samples, dtype=float)
    out = np.full(len(targets), np.inf)
    for k, t in enumerate(targets):
        reached = np.flatnonzero(prog >= t)
        if reached.size:
            out[k] = samples[reached[0]]
    return out


def at_samples(samples: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``(len(grid),)`` the anytime curve of one run: at each sample count of ``grid``, the
    value of its last report made with at most that many samples (``nan`` before the
    first)."""
    samples, values = np.asarray(samples, dtype=float), np.asarray(values, dtype=float)
    i = np.searchsorted(samples, np.asarray(grid, dtype=float), side="right") - 1
    return np.where(i >= 0, values[np.maximum(i, 0)], np.nan)


def ecdf(run_hits: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``(len(grid),)`` the fraction of the entries of ``run_hits`` (any shape: runs ×
    targets, pooled) that are ``≤`` each sample count of ``grid``."""
    h = np.asarray(run_hits, dtype=float).ravel()
    if h.size == 0:
        return np.full(len(grid), np.nan)
    return (h[None, :] <= np.asarray(grid, dtype=float)[:, None]).mean(axis=1)


def ert(run_hits: np.ndarray, used: np.ndarray) -> float:
    """COCO's expected running time of one target: ``(Σ_{reached} hit + Σ_{not} used) /
    #reached``; ``inf`` when no run reached it."""
    h = np.asarray(run_hits, dtype=float)
    used = np.asarray(used, dtype=float)
    ok = np.isfinite(h)
    if not ok.any():
        return float("inf")
    return float((h[ok].sum() + used[~ok].sum()) / ok.sum())


def score(final_progress: np.ndarray) -> np.ndarray:
    """A run's score for the aggregates (which need finite numbers): its final progress
    clipped to ``[FAILED_SCORE, 1]`` (a failed run's −∞ scores −1; ``nan``, nothing
    available, scores 0)."""
    p = np.nan_to_num(np.asarray(final_progress, dtype=float), nan=0.0, neginf=FAILED_SCORE)
    return np.clip(p, FAILED_SCORE, 1.0)


def iqm(scores: Mapping[str, np.ndarray] | np.ndarray) -> float:
    """The interquartile mean of all scores pooled (``{task: (runs,)}`` or an array): the
    mean of what is left after cutting ``⌊n / 4⌋`` from each end of the sorted scores
    (scipy's ``trim_mean(·, 0.25)``, which rliable's ``aggregate_iqm`` is)."""
    x = np.sort(np.concatenate([np.ravel(v) for v in scores.values()])
                if isinstance(scores, Mapping) else np.ravel(scores))
    cut = int(0.25 * x.size)
    return float(x[cut:x.size - cut].mean())


def probability_of_improvement(x: Mapping[str, np.ndarray],
                               y: Mapping[str, np.ndarray]) -> float:
    """``P(X > Y)``: per task the fraction of pairs (run of X, run of Y) where X scores
    higher, ties ½ (the Mann–Whitney U over ``n m``), averaged over the tasks both have."""
    per = []
    for task in x:
        a, b = np.ravel(x[task])[:, None], np.ravel(y[task])[None, :]
        per.append(float(((a > b) + 0.5 * (a == b)).mean()))
    return float(np.mean(per))


def stratified_bootstrap(stat: Callable[..., float], samples: Sequence[Mapping[str, np.ndarray]],
                         rng: np.random.Generator, reps: int = 2000,
                         level: float = 0.95) -> tuple[float, float]:
    """A percentile interval of ``stat(*samples)``: each resample draws, within every task,
    as many runs as it has, with replacement, independently for every sample (method)."""
    values = np.empty(reps)
    for r in range(reps):
        drawn = [{t: v[rng.integers(len(v), size=len(v))] for t, v in
                  ((t, np.ravel(v)) for t, v in s.items())} for s in samples]
        values[r] = stat(*drawn)
    lo, hi = np.quantile(values, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def median_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """``(lo, hi, coverage)``: the narrowest order-statistic interval ``[x_(k), x_(n+1−k)]``
    whose exact coverage of the median, ``1 − 2 P(Binomial(n, ½) < k)``, is at least
    ``level``; with too few runs for that, ``[min, max]`` and its coverage (5 runs:
    93.75 %).  ``±inf`` values are allowed (a run that never got there)."""
    x = np.sort(np.asarray(values, dtype=float))
    n = x.size
    if n == 0:
        return float("nan"), float("nan"), 0.0
    from math import comb

    cdf = np.cumsum([comb(n, i) for i in range(n + 1)]) / 2.0**n  # P(B <= i)
    best = 1
    for k in range(1, n // 2 + 1):
        coverage = 1 - 2 * (cdf[k - 1])
        if coverage >= level:
            best = k
        else:
            break
    coverage = 1 - 2 * cdf[best - 1]
    return float(x[best - 1]), float(x[n - best]), float(coverage)
