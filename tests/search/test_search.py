"""Estimators against closed forms; the search's determinism and batch independence."""

import numpy as np
import pytest

from hybridpg_mj.plants import SyntheticPlant
from hybridpg_mj.search import Problem, SearchConfig, policy_search
from hybridpg_mj.search import estimators as est
from hybridpg_mj.search.steps import STEP_RULES
from hybridpg_mj.verdict import VerdictConfig, plant_local_model


def test_sphere_directions_have_radius_r_and_orthogonal_frames_are_orthogonal(rng):
    U = est.sphere_directions(rng, 5, (2, 3), 0.3, orthogonal=False)
    np.testing.assert_allclose(np.linalg.norm(U.reshape(5, -1), axis=1), 0.3)
    V = est.sphere_directions(rng, 6, (2, 3), 0.3, orthogonal=True).reshape(6, -1)
    np.testing.assert_allclose(V @ V.T, 0.09 * np.eye(6), atol=1e-12)
    with pytest.raises(ValueError):
        est.sphere_directions(rng, 7, (2, 3), 0.3, orthogonal=True)


def _quadratic(rng, d=6):
    H = rng.standard_normal((d, d))
    H = H @ H.T + d * np.eye(d)
    b = rng.standard_normal(d)
    return (lambda k: 0.5 * np.einsum("...i,ij,...j->...", k, H, k) + k @ b + 3.0), H, b


def test_one_point_estimator_is_unbiased_on_a_quadratic(rng):
    """For a quadratic, C_r's gradient is the true gradient: the mean of (d/r²) C(K+U) U
    over many U matches it within 4 standard errors."""
    C, H, b = _quadratic(rng)
    d, r, N = 6, 0.5, 200_000
    k = rng.standard_normal(d)
    U = est.sphere_directions(rng, N, (1, d), r, orthogonal=False)[:, 0]
    samples = (d / r**2) * C(k + U)[:, None] * U
    mean, se = samples.mean(axis=0), samples.std(axis=0) / np.sqrt(N)
    grad = H @ k + b
    assert np.all(np.abs(mean - grad) < 4 * se + 1e-12)
    np.testing.assert_allclose(est.one_point(U[:, None], C(k + U), r)[0], mean, rtol=1e-10)


def test_two_point_estimator_is_unbiased_and_exact_with_a_full_frame(rng):
    C, H, b = _quadratic(rng)
    d, r, N = 6, 0.5, 100_000
    k = rng.standard_normal(d)
    grad = H @ k + b
    U = est.sphere_directions(rng, N, (1, d), r, orthogonal=False)
    g = est.two_point(U, C(k + U[:, 0]), C(k - U[:, 0]), r)[0]
    samples = (d / (2 * r**2)) * (C(k + U[:, 0]) - C(k - U[:, 0]))[:, None] * U[:, 0]
    se = samples.std(axis=0) / np.sqrt(N)
    assert np.all(np.abs(g - grad) < 4 * se)
    # on a quadratic the central difference is exact: a full orthogonal frame gives ∇C
    F = est.sphere_directions(rng, d, (1, d), r, orthogonal=True)
    np.testing.assert_allclose(est.two_point(F, C(k + F[:, 0]), C(k - F[:, 0]), r)[0], grad,
                               rtol=1e-9)


def test_ars_guards_a_flat_patch():
    U = np.ones((3, 1, 2)) * 0.1
    g = est.ars(U, np.ones(3), np.ones(3), 0.1, top=2)
    np.testing.assert_array_equal(g, np.zeros((1, 2)))


def _linear_problem(runs):
    A = np.array([[1.1, 0.2], [0.0, 0.9]])
    B = np.array([[1.0], [0.5]])
    plant = SyntheticPlant(A, B)
    model = plant_local_model(plant, A, B, np.random.default_rng(0))
    return Problem.shared(plant, np.eye(2), np.eye(1), np.array([[1.0, -1.0], [0.5, 1.0]]),
                          runs, model, verdict=VerdictConfig(60.0, 240.0, 60.0))


@pytest.mark.parametrize("estimator", ["two_point", "ars"])
def test_search_descends_on_a_linear_plant_and_counts_samples(estimator):
    cfg = SearchConfig(estimator=estimator, step="normalized", eta=0.02, r=0.01, J=2, T=60,
                       M=30)
    prob = _linear_problem(3)
    K0 = np.tile(np.array([[[0.9, 0.6]]]), (3, 1, 1))
    res = policy_search(prob, K0, cfg, [np.random.default_rng(i) for i in range(3)])
    assert res.stabilised.all()
    assert np.all(res.cost[:, -1] < res.cost[:, 0])
    per = cfg.rollouts_per_iteration * cfg.T
    np.testing.assert_array_equal(res.samples[:, -1], cfg.M * per)
    np.testing.assert_array_equal(res.samples[:, 1], per)


@pytest.mark.parametrize("estimator, step",
                         [(e, "normalized") for e in est.ESTIMATORS]
                         + [("two_point", r) for r in STEP_RULES if r != "normalized"])
def test_every_registered_estimator_and_step_rule_runs_counts_and_repeats(estimator, step):
    """Each entry of the registries (a new one is covered without editing this test): the
    search counts its rollouts per iteration (``J`` or ``2 J`` of ``T`` steps), keeps a
    stable start stable on a linear plant, and gives the same numbers twice."""
    cfg = SearchConfig(estimator=estimator, step=step, eta=0.002, r=0.01, J=2, T=60, M=4)
    A, B = np.array([[1.1, 0.2], [0.0, 0.9]]), np.array([[1.0], [0.5]])
    K0 = np.tile(np.array([[[0.9, 0.6]]]), (2, 1, 1))

    def run():
        prob = _linear_problem(2)
        prob = Problem.shared(prob.plant_for(prob.systems[:1]), prob.Q, prob.R, prob.x0s[0],
                              2, prob.model, verdict=prob.verdict,
                              linear_model=(A[None], B[None]))
        return policy_search(prob, K0, cfg, [np.random.default_rng(i) for i in range(2)])

    a, b = run(), run()
    per = est.ESTIMATORS[estimator].rollouts(cfg.J) * cfg.T
    assert cfg.rollouts_per_iteration * cfg.T == per
    counted = np.tile(per * np.arange(1, cfg.M + 1), (2, 1))
    np.testing.assert_array_equal(a.samples[:, 1:], counted)
    assert a.stabilised.all() and np.isfinite(a.cost).all()
    np.testing.assert_array_equal(a.K, b.K)


def test_same_seed_same_result_and_runs_do_not_depend_on_batch_mates():
    cfg = SearchConfig(estimator="two_point", step="fixed", eta=0.002, r=0.01, J=2, T=60, M=15)
    K0 = np.tile(np.array([[[0.9, 0.6]]]), (3, 1, 1))
    K0[2] *= 1.1
    a = policy_search(_linear_problem(3), K0, cfg, [np.random.default_rng(i) for i in range(3)])
    b = policy_search(_linear_problem(3), K0, cfg, [np.random.default_rng(i) for i in range(3)])
    np.testing.assert_array_equal(a.K, b.K)
    np.testing.assert_array_equal(a.cost, b.cost)
    alone = policy_search(_linear_problem(1), K0[2:], cfg, [np.random.default_rng(2)])
    np.testing.assert_array_equal(alone.K[0], a.K[2])


def test_a_run_that_leaves_the_stabilising_set_fails_and_stops():
    cfg = SearchConfig(estimator="one_point", eta=0.01, r=0.001, J=3, T=60, M=5)
    K0 = np.tile(np.array([[[0.9, 0.6]]]), (2, 1, 1))
    res = policy_search(_linear_problem(2), K0, cfg, [np.random.default_rng(i) for i in range(2)])
    # the paper's one-point step, (d/r²)·C·U·η ~ 1e2·C, throws K far out at once
    assert np.all(res.failed_at == 1) and not res.stabilised.any()
    assert np.all(np.isinf(res.cost[:, 1:]))
    np.testing.assert_array_equal(res.samples[:, 1:], 3 * 60)


def test_callback_sees_every_iteration():
    seen = []
    cfg = SearchConfig(estimator="two_point", step="fixed", eta=0.002, r=0.01, J=1, T=60, M=4)
    K0 = np.array([[[0.9, 0.6]]])
    policy_search(_linear_problem(1), K0, cfg, [np.random.default_rng(0)], seen.append)
    assert [it.m for it in seen] == [0, 1, 2, 3, 4]
    assert seen[0].active[0] and seen[-1].samples[0] == 4 * 2 * 60


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="estimator"):
        SearchConfig(estimator="nope").validate()
    with pytest.raises(ValueError, match="eta"):
        SearchConfig(eta=0).validate()


def test_best_known_restarts_bfgs_from_a_better_gain_and_keeps_the_lower():
    from hybridpg_mj.search.reference import best_known, reference_optimum

    # a double well in k[0,0] (local minimum near +1, cost ~0.5; global near -1, ~0), a
    # parabola in k[0,1]
    def cost(K):
        a, b = K[:, 0, 0], K[:, 0, 1]
        return (a * a - 1) ** 2 + 0.25 * (a + 1) ** 2 / (1 + a * a) + b * b

    local = reference_optimum(cost, np.array([[1.2, 0.3]]))
    assert local.K[0, 0] > 0 and local.start == "K_lin"
    worse = best_known(cost, local, np.array([[[1.5, 1.0]]]), cost(np.array([[[1.5, 1.0]]])))
    assert worse is local  # nothing beat K*: no restart
    cand = np.array([[[1.5, 1.0]], [[-0.9, 0.2]]])
    found = best_known(cost, local, cand, cost(cand))
    assert found.K[0, 0] < 0 and found.cost < local.cost - 0.1
    assert found.start.endswith(" 1") and abs(found.K[0, 1]) < 1e-4


def test_multistart_keeps_the_lowest_minimum_over_scaled_starts():
    from hybridpg_mj.search.reference import multistart

    def smooth(K):  # the double well above; no finite cost beyond |a| > 3
        a, b = K[:, 0, 0], K[:, 0, 1]
        c = (a * a - 1) ** 2 + 0.25 * (a + 1) ** 2 / (1 + a * a) + b * b
        return np.where(np.abs(a) > 3, np.inf, c)

    def kinked(K):  # a lopsided kink at a = 1 (value 0.5), a smooth minimum at a = -1 (0)
        a, b = K[:, 0, 0], K[:, 0, 1]
        v = np.where(a > 1, 1.5 * (a - 1), 0.5 * (1 - a)) + 0.5
        return np.minimum(v, (a + 1) ** 2) + b * b

    K0 = np.array([[1.2, 0.3]])
    local = multistart(smooth, K0, (1.0, 3.0, -0.8))  # BFGS converged: no other start
    assert local.K[0, 0] > 0 and local.converged and local.start == "K_lin"
    both = multistart(smooth, K0, (1.0, 3.0, -0.8), always=True)  # 3.0: infinite, skipped
    assert both.K[0, 0] < 0 and both.start == "-0.8 K_lin"
    first = multistart(kinked, K0, (1.0,))
    assert not first.converged and first.K[0, 0] > 0  # stuck at the kink
    scouted = multistart(kinked, K0, (1.0, -0.8))
    assert scouted.start == "-0.8 K_lin" and scouted.cost < 1e-6


def test_horizon_in_seconds_gives_the_steps_of_the_plant():
    """``search.horizon_s`` = 30 s is the default preset's T = 600 on the cart-pole's 0.05 s
    step, 3000 steps at 0.01 s; a horizon shorter than one step is refused."""
    from hybridpg_mj.experiments.task import default_search

    preset = default_search()
    cfg = SearchConfig(horizon_s=30.0)
    assert cfg.for_step(0.05).T == preset.T == 600
    assert cfg.for_step(0.01).T == 3000 and SearchConfig(T=77).for_step(0.01).T == 77
    with pytest.raises(ValueError, match="shorter than one step"):
        SearchConfig(horizon_s=0.001).for_step(0.05)
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="horizon_s"):
            SearchConfig(horizon_s=bad).validate()


@pytest.mark.parametrize("field, value", [("eta", float("inf")), ("r", float("inf")),
                                          ("gn_step", float("inf")), ("beta", float("nan")),
                                          ("beta", 5.0), ("adam_betas", (2.0, 3.0)),
                                          ("max_step", float("inf"))])
def test_non_finite_and_out_of_range_search_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        SearchConfig(**{field: value}).validate()
