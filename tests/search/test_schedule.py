"""The shared batch: jobs advanced together give the numbers each gives alone, and the policy
search run ahead of its verdicts gives the numbers of one that waits for them (exactly)."""

import numpy as np
import pytest

from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants import make_plant
from hybridpg_mj.rollout import ClosedLoop, Criterion, Scheduler, evaluate
from hybridpg_mj.search import Problem, SearchConfig, estimators, policy_search
from hybridpg_mj.verdict import judge, judge_job, plant_local_model

X0 = np.array([0.3, 0.3, 0.1, 0.1])


@pytest.fixture(scope="module")
def setup():
    plant = make_plant("cartpole")
    A, B = linearize(plant)
    Q, R = np.eye(4), np.eye(1)
    K = lqr(A, B, Q, R).K
    return plant, Q, R, K, plant_local_model(plant, A, B)


def test_a_split_run_adds_what_one_run_adds(setup):
    plant, Q, R, K, _ = setup
    gains = K[None] * np.array([1.0, 1.3, 0.7])[:, None, None]
    one = ClosedLoop(plant, gains, X0, Q, R, threads=1)
    one.run(300)
    two = ClosedLoop(plant, gains, X0, Q, R, threads=1)
    two.run(120, final_term=False)
    two.run(180)
    np.testing.assert_array_equal(one.cost, two.cost)
    np.testing.assert_array_equal(one.x, two.x)


def test_the_loop_counts_its_simulator_calls_and_rows(setup):
    """``calls`` and ``simulated`` equal what a counting wrapper of the simulator's
    ``step_rows`` sees, for a subset of rows and after a row diverged (and stopped being
    stepped); the inputs it is given are those of the stepped rows only."""
    from hybridpg_mj.plants import native

    plant, Q, R, K, _ = setup
    gains = K[None] * np.array([1.0, -3.0, 0.7])[:, None, None]  # -3 K_lin diverges
    with native.numpy_loop():  # the loop that calls step_rows once per step
        counted = _counted_loop(plant, gains, Q, R)
    inside = ClosedLoop(plant, gains, X0, Q, R, threads=1, bound=1e2)  # MuJoCo's own loop
    inside.run(50, np.array([True, False, True]))
    inside.run(400)
    assert (inside.calls, inside.simulated) == (counted.calls, counted.simulated)
    np.testing.assert_array_equal(inside.t, counted.t)


def _counted_loop(plant, gains, Q, R) -> ClosedLoop:
    loop = ClosedLoop(plant, gains, X0, Q, R, threads=1, bound=1e2)
    seen = {"calls": 0, "rows": 0}
    step = loop.sim.step_rows

    def counting(U, rows):
        seen["calls"] += 1
        seen["rows"] += loop.b if rows is None else len(rows)
        assert len(U) == seen["rows"] - before[0]  # the inputs of the stepped rows only
        before[0] = seen["rows"]
        step(U, rows)

    before = [0]
    loop.sim.step_rows = counting
    loop.run(50, np.array([True, False, True]))
    loop.run(400)
    assert loop.diverged[1] and not loop.diverged[[0, 2]].any()
    assert (loop.calls, loop.simulated) == (seen["calls"], seen["rows"])
    assert loop.calls == 450 and loop.simulated < 2 * 50 + 3 * 400
    return loop


def test_jobs_sharing_a_reused_batch_equal_each_alone(setup):
    """Rollouts and verdicts of different lengths, in rows that earlier jobs used, give
    exactly what :func:`evaluate` and :func:`judge` give in loops of their own."""
    plant, Q, R, K, model = setup
    rng = np.random.default_rng(3)
    gains = K[None] * np.exp(0.4 * rng.standard_normal((6, 1, 4)))
    x0 = X0 * (1 + 0.5 * rng.standard_normal((6, 4)))
    loop = ClosedLoop.empty(plant, 16, Q, R, threads=1)
    engine = Scheduler(loop)
    problem = Problem.shared(plant, Q, R, X0, 1, model, threads=1)
    got: dict[str, object] = {}

    def rollout(name, rows, k):
        engine.submit(problem.rollouts_job(loop, rows, gains[k], x0[k], 400),
                      lambda C: got.__setitem__(name, C))

    def verdict(name, rows, k):
        engine.submit(judge_job(loop, rows, model, np.zeros(len(k), dtype=int), gains[k],
                                problem.verdict, x0[k]), lambda j: got.__setitem__(name, j))

    rollout("warm", np.arange(6), np.arange(6))  # dirties rows 0-5 first
    while engine.busy:
        engine.tick()
    verdict("v", np.array([2, 9, 4]), np.array([0, 1, 5]))
    rollout("r", np.array([0, 15, 7, 3]), np.array([2, 3, 4, 0]))
    ticks = 0
    while engine.busy:
        ticks += 1
        engine.tick()
        if ticks == 3:  # a job started while others are halfway
            rollout("late", np.array([0, 1]), np.array([5, 1]))
    alone = evaluate(plant, gains[[2, 3, 4, 0]], x0[[2, 3, 4, 0]], 400, Q, R, threads=1)
    np.testing.assert_array_equal(got["r"], alone.truncated)
    late = evaluate(plant, gains[[5, 1]], x0[[5, 1]], 400, Q, R, threads=1)
    np.testing.assert_array_equal(got["late"], late.truncated)
    mine = got["v"]
    ref = judge(plant, model, np.zeros(3, dtype=int), gains[[0, 1, 5]], x0[[0, 1, 5]], Q, R,
                problem.verdict, threads=1)
    for field in ("outcome", "cost", "truncated", "rho", "decided_s", "samples", "ratio"):
        np.testing.assert_array_equal(getattr(mine, field), getattr(ref, field))
    assert not loop.alive.any()  # every job freed its rows


def _search(setup, depth, cfg):
    plant, Q, R, K, model = setup
    runs = 12
    problem = Problem.shared(plant, Q, R, X0, runs, model, threads=1)
    K0 = K[None] * np.exp(0.5 * np.random.default_rng(2).standard_normal((runs, 1, 4)))
    seen = []
    res = policy_search(problem, K0, cfg, [np.random.default_rng(i) for i in range(runs)],
                        seen.append, depth=depth)
    return problem, K0, res, seen


MOMENTUM = SearchConfig(estimator="two_point", step="momentum", eta=0.003, r=0.01, J=2, T=200,
                        M=12, max_step=0.5)
WIDE = SearchConfig(estimator="two_point", step="fixed", eta=0.002, r=0.5, J=2, T=200, M=8)


@pytest.mark.parametrize("cfg", [MOMENTUM, WIDE], ids=["momentum", "wide-radius"])
def test_searching_ahead_of_the_verdicts_changes_no_number(setup, cfg):
    """depth = 1 waits for every verdict before the next rollouts; deeper runs ahead and
    rolls back the runs found failed.  The runs fail at several iterations and in every way
    (checked), and every array, failure and callback is the same."""
    _, _, ref, seen_ref = _search(setup, 1, cfg)
    assert len({f.split(" ")[0] for f in ref.failure if f}) >= 2  # K_0 ..., K_3 ... or a rollout
    counted = ref.samples[:, -1].sum() + ref.eval_samples.sum()
    if "a perturbed rollout diverged" not in ref.failure:  # else it was cut short, counted whole
        assert ref.simulated == counted  # waiting for every verdict: no work is discarded
    for depth in (2, None):
        _, _, res, seen = _search(setup, depth, cfg)
        for field in ("K", "cost", "outcome", "rho", "ratio", "grad_norm", "samples",
                      "eval_samples", "failed_at"):
            np.testing.assert_array_equal(getattr(res, field), getattr(ref, field), field)
        assert res.failure == ref.failure
        assert res.simulated >= ref.simulated  # the work of runs found failed later
        assert [s.m for s in seen] == list(range(cfg.M + 1))
        for a, b in zip(seen, seen_ref, strict=True):
            np.testing.assert_array_equal(a.K, b.K)
            np.testing.assert_array_equal(a.cost, b.cost)
            np.testing.assert_array_equal(a.active, b.active)


def test_the_shared_batch_search_equals_a_plain_loop(setup):
    """Our own plain loop, one loop per call: every judged iterate's verdict is ``judge`` of
    it alone, and the first step is the two-point estimate from ``evaluate`` alone."""
    problem, K0, res, _ = _search(setup, None, MOMENTUM)
    plant, Q, R, _, model = setup
    cfg = MOMENTUM
    assert ((res.failed_at > 2) & (res.failed_at < cfg.M)).any()
    for m in range(cfg.M + 1):
        judged = [i for i, (at, why) in enumerate(zip(res.failed_at, res.failure, strict=True))
                  if at < 0 or at > m or (at == m and why.startswith(f"K_{m} ")
                                          and not why.endswith("not finite"))]
        j = judge(plant, model, np.zeros(len(judged), dtype=int), res.K[judged, m], X0, Q, R,
                  problem.verdict, threads=1)
        np.testing.assert_array_equal(j.cost, res.cost[judged, m])
        np.testing.assert_array_equal(j.outcome, res.outcome[judged, m])
    for i in np.flatnonzero(res.failed_at != 0):
        rng = np.random.default_rng(i)
        U = estimators.sphere_directions(rng, cfg.J, (1, 4), cfg.r, cfg.orthogonal)
        x0 = np.tile(problem.sample_x0(i, rng, cfg.J), (2, 1))
        C = evaluate(plant, np.concatenate([K0[i] + U, K0[i] - U]), x0, cfg.T, Q, R,
                     threads=1, criterion=Criterion(bound=problem.verdict.bound)).truncated
        g = estimators.two_point(U, C[: cfg.J], C[cfg.J:], cfg.r)
        assert float(np.linalg.norm(g)) == res.grad_norm[i, 1]


def test_a_run_at_a_linearly_unstable_gain_does_no_work_ahead(setup):
    """``ρ(A − B K) ≥ 1`` fails the verdict whatever the simulation shows, so such a run does
    not roll out ahead of it: with the other runs never failing, nothing is discarded."""
    plant, Q, R, K, model = setup
    problem = Problem.shared(plant, Q, R, X0, 6, model, threads=1)
    K0 = np.concatenate([np.repeat(K[None], 3, axis=0), np.zeros((3, 1, 4))])
    cfg = SearchConfig(estimator="two_point", step="fixed", eta=1e-4, r=0.01, J=2, T=200, M=6)
    res = policy_search(problem, K0, cfg, [np.random.default_rng(i) for i in range(6)])
    assert res.failure[:3] == [""] * 3
    assert all(f.startswith("K_0 ") for f in res.failure[3:])  # unstable (or diverged)
    assert (res.rho[3:, 0] >= 1).all() and (res.samples[3:, -1] == 0).all()
    assert res.simulated == res.samples[:, -1].sum() + res.eval_samples.sum()
