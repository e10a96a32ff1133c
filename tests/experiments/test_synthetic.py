"""The synthetic experiment (Section 4.1) and Theorem 1's constants: generator, batched
family plant, a quick run of both methods, and the theory quantities against closed forms."""

import dataclasses

import numpy as np
import pytest

from hybridpg_mj.experiments import synthetic as syn
from hybridpg_mj.experiments import theory as th
from hybridpg_mj.jsonio import dumps
from hybridpg_mj.plants.analytic import paper_synthetic_f
from hybridpg_mj.rollout import evaluate
from hybridpg_mj.search.reference import reference_optimum

ELLS = (0.01, 0.04)


@pytest.fixture(scope="module")
def systems():
    return syn.make_systems(np.array([0.005, 0.03, 0.08]), 6, seed=3)


@pytest.fixture(scope="module")
def quick():
    search = dataclasses.replace(syn.default_search(), M=120)
    cfg = syn.SyntheticConfig(preset="default", search=search, runs=3, seed=7, ells=ELLS)
    return cfg, syn.run_synthetic(cfg)


# ----------------------------------------------------------------------------- generator


def test_generator_matches_the_paper(systems):
    S = systems.size
    assert systems.A.shape == (S, 2, 2) and systems.B.shape == (S, 2, 2)
    assert systems.x0s.shape == (S, 2, 2)
    rho = np.abs(np.linalg.eigvals(systems.A)).max(axis=1)
    np.testing.assert_allclose(rho, 0.5, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(systems.x0s, axis=2), 2.0, rtol=1e-12)
    # a system per (ℓ, repeat): all different, and the same seed gives the same draws
    assert len({a.tobytes() for a in systems.A}) == S
    again = syn.make_systems(np.array([0.005, 0.03, 0.08]), 6, seed=3)
    np.testing.assert_array_equal(again.A, systems.A)
    np.testing.assert_array_equal(again.x0s, systems.x0s)
    common = syn.make_systems(np.array([0.01, 0.02]), 4, seed=3, common=True)
    np.testing.assert_array_equal(common.A[:4], common.A[4:])


def test_batched_family_rollout_equals_one_system_rollouts(systems):
    """One batch over mixed systems == each system alone (exactly), == SyntheticPlant (to
    rounding: its matmul may use BLAS/FMA), including rows that diverge mid-rollout."""
    fam = systems.family()
    Q, R = syn.weights()
    rows = np.repeat(np.arange(systems.size), 2)
    K = np.repeat(syn.lqr_gains(systems), 2, axis=0)
    K[1::2] += 3.0  # half the rollouts diverge, exercising the simulator's `rows` path
    x0 = systems.x0s.reshape(-1, 2)
    batch = evaluate(fam.select(rows), K, x0, 80, Q, R, trajectories=True)
    assert 0 < batch.diverged.sum() < len(rows)
    for b, s in enumerate(rows):
        one = evaluate(fam.select([s]), K[b], x0[b], 80, Q, R, trajectories=True)
        np.testing.assert_array_equal(one.X[0], batch.X[b])
        np.testing.assert_array_equal(one.truncated[0], batch.truncated[b])
        assert one.stabilised[0] == batch.stabilised[b]
        plain = evaluate(fam.member(s), K[b], x0[b], 80, Q, R, trajectories=True)
        assert plain.diverged[0] == batch.diverged[b]
        if not batch.diverged[b]:
            np.testing.assert_allclose(plain.X[0], batch.X[b], rtol=1e-12, atol=1e-14)


def test_reference_optima_match_scipy_and_are_stationary(systems):
    fam = systems.family()
    ids = np.array([1, 8, 13])
    sub = syn.Systems(systems.A[ids], systems.B[ids], systems.x0s[ids], systems.ell[ids],
                      systems.ell_index[ids], systems.repeat[ids])
    k_lin = syn.lqr_gains(sub)
    verdict = syn.SyntheticConfig().verdict
    model = syn.local_model(sub.family(), np.random.default_rng(0))
    opt = syn.reference_optima(syn.system_problem(sub, model, verdict), k_lin)
    assert np.all(opt.grad_norm < 1e-5) and np.all(opt.hessian_min > 0)
    full = syn.system_problem(systems, syn.local_model(fam, np.random.default_rng(0)), verdict)
    for k, s in enumerate(ids):
        with np.errstate(invalid="ignore"):  # its FD of two infinite costs is NaN (-> 0)
            ref = reference_optimum(
                lambda K, s=s: full.exact_cost(np.full(len(K), s), K), k_lin[k])
        assert opt.cost[k] <= ref.cost * (1 + 1e-9)
        np.testing.assert_allclose(opt.K[k], ref.K, atol=1e-4)


# ----------------------------------------------------------------------------- the run


def test_quick_run_hybrid_at_least_as_good_and_deterministic(quick):
    cfg, res = quick
    s = syn.summary(res)
    assert s["ells"] == list(ELLS)
    for h, m in zip(s["methods"]["hybrid"], s["methods"]["model_free"], strict=True):
        assert h["stabilised_rate"] >= m["stabilised_rate"]
    # per system, where both runs converged (98 % of the available improvement), the
    # hybrid is not below model-free by more than the 2 % tolerance of that convergence
    S = res.systems.size
    sc = syn.samples_to_converge(res)
    imp = syn.run_improvement(res)
    both = np.isfinite(sc[:S]) & np.isfinite(sc[S:])
    avail = syn.improvement(res.c_lin, res.c_ref)
    assert both.sum() >= S // 3
    slack = (1 - cfg.converge_fraction) * avail[both] + 1e-12
    assert np.all(imp[:S][both] >= imp[S:][both] - slack)
    # and it needs no more samples in the median over those systems
    assert np.median(sc[:S][both]) <= np.median(sc[S:][both])
    # the hybrid starts at K_lin: its C(K_0) is C(K_lin); model-free starts at 0
    np.testing.assert_array_equal(res.search.cost[:S, 0], res.c_lin)
    np.testing.assert_array_equal(res.search.K[S:, 0], 0.0)
    assert np.all(np.isfinite(res.c_ref))
    text = dumps(s)  # strict JSON
    again = syn.run_synthetic(cfg)
    assert dumps(syn.summary(again)) == text
    assert len(syn.run_records(res)) == 2 * S


def test_a_run_does_not_depend_on_the_batch_it_is_in(quick):
    """System (ℓ_i, k) and its runs are keyed by (i, k) alone and the family plant is
    elementwise per row: with fewer systems per ℓ, the shared runs are bit-identical."""
    cfg, res = quick
    small = syn.run_synthetic(dataclasses.replace(cfg, runs=2))
    S, s = res.systems.size, small.systems.size
    keep = np.flatnonzero(res.systems.repeat < 2)
    np.testing.assert_array_equal(small.systems.A, res.systems.A[keep])
    runs = np.concatenate([keep, S + keep])
    np.testing.assert_array_equal(small.search.cost, res.search.cost[runs])
    np.testing.assert_array_equal(small.search.K, res.search.K[runs])
    np.testing.assert_array_equal(small.optima.K, res.optima.K[keep])
    assert len(small.methods) == 2 * s


def test_samples_to_converge_follows_its_definition(quick):
    cfg, res = quick
    sc = syn.samples_to_converge(res)
    sr = res.search
    for r in range(len(sc)):
        s = res.run_system[r]
        gap = res.c_lin[s] - res.c_ref[s]
        reached = res.c_lin[s] - sr.cost[r] >= cfg.converge_fraction * gap
        if not np.isfinite(res.c_lin[s]):
            assert np.isnan(sc[r])
        elif np.isfinite(sc[r]):
            m = int(np.flatnonzero(sr.samples[r] == sc[r])[0])
            assert reached[m] and not reached[:m].any() and sr.stabilised[r]
        else:
            assert not reached.any() or not sr.stabilised[r]


def test_improvement_conventions():
    imp = syn.improvement(np.array([10.0, 10.0, np.inf, np.inf]),
                          np.array([9.0, np.inf, 5.0, np.inf]))
    np.testing.assert_allclose(imp[:1], [0.1])
    assert imp[1] == -np.inf and imp[2] == 1.0 and imp[3] == -np.inf


def test_write_figures(quick, tmp_path):
    from hybridpg_mj.report.synthetic import write_figures

    _, res = quick
    paths = write_figures(syn.summary(res), tmp_path)
    assert [p.name for p in paths] == ["fig3a_improvement_vs_ell.png",
                                       "fig3a_improvement_vs_ell.pdf",
                                       "fig3b_samples_vs_ell.png", "fig3b_samples_vs_ell.pdf"]
    assert all(p.stat().st_size > 10_000 for p in paths)


# ----------------------------------------------------------------------------- theory


def test_sigma_and_sigma_x_closed_forms():
    """B = I, Q = 2I, R = I: the cost is rescaled by 1/2, σ = (1 + 2)/2.  Two states of norm
    2 at angle θ: E x0 x0ᵀ has eigenvalues 2 (1 ± |cos θ|)."""
    A = np.diag([0.5, -0.3])
    theta = 0.7
    x0s = 2 * np.array([[1.0, 0.0], [np.cos(theta), np.sin(theta)]])
    c = th.assumption_constants(A, np.eye(2), 2 * np.eye(2), np.eye(2), x0s)
    assert c.cost_scale == 0.5
    np.testing.assert_allclose(c.sigma, 1.5, rtol=1e-12)
    np.testing.assert_allclose(c.sigma_x, 2 * (1 - abs(np.cos(theta))), rtol=1e-12)
    assert c.D0 == pytest.approx(2.0)
    # a diagonal closed loop is normal: ‖Φ^t‖ = ρ(Φ)^t, so c_lin = 1 for every ρ_lin
    assert c.c_lin == pytest.approx(1.0)
    assert c.spectral_radius_lin < c.rho_lin < 1
    assert c.Gamma == max(1.0, 0.5, np.linalg.norm(c.K_lin, 2))
    # ordering of the bounds: ℓ' (extra c_0³ D_0) and the appendix's explicit constants
    assert c.theorem.ell_prime < c.theorem.ell
    assert c.appendix.ell < c.theorem.ell and c.appendix.ell_prime < c.theorem.ell_prime


def test_decay_fit_bounds_every_power():
    Phi = np.array([[0.5, 3.0], [0.0, 0.4]])  # non-normal: transient growth
    fit = th.decay_fit(Phi, 0.6)
    assert fit.c > 1
    P = np.eye(2)
    for t in range(300):
        assert np.linalg.norm(P, 2) <= fit.c * 0.6**t * (1 + 1e-12)
        P = P @ Phi
    with pytest.raises(ValueError):
        th.decay_fit(Phi, 0.45)


def test_lipschitz_estimates_against_derivatives():
    ell, ellp = th.lipschitz_estimates(lambda X: 0.3 * X, 2, 2.0)
    assert ell == pytest.approx(0.3) and ellp == pytest.approx(0.0, abs=1e-6)
    s = np.linspace(-2, 2, 400_001)
    d = 1 - 0.9 * np.sin(s)
    g1 = (d + 0.9 * s * np.cos(s)) / d**2
    g2 = np.gradient(g1, s)
    ell, ellp = th.lipschitz_estimates(paper_synthetic_f(0.02), 2, 2.0)
    assert ell == pytest.approx(0.02 * np.abs(g1).max(), rel=1e-3)
    assert ellp == pytest.approx(0.02 * np.abs(g2).max(), rel=1e-2)


def test_lemma2_trajectory_bound_holds_below_the_stability_bound(rng):
    """Lemma 2 / Theorem 1(a): with ℓ ≤ (1 − ρ_0) / (4 c_0), every trajectory of K_lin obeys
    ‖x_t‖ ≤ 2 c_0 ((1 + ρ_0)/2)^t ‖x_0‖ (f = ℓ tanh is globally ℓ-Lipschitz)."""
    systems = syn.make_systems(np.array([0.0]), 5, seed=11)
    Q, R = syn.weights()
    for A, B, x0s in zip(systems.A, systems.B, systems.x0s, strict=True):
        c = th.assumption_constants(A, B, Q, R, x0s)
        ell = c.stability_ell
        Phi = A - B @ c.K_lin
        X = rng.standard_normal((64, 2)) * 3
        n0 = np.linalg.norm(X, axis=1)
        rho = (1 + c.rho0) / 2
        for t in range(200):
            assert np.all(np.linalg.norm(X, axis=1) <= 2 * c.c0 * rho**t * n0 * (1 + 1e-9))
            X = X @ Phi.T + ell * np.tanh(X)


def test_empirical_threshold_is_above_the_theorem():
    """The theorem is sufficient: the measured threshold can only be at or above it."""
    search = dataclasses.replace(th.threshold_search(), M=30)
    cfg = th.ThresholdConfig(systems=4, ells=(0.005, 0.02, 0.4), search=search)
    res = th.empirical_threshold(cfg)
    assert res.success_rate[0] == 1.0
    assert res.empirical >= 0.005
    assert res.ratio("theorem") >= 1  # measured: ~1e21
    assert res.theoretical("theorem") < res.theoretical("stability")
    dumps(th.threshold_summary(res))
