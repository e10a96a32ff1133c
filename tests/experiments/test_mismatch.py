"""Warm starts from wrong or identified models: --linear-model nominal / lstsq and the
mismatch sweep."""

import dataclasses

import numpy as np
import pytest

from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments import mismatch as mm
from hybridpg_mj.experiments import pendulum as pend
from hybridpg_mj.plants import ModelError
from hybridpg_mj.verdict import VerdictConfig

FAST = {"verdict": VerdictConfig(horizon_s=30.0, chunk_s=30.0, max_horizon_s=60.0),
        "init_batch": 512}


def _search(M=3):
    return dataclasses.replace(pend.default_search(), M=M)


def test_mismatch_at_zero_error_is_the_fd_warm_start():
    """The sweep's factor-1 point is the pendulum experiment's fd hybrid, run for run
    (same K_lin, same generators: identical iterates), and its model-free runs are the
    pendulum's model-free runs."""
    cfg = mm.MismatchConfig(runs=2, search=_search(), parameters=("pole_mass",),
                            factors=(1.3,), sysid_samples=(50,), scan=(0.5, 1.0, 2.0), **FAST)
    res = mm.run_mismatch(cfg)
    pe = pend.run_pendulum(pend.PendulumConfig(runs=2, search=_search(), **FAST))
    exact = res.run_point == 0
    np.testing.assert_array_equal(res.points[0].k_lin, pe.k_lin)
    np.testing.assert_array_equal(res.search.K[exact], pe.search.K[:2])
    np.testing.assert_array_equal(res.search.K[res.run_point == -1], pe.search.K[2:])
    s = mm.summary(res)
    assert s["c_lin_fd"] == pytest.approx(pe.c_lin, rel=0, abs=0)
    assert [p["kind"] for p in s["points"]] == ["nominal", "nominal", "lstsq"]
    # a 30 % heavier pole in the model changes K_lin; the lstsq point paid its 50 samples
    assert not np.allclose(res.points[1].k_lin, pe.k_lin)
    lstsq = res.run_point == 2
    assert np.all(res.search.samples[lstsq, 0] == 50)
    assert mm.limits(np.array([0.5, 0.9, 1.1, 3.0]),
                     np.array(["fell", "converged", "converged", "unstable"])) == {
        "below": 0.5, "above": 3.0}


def test_nominal_model_error_scales_the_model_only():
    """--set model_error.pole_mass=1.3 changes K_lin (the model's), not the plant: C(K*)
    and the model-free runs are those of the exact model."""
    base = pend.PendulumConfig(runs=1, search=_search(1), **FAST)
    wrong = dataclasses.replace(base, linear_model="nominal",
                                model_error=ModelError(pole_mass=1.3))
    a, b = pend.run_pendulum(base), pend.run_pendulum(wrong)
    assert not np.allclose(a.k_lin, b.k_lin)
    np.testing.assert_array_equal(a.search.K[1], b.search.K[1])  # model-free run
    assert a.optimum.cost == pytest.approx(b.optimum.cost, rel=1e-6)
    with pytest.raises(InputError, match="model_error applies"):
        dataclasses.replace(base, model_error=ModelError(pole_mass=1.3)).validate()


def test_identification_samples_are_counted_in_the_hybrid_budget():
    cfg = pend.PendulumConfig(runs=1, search=_search(1), linear_model="lstsq", **FAST,
                              sysid=pend.SysIdConfig(samples=300, noise=1e-6))
    res = pend.run_pendulum(cfg)
    assert res.search.samples[0, 0] == 300 and res.search.samples[1, 0] == 0
    assert pend.summary(res)["identification_samples"] == 300
