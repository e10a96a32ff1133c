"""Several root seeds into one result, and the intervals of every rate."""

import dataclasses

import numpy as np
import pytest

from hybridpg_mj.experiments import pendulum as pend
from hybridpg_mj.experiments.outcomes import bootstrap_median, wilson


def config(**kw):
    base = dataclasses.replace(pend.preset_config("default"), plant="cartpole-analytic",
                               runs=3, search=dataclasses.replace(pend.default_search(), M=4),
                               init_batch=512)
    return dataclasses.replace(base, **kw)


@pytest.fixture(scope="module")
def pooled():
    return pend.run_pendulum(config(seeds=(0, 5)))


def test_a_seed_inside_a_pooled_result_is_the_seed_alone(pooled):
    """Seeds 0 and 5 together give, run for run, exactly the runs of each seed alone."""
    for seed in (0, 5):
        alone = pend.run_pendulum(config(seed=seed))
        rows = np.flatnonzero(pooled.run_seed == seed)
        assert len(rows) == 6
        np.testing.assert_array_equal(pooled.search.K[rows], alone.search.K)
        np.testing.assert_array_equal(pooled.search.cost[rows], alone.search.cost)
        assert [pooled.methods[i] for i in rows] == alone.methods


def test_pooled_rates_are_the_seeds_rates_and_lie_in_their_intervals(pooled):
    s = pend.summary(pooled)
    assert s["seeds"] == [0, 5]
    for m in s["methods"].values():
        per = m["per_seed"]
        assert set(per) == {"0", "5"} and m["runs"] == 6
        mean = sum(p["stabilised_rate"] * p["runs"] for p in per.values()) / m["runs"]
        assert m["stabilised_rate"] == pytest.approx(mean)
        lo, hi = m["intervals"]["stabilised_rate"]
        assert lo <= m["stabilised_rate"] <= hi
        lo, hi = m["intervals"]["improvement_median"]
        assert lo <= m["improvement_median"] <= hi
        for name, (lo, hi) in m["intervals"]["outcomes"].items():
            assert lo <= m["outcomes"][name] / m["runs"] <= hi


def test_wilson_matches_its_closed_form_and_bootstrap_is_deterministic():
    # 8 of 10: centre (0.8 + z²/20) / (1 + z²/10), the known [0.490, 0.943]
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4901625, abs=1e-6) and hi == pytest.approx(0.9433178, abs=1e-6)
    assert wilson(0, 5)[0] == 0.0 and wilson(5, 5)[1] == 1.0
    v = np.array([1.0, 2.0, 3.0, np.inf, -np.inf, 5.0])
    a = bootstrap_median(v, np.random.default_rng(1))
    b = bootstrap_median(v, np.random.default_rng(1))
    assert a == b and a[0] <= 2.0 <= a[1]


def test_bad_seeds_are_refused():
    from hybridpg_mj.errors import InputError

    for bad in ((), (1, 1), (-1, 2)):
        with pytest.raises(InputError, match="seeds must be distinct"):
            config(seeds=bad).validate()
