"""Examples 1 and 2 of the paper: the plants, the landscapes and what they claim."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage

from hybridpg_mj.experiments.landscape import (
    EXAMPLE2_POINTS,
    Example1Config,
    Example1Result,
    Example2Config,
    Example2Result,
    example1_landscape,
    example1_plant,
    example2_landscape,
    example2_plant,
    example2_scaling,
    gradient_descent,
    local_minima,
    state_at,
)
from hybridpg_mj.report.landscape import write_landscape
from hybridpg_mj.rollout import evaluate

EX1 = Example1Config(n_grid=4601, T=400, n_starts=6, max_iters=800)
EX2 = Example2Config(n_grid=120)


@pytest.fixture(scope="module")
def ex1() -> Example1Result:
    return example1_landscape(EX1)


@pytest.fixture(scope="module")
def ex2() -> Example2Result:
    return example2_landscape(EX2)


# --------------------------------------------------------------------------- plants


def test_example1_f_vanishes_at_origin_and_is_small():
    plant, _, _, _ = example1_plant()
    assert plant.f(np.zeros((1, 1)))[0, 0] == 0.0
    x = np.linspace(-100.0, 100.0, 20001)[:, None]
    assert np.all(np.abs(plant.f(x)) <= 0.1 * np.abs(x) + 1e-15)  # the paper's |f| ≤ 0.1|x|


@pytest.mark.parametrize("scale", [1.0, 0.5, 0.25])
def test_example2_f_vanishes_at_origin(scale):
    plant, _, _, _ = example2_plant(scale)
    np.testing.assert_array_equal(plant.f(np.zeros((3, 2))), 0.0)


def test_example2_scaling_is_the_same_field_with_a_shorter_step():
    """``x' − x`` at scale s is s times ``x' − x`` at scale 1, for any state and gain."""
    rng = np.random.default_rng(7)
    X = rng.normal(scale=4.0, size=(200, 2))
    U = rng.normal(size=(200, 1))
    base, _, _, _ = example2_plant(1.0)
    d1 = base.step(X, U) - X
    for s in (0.5, 0.1):
        scaled, _, _, _ = example2_plant(s)
        np.testing.assert_allclose(scaled.step(X, U) - X, s * d1, rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- helpers


def test_gradient_descent_quadratic_and_leaving_the_finite_set():
    def cost(k: np.ndarray) -> np.ndarray:
        return np.where(k < 2.0, (k - 1.0) ** 2, np.inf)

    d = gradient_descent(
        cost, np.array([0.0, 1.5, 1.999999]), lr=0.25, fd_eps=1e-6, max_iters=200, step_tol=1e-10
    )
    np.testing.assert_allclose(d.k[:2], 1.0, atol=1e-9)
    assert d.converged[:2].all() and not d.left[:2].any()
    assert d.left[2] and not d.converged[2]


def test_local_minima_ignores_edges_of_finite_runs():
    c = np.array([np.inf, 1.0, 2.0, 0.5, 3.0, 2.0, np.inf, 0.0, 1.0])
    np.testing.assert_array_equal(local_minima(c), [3])


# --------------------------------------------------------------------------- Example 1


def test_example1_k_lin_is_the_scalar_riccati_gain(ex1):
    a, b, q, r = 0.5, 1.0, 10.0, 1.0
    # P = q + a²P − (abP)²/(r + b²P)  ⇔  b²P² + (r − a²r − q b²)P − q r = 0
    A2, B1, C0 = b * b, r - a * a * r - q * b * b, -q * r
    P = (-B1 + math.sqrt(B1 * B1 - 4 * A2 * C0)) / (2 * A2)
    assert ex1.k_lin == pytest.approx(a * b * P / (r + b * b * P), rel=1e-12)


def test_example1_has_spurious_minima_and_k_lin_descends_to_k_star(ex1):
    s = ex1.summary()
    assert s["n_local_minima"] >= 2
    fin = np.isfinite(ex1.costs)
    # K* is the global minimum of the finite-cost curve, and K_lin is close to it.
    assert s["c_star"] <= ex1.costs[fin].min() * (1 + 1e-12)
    assert s["c_star"] <= s["c_lin"]
    lo, hi = s["finite_k_range"]
    assert lo < s["k_star"] < hi
    assert abs(s["k_star"] - s["k_lin"]) < 0.05 * (hi - lo)
    # Spurious minima: local minima whose cost is clearly above the global one.
    assert np.any(ex1.costs[ex1.minima] > 1.1 * s["c_star"])
    assert s["descent_from_k_lin_reaches_k_star"]


def test_example1_finite_range_matches_the_closed_loop_bounds(ex1):
    # Closed-loop factor 0.5 − K + 0.01/(1 + 0.9 sin x), the last term in [0.01/1.9, 0.1]:
    # |factor| ≥ 1 for every x outside [−0.4947, 1.6]; ≤ 0.95 for every x on [−0.35, 1.45].
    lo, hi = ex1.summary()["finite_k_range"]
    assert -0.5 + 0.01 / 1.9 <= lo <= -0.35
    assert 1.45 <= hi <= 1.6
    assert not np.isfinite(ex1.costs[[0, -1]]).any()


def test_example1_descent_sticks_at_a_spurious_minimum(ex1):
    plant, x0, Q, R = example1_plant()
    spurious = ex1.k_grid[ex1.minima][ex1.costs[ex1.minima] > 1.05 * ex1.c_star]

    def cost(k: np.ndarray) -> np.ndarray:
        return evaluate(plant, k[:, None, None], x0, EX1.T, Q, R).costs

    d = gradient_descent(
        cost, spurious, lr=EX1.lr, fd_eps=EX1.fd_eps, max_iters=300, step_tol=EX1.step_tol
    )
    stuck = d.converged & (cost(d.k) > 1.05 * ex1.c_star)
    assert stuck.any()


# --------------------------------------------------------------------------- Example 2


def test_example2_finite_set_is_disconnected(ex2):
    s = ex2.summary()
    assert s["n_finite_components"] >= 2
    # A component that does not touch the window is separate whatever lies outside it.
    assert ex2.n_enclosed_components >= 1 and ex2.n_components_lower_bound >= 2
    assert s["same_component"]
    assert math.isfinite(s["c_star"]) and s["c_star"] <= s["c_lin"]


def test_example2_island_is_ringed_by_gains_held_at_a_contracting_point(ex2):
    """The infinite-cost cells around an enclosed component converge, but not to 0."""
    lab = ex2.labels
    edge = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
    enclosed = [i for i in range(1, ex2.n_finite_components + 1) if i not in edge]
    island = lab == enclosed[0]
    ring = scipy.ndimage.binary_dilation(island, np.ones((3, 3)), iterations=2)
    ring &= ~np.isfinite(ex2.costs)
    assert ring.sum() > 0
    G1, G2 = np.meshgrid(ex2.k1, ex2.k2, indexing="ij")
    K = np.stack([G1[ring], G2[ring]], axis=1)[:, None, :]
    plant, x0, _, _ = example2_plant()
    x_a = state_at(plant, K, x0, 400)
    x_b = state_at(plant, K, x0, 401)
    assert np.linalg.norm(x_b - x_a, axis=1).max() < 1e-6  # at a fixed point
    near = np.linalg.norm(x_a[:, None, :] - EXAMPLE2_POINTS[None], axis=2).min(axis=1)
    assert near.max() < 1.0  # and it is one of the contracting points, far from 0


def test_example2_scaled_down_keeps_the_disconnection():
    cfg = dataclasses.replace(EX2, n_grid=100, refine=False)
    out = example2_scaling((0.5,), cfg)[0.5]
    assert out["n_components_lower_bound"] >= 2
    assert out["same_component"]


# --------------------------------------------------------------------------- output


def _strict(text: str) -> dict:
    def reject(name: str):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=reject)


def test_write_landscape_strict_json_and_figures(tmp_path: Path):
    s2, _ = write_landscape(
        2, tmp_path / "ex2", config=Example2Config(n_grid=40, refine=False), scales=()
    )
    assert set(s2) == {
        "k_lin",
        "k_star",
        "c_lin",
        "c_star",
        "n_finite_components",
        "same_component",
    }
    assert _strict((tmp_path / "ex2" / "summary.json").read_text()) == json.loads(json.dumps(s2))
    _strict((tmp_path / "ex2" / "details.json").read_text())
    for name in ("fig2_example2_finite_set.png", "fig5_example2_limit_state.png"):
        assert (tmp_path / "ex2" / name).stat().st_size > 0

    cfg1 = Example1Config(n_grid=801, T=200, n_starts=4, max_iters=100)
    s1, _ = write_landscape(1, tmp_path / "ex1", config=cfg1, lrs=())
    assert set(s1) == {
        "k_lin",
        "k_star",
        "c_lin",
        "c_star",
        "n_local_minima",
        "finite_k_range",
        "descent_from_k_lin_reaches_k_star",
        "descent_from_elsewhere_stuck",
    }
    _strict((tmp_path / "ex1" / "summary.json").read_text())
    _strict((tmp_path / "ex1" / "details.json").read_text())
    assert (tmp_path / "ex1" / "fig1_example1_cost.png").stat().st_size > 0
