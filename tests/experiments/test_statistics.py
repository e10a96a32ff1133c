"""The leaderboard's statistics against independent computations: scipy's trimmed mean and
Mann–Whitney U, the binomial distribution, and COCO's ERT and ECDF written out as loops."""

import numpy as np
import pytest
from scipy import stats as sps

from hybridpg_mj.experiments import statistics as st


def test_iqm_is_scipys_quarter_trimmed_mean_of_the_pooled_scores():
    rng = np.random.default_rng(0)
    for _ in range(50):
        scores = {f"t{k}": rng.normal(size=rng.integers(3, 12)) for k in range(4)}
        pooled = np.concatenate(list(scores.values()))
        assert st.iqm(scores) == pytest.approx(sps.trim_mean(pooled, 0.25), abs=1e-15)


def test_probability_of_improvement_is_mann_whitney_u_over_the_pairs():
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = {t: rng.integers(0, 5, size=rng.integers(2, 9)).astype(float) for t in "abc"}
        y = {t: rng.integers(0, 5, size=rng.integers(2, 9)).astype(float) for t in "abc"}
        u = [sps.mannwhitneyu(x[t], y[t]).statistic / (len(x[t]) * len(y[t])) for t in "abc"]
        assert st.probability_of_improvement(x, y) == pytest.approx(np.mean(u), abs=1e-12)
        assert st.probability_of_improvement(x, x) == pytest.approx(0.5)


def test_ert_and_ecdf_as_coco_defines_them():
    hits = np.array([100.0, np.inf, 300.0, np.inf])
    used = np.array([500.0, 700.0, 400.0, 900.0])
    assert st.ert(hits, used) == (100 + 300 + 700 + 900) / 2
    assert st.ert(np.full(3, np.inf), used[:3]) == np.inf
    grid = np.array([50, 100, 299, 300, 1e9])
    loop = [sum(h <= g for h in hits) / len(hits) for g in grid]
    np.testing.assert_array_equal(st.ecdf(hits, grid), loop)


def test_hits_are_the_first_report_that_reaches_each_target():
    samples = np.array([0, 600, 1200, 1800, 2400])
    cost = np.array([100.0, 75.0, np.inf, 10.0, 4.0])  # C_lin 100, C* 0: progress 1 - C/100
    h = st.hits(samples, cost, 100.0, 0.0, (0.25, 0.9, 0.95, 0.999))
    np.testing.assert_array_equal(h, [600, 1800, 2400, np.inf])


def test_median_interval_covers_as_the_binomial_says():
    for n in (5, 9, 20, 50):
        x = np.arange(float(n))
        lo, hi, cov = st.median_interval(x)
        k = int(lo) + 1  # the interval is [x_(k), x_(n+1-k)]
        assert hi == n - k
        exact = sps.binom.cdf(n - k, n, 0.5) - sps.binom.cdf(k - 1, n, 0.5)
        assert cov == pytest.approx(exact)
        if n > 5:
            assert cov >= 0.95  # and a narrower interval would not be
            assert sps.binom.cdf(n - k - 1, n, 0.5) - sps.binom.cdf(k, n, 0.5) < 0.95
    assert st.median_interval(np.arange(5.0))[2] == pytest.approx(0.9375)


def test_stratified_bootstrap_resamples_within_each_task():
    rng = np.random.default_rng(2)
    a = {"t1": np.zeros(10), "t2": np.ones(10)}
    lo, hi = st.stratified_bootstrap(st.iqm, [a], rng, reps=200)
    assert lo == hi == 0.5  # every resample keeps each task's share: no variance across
