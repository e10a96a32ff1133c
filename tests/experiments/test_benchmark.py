"""The leaderboard: the built-in search's numbers equal ``hybridpg pendulum``'s for the same
seeds and condition, exactly; samples to a target are resolved to the evaluation (checked
with an own plain-mujoco loop and scipy); conditions draw with common random numbers, keep
C(K) and the verdict noise-free and give K_lin and the model-informed methods the wrong
model."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from hybridpg_mj.conditions import (
    ConditionConfig,
    InitialConfig,
    evaluation_set,
    initial_of,
)
from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.experiments import benchmark, pendulum
from hybridpg_mj.experiments.protocol import build_config
from hybridpg_mj.plants import task
from hybridpg_mj.search import Problem

ROOT = Path(__file__).resolve().parents[2]


def _config(condition: str = "paper", **kw) -> benchmark.BenchmarkConfig:
    from hybridpg_mj.config import from_dict

    base = {"tasks": ["cartpole"], "methods": [{"name": "zo"}], "seeds": [0, 3],
            "runs": 1, "budget": 3 * 4800, "init_batch": 512, "condition": condition}
    return from_dict(benchmark.BenchmarkConfig, {**base, **kw})


@pytest.mark.parametrize("condition", [
    "paper", pytest.param("spread+noisy", marks=pytest.mark.slow)])  # slow: 15 s
def test_built_in_numbers_equal_the_pendulum_experiment(condition):
    pc = build_config(pendulum.SPEC, "default", [{
        "plant": "cartpole", "runs": 1, "seeds": [0, 3], "search": {"M": 3},
        "init_batch": 512, "task": {"condition": condition}}])
    pr = pendulum.run_pendulum(pc)
    ps = pendulum.summary(pr)
    br = benchmark.run_benchmark(_config(condition))
    t = br.tasks[0]
    assert (t.c_lin, t.c_star) == (ps["c_lin"], ps["c_star"])
    r = t.runs[0]
    np.testing.assert_array_equal(r.K_final, pr.search.K[:, -1])
    for mine, theirs in zip(r.cost, pr.search.cost, strict=True):
        np.testing.assert_array_equal(mine, theirs)
    rows = {row["start"]: row for row in benchmark.leaderboard(br)}
    for start, method in (("k_lin", "hybrid"), ("box", "model_free")):
        m = ps["methods"][method]
        assert rows[start]["stabilised_rate"] == m["stabilised_rate"]
        assert rows[start]["certified_rate"] == m["certified_rate"]
        assert rows[start]["samples_to_98pct"] == m["samples_to_98pct_median"]


@pytest.fixture(scope="module")
def audit():
    spec = importlib.util.spec_from_file_location("audit_for_benchmark",
                                                  ROOT / "runners" / "audit_verdict.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", [pytest.param("nelder-mead", marks=pytest.mark.slow),
                                  "nelder-mead-adaptive"])
def test_samples_to_98_are_the_evaluations_times_T(name, audit):
    """scipy's Nelder-Mead run here on an own plain mj_step cost (no project code): the
    evaluation at which its incumbent first reaches 98 % of the available improvement,
    times T, is the leaderboard's samples to 98 % exactly."""
    from scipy.optimize import minimize

    T, evaluations = 600, 80
    cfg = _config(tasks=["cartpole"], methods=[{"name": name}], seeds=[0], runs=1,
                  starts=["k_lin"], budget=evaluations * T)
    res = benchmark.run_benchmark(cfg)
    t = res.tasks[0]
    row = benchmark.leaderboard(res)[0]

    plant = audit.CartPole()
    seconds = T * plant.dt
    seen, incumbents = [], []  # (evaluation, K) at each strict improvement

    def f(k):
        if len(seen) == evaluations:
            raise StopIteration
        c = audit.own_cost(plant, k.reshape(1, 4), "mjstep", seconds=seconds)
        seen.append(c)
        if c < min(seen[:-1], default=np.inf):
            incumbents.append((len(seen), k.copy()))
        return c

    try:
        minimize(f, t.k_lin.ravel(), method="Nelder-Mead",
                 options={"adaptive": name.endswith("adaptive"), "maxfev": 10**12,
                          "maxiter": 10**12, "xatol": 1e-12, "fatol": 0.0})
    except StopIteration:
        pass
    gap = t.c_lin - t.c_star
    first = next(e for e, k in incumbents
                 if (t.c_lin - audit.own_cost(plant, k.reshape(1, 4), "mjstep")) >= 0.98 * gap)
    assert row["samples_to_98pct"] == first * T
    if name == "nelder-mead-adaptive":
        assert first * T == 44_400  # the figure, from the same start


def test_rollouts_share_draws_across_methods_and_the_evaluation_set_is_fixed(monkeypatch):
    """Common random numbers: run j's k-th rollout sees the same x0 and noise whatever the
    method and whichever methods ran before it in the same leaderboard (a baseline in
    threads, the batched search); every method and seed is judged on the same evaluation
    set."""
    seen: dict[str, list] = {}
    original, run_method = Problem.draws, benchmark.run_method
    current = [""]

    def record(self, run, rng, k, T):
        d = original(self, run, rng, k, T)
        if run == 0:
            seen.setdefault(current[0], []).append(d)
        return d

    def named(setup, spec, choice, config):
        current[0] = choice.name
        return run_method(setup, spec, choice, config)

    b = benchmark.run_benchmark(_config("spread+noisy", methods=[{"name": "random-search"}],
                                        seeds=[0], runs=1, starts=["k_lin"], budget=6000))
    monkeypatch.setattr(Problem, "draws", record)
    monkeypatch.setattr(benchmark, "run_method", named)
    names = ["nelder-mead", "random-search", "zo"]
    a = benchmark.run_benchmark(_config("spread+noisy", methods=[{"name": n} for n in names],
                                        seeds=[0], runs=1, starts=["k_lin"], budget=6000))

    def stream(name):
        return [np.concatenate([getattr(d, f) for d in seen[name]])
                for f in ("x0", "sensor", "process")]

    assert set(seen) == set(names)
    for name in names[1:]:
        for x, y in zip(stream(names[0]), stream(name), strict=True):
            k = min(len(x), len(y))
            assert k >= 4
            np.testing.assert_array_equal(x[:k], y[:k])
    x0 = stream("nelder-mead")[0]
    assert len(np.unique(x0, axis=0)) == len(x0)  # one fresh draw per rollout
    states = a.tasks[0].states
    np.testing.assert_array_equal(states, b.tasks[0].states)
    c = task("cartpole")
    initial = initial_of(ConditionConfig(name="s", initial=InitialConfig(kind="box")),
                         np.array(c.x0), np.array(c.spread))
    np.testing.assert_array_equal(states, evaluation_set(initial, 8))
    # and so a method's runs are those it makes alone
    for r, s in ((a.tasks[0].runs[1], b.tasks[0].runs[0]),):
        np.testing.assert_array_equal(r.K_final, s.K_final)


def test_noise_never_enters_c_or_the_verdict():
    quiet = benchmark.run_benchmark(_config("spread", methods=[{"name": "random-search"}],
                                            seeds=[0], runs=1, budget=6000))
    noisy = benchmark.run_benchmark(_config("spread+noisy", methods=[{"name": "random-search"}],
                                            seeds=[0], runs=1, budget=6000))
    q, n = quiet.tasks[0], noisy.tasks[0]
    assert (q.c_lin, q.c_star) == (n.c_lin, n.c_star)
    np.testing.assert_array_equal(q.k_lin, n.k_lin)
    # the noisy runs' final gains judged on the noise-free problem give their recorded costs
    plant = task("cartpole").build()
    A, B = linearize(plant)
    from hybridpg_mj.verdict import plant_local_model

    problem = Problem.shared(plant, np.eye(4), np.eye(1), n.states, 1,
                             plant_local_model(plant, A, B))
    K = n.runs[0].K_final
    judged = problem.judge(np.zeros(len(K), dtype=int), K)
    np.testing.assert_array_equal(judged.cost, n.runs[0].final_cost)
    assert list(judged.outcome) == list(n.runs[0].outcome)


def test_a_wrong_model_is_the_one_k_lin_and_the_model_informed_methods_get(monkeypatch):
    got = []
    original = benchmark.batched_runs

    def capture(spec, problem, *args):
        got.append(problem.linear_model)
        return original(spec, problem, *args)

    monkeypatch.setattr(benchmark, "batched_runs", capture)
    res = benchmark.run_benchmark(_config("spread+wrong", methods=[{"name": "zo-natural"}],
                                          seeds=[0], runs=1, budget=4800))
    card = task("cartpole")
    A, B = linearize(card.build(model_error=card.wrong))  # the card's wrong model, here
    k_wrong = lqr(A, B, np.eye(4), np.eye(1)).K
    t = res.tasks[0]
    np.testing.assert_array_equal(t.k_lin, k_wrong)
    assert t.model["kind"] == "wrong"
    (A_got, B_got), = got
    np.testing.assert_array_equal(A_got[0], A)
    np.testing.assert_array_equal(B_got[0], B)
    A_true, _ = linearize(card.build())
    assert not np.array_equal(A, A_true)


def test_a_task_with_little_to_gain_gets_a_notice():
    from hybridpg_mj.experiments import benchmark, pendulum
    from hybridpg_mj.experiments.protocol import MIN_AVAILABLE

    s = {"condition": {"name": "paper"},
         "tasks": {"a": {"available_improvement": 0.5 * MIN_AVAILABLE},
                   "b": {"available_improvement": MIN_AVAILABLE}}}
    [line] = benchmark.SPEC.result_notices(s)
    assert line.startswith("a under condition paper leaves 1 % ") and "condition=spread" in line
    s = {"plant": "m.xml", "condition": "spread", "available_improvement": 1.6e-6}
    [line] = pendulum.SPEC.result_notices(s)
    assert "m.xml under condition spread" in line and "task.condition.initial.spread" in line
    assert pendulum.SPEC.result_notices({**s, "available_improvement": 0.03}) == []


def test_repeats_under_the_paper_condition_give_the_same_reports_at_r_times_the_samples():
    """Under one x0 and no noise every rollout of a gain is the same, so a baseline whose
    evaluations average r rollouts makes the same moves, each charged r times."""
    res = benchmark.run_benchmark(_config(
        tasks=["cartpole-analytic"], seeds=[0], starts=["k_lin"], budget=40 * 600,
        methods=[{"name": "nelder-mead"},
                 {"name": "nelder-mead", "settings": {"repeats": 2}, "label": "nm2"}]))
    one, two = res.tasks[0].runs
    s1, s2 = one.samples[0], two.samples[0]
    assert len(s2) > 5 and s2[-1] <= 40 * 600
    matched = {int(s): c for s, c in zip(s1, one.cost[0], strict=True)}
    for s, c in zip(s2[:-1], two.cost[0][:-1], strict=True):  # the last: the final report
        assert matched[int(s) // 2] == c


def test_under_spread_the_spread_of_one_rollouts_cost_dwarfs_what_there_is_to_gain():
    """Why a search that compares single rollouts (or means of 8) ranks luck under
    ``spread``: on the cart-pole the sampled cost of K_lin varies over x0 ~ D by far more
    than the 4.9 % of C(K_lin) there is to gain (53 % and 19 % for a mean of 8 on 400
    draws), while the two-point estimator's ±U pairs share their x0."""
    from hybridpg_mj.config import from_dict

    cfg = from_dict(benchmark.BenchmarkConfig, {"tasks": ["cartpole"], "seeds": [0],
                                                "runs": 1, "condition": "spread",
                                                "starts": ["k_lin"]})
    setup = benchmark.prepare_task(cfg, "cartpole")
    d = setup.problem.draws(0, np.random.default_rng(0), 64, setup.T)
    K = np.repeat(setup.k_lin[None], 64, axis=0)
    c = setup.problem.rollouts(np.zeros(64, dtype=int), K, d.x0, setup.T, None).truncated
    available = 0.049
    assert c.std() / c.mean() > 5 * available
    assert c.std() / np.sqrt(8) / c.mean() > 2 * available


@pytest.mark.parametrize("card", sorted(__import__("hybridpg_mj.plants", fromlist=["TASKS"])
                                        .TASKS))
def test_the_built_in_search_gets_the_settings_hybridpg_pendulum_gives_it_on_every_card(card):
    """The leaderboard's zo is hybridpg pendulum's default search on the card (the card's
    documented settings included: gym-inverted-double-pendulum's eta and J), its horizon T
    the task's."""
    import dataclasses

    from hybridpg_mj.methods import load

    config = _config(tasks=[card])
    tc = benchmark.task_config(config, card)
    mine = benchmark.method_settings(load("zo"), benchmark.MethodChoice("zo"), 600, card)
    assert mine.T == 600 and mine.horizon_s is None
    theirs = dataclasses.replace(tc.search, T=600, horizon_s=None)
    assert mine == theirs


def test_a_methods_rows_do_not_depend_on_the_other_methods_of_its_unit():
    """The README's table joins two sweeps of one grid (leaderboard.toml and
    leaderboard_more.toml): a method's runs, and with a ``C*`` from the multistart its
    leaderboard rows, are the same alone as beside other methods, under a condition with
    common random numbers."""
    both = benchmark.summary(benchmark.run_benchmark(_config(
        "spread+noisy", tasks=["cartpole-analytic"], seeds=[1], budget=4 * 4800,
        methods=[{"name": "random-search"}, {"name": "zo"}])))
    alone = benchmark.summary(benchmark.run_benchmark(_config(
        "spread+noisy", tasks=["cartpole-analytic"], seeds=[1], budget=4 * 4800,
        methods=[{"name": "zo"}])))
    assert both["tasks"]["cartpole-analytic"]["k_star_start"] == "K_lin"
    assert [r for r in both["leaderboard"] if r["method"] == "zo"] == alone["leaderboard"]
    assert len(alone["leaderboard"]) == 2
