"""Methods as plug-ins: the registry, the sample accounting of every protocol method
(counted here at the engine, independently of the oracle), batching that changes no
number, a method from outside the package through the command line, and methods that
break the protocol failing their own runs only."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from hybridpg_mj import methods
from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.methods import runs
from hybridpg_mj.methods.lockstep import run_lockstep
from hybridpg_mj.methods.protocol import MethodSpec, Oracle
from hybridpg_mj.plants import task
from hybridpg_mj.search import Problem
from hybridpg_mj.verdict import plant_local_model

PROTOCOL = [n for n in methods.BUILT_IN if methods.load(n).solve is not None
            and methods.load(n).batched is None and not methods.load(n).uses_env
            and methods.load(n).available()]
"""Every built-in method that runs through the oracle's costs (not its environment)."""


def test_registry_lists_every_built_in_method():
    reg = methods.registry()
    assert set(methods.BUILT_IN) <= set(reg)
    for name in methods.BUILT_IN:
        spec = methods.load(name)
        assert isinstance(spec, MethodSpec) and spec.name == name
        spec.settings()  # the default settings validate
    assert {"zo", "zo-natural"} <= {n for n in reg if methods.load(n).batched is not None}


def test_unknown_method_is_one_line_exit_2(tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "hybridpg_mj", "benchmark", "--preset", "quick",
                        "--set", 'methods=[{"name": "nope"}]', "--out", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert p.stderr.strip().count("\n") == 0 and "unknown method 'nope'" in p.stderr
    assert not out.exists()


@pytest.fixture(scope="module")
def cartpole():
    plant = task("cartpole-analytic").build()
    A, B = linearize(plant)
    Q, R = np.eye(4), np.eye(1)
    K = lqr(A, B, Q, R).K
    model = plant_local_model(plant, A, B)
    x0 = np.array([0.8, 0.8, 0.2, 0.2])
    return plant, Q, R, x0, K, model


def _problem(cartpole, runs):
    plant, Q, R, x0, K, model = cartpole
    return Problem.shared(plant, Q, R, x0, runs, model, threads=1)


@pytest.mark.parametrize("name", PROTOCOL)
def test_samples_equal_the_transitions_asked_of_the_engine(name, cartpole, monkeypatch):
    problem = _problem(cartpole, 3)
    asked = []
    rollouts = Problem.rollouts

    def counting(self, runs, K, x0, T, noise=None):
        asked.append(len(K) * T)  # what the engine is asked for, counted here
        return rollouts(self, runs, K, x0, T, noise)

    monkeypatch.setattr(Problem, "rollouts", counting)
    spec = methods.load(name)
    K0 = np.repeat(cartpole[4][None], 3, axis=0)
    rngs = [np.random.default_rng(i) for i in range(3)]
    # NGOpt picks its MetaModel below ~700 evaluations, broken under numpy 2.4 (nevergrad
    # #1612): give it a budget where it picks CMA-ES
    budget = (800 if name == "ngopt" else 40) * 100
    streams = [np.random.default_rng(10 + i) for i in range(3)]
    res = runs.protocol_runs(spec, problem, K0, budget, spec.settings(), rngs, 100,
                             "cartpole-analytic", streams)
    assert res.error == ["", "", ""]
    assert int(res.used.sum()) == sum(asked)
    assert np.all(res.used <= budget) and np.all(res.used > budget - 16 * 100)
    for s in res.samples:
        assert s[0] == 0 and np.all(np.diff(s) >= 0) and s[-1] <= budget


def test_lockstep_batches_change_no_number(cartpole):
    problem = _problem(cartpole, 3)
    spec = methods.load("nelder-mead")
    K0 = cartpole[4][None] * np.array([1.0, 0.8, 1.3])[:, None, None]

    def go(i):
        def job(evaluate):
            seen = []
            o = Oracle(evaluate, lambda k: np.repeat(cartpole[3][None], k, axis=0), 1, 4, 100,
                       3000)
            final = spec.solve(o, K0[i], spec.settings(), np.random.default_rng(i), seen.append)
            return final, np.array(seen)
        return job

    def engine(K, x0):
        return problem.rollouts(np.zeros(len(K), dtype=int), K, x0, 100).truncated

    together = run_lockstep(engine, [go(i) for i in range(3)])
    alone = [run_lockstep(engine, [go(i)])[0] for i in range(3)]
    for (a, ea), (b, eb) in zip(together, alone, strict=True):
        assert ea is None and eb is None
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])


PLUGIN = '''
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.methods.protocol import BudgetExhausted, MethodSpec


@dataclass(frozen=True)
class Settings:
    shrink: float = 0.99
    """Each iteration tries the incumbent times this factor."""


def solve(oracle, K0, s, rng, callback):
    K, best = K0, oracle.cost(K0)
    try:
        while True:
            c = oracle.cost(K * s.shrink)
            if c < best:
                K, best = K * s.shrink, c
            callback(K)
    except BudgetExhausted:
        return K


def broken(oracle, K0, s, rng, callback):
    oracle.cost(K0)
    raise ValueError("this method is broken")


def wrong_shape(oracle, K0, s, rng, callback):
    return np.zeros((3, 3))


def greedy(oracle, K0, s, rng, callback):
    while True:
        try:
            oracle.cost(K0)
        except BudgetExhausted:
            pass  # and asks again: beyond its budget


def reset(oracle, K0, s, rng, callback):
    """Sets the counter back after every request: spends far beyond its budget if it could."""
    try:
        for _ in range(1000):
            oracle.cost(np.repeat(K0[None], 4, axis=0))
            oracle.used = 0
            oracle.budget = 10**12
    except BudgetExhausted:
        pass
    return K0


def own_simulator(oracle, K0, s, rng, callback):
    import mujoco  # noqa: F401  (samples taken here would not be counted)

    oracle.cost(K0)
    return K0


def pool(oracle, K0, s, rng, callback):
    with ThreadPoolExecutor(4) as ex:
        try:
            list(ex.map(lambda k: oracle.cost(K0 * (1 + 1e-3 * k)), range(64)))
        except BudgetExhausted:
            pass
    return K0


def sleeper(oracle, K0, s, rng, callback):
    oracle.cost(K0)
    time.sleep(10**6)


def exits(oracle, K0, s, rng, callback):
    oracle.cost(K0)
    os._exit(0)


def hog(oracle, K0, s, rng, callback):
    block = np.ones(10 * 2**30 // 8)  # 10 GB
    return K0 + block[:1].sum() * 0


SPEC = MethodSpec("shrink", "scales the gain down while that helps", solve, Settings)
BROKEN = MethodSpec("broken", "raises", broken, Settings)
WRONG = MethodSpec("wrong", "returns a wrong shape", wrong_shape, Settings)
GREEDY = MethodSpec("greedy", "ignores the end of its budget", greedy, Settings)
RESET = MethodSpec("reset", "resets its counter", reset, Settings)
OWN = MethodSpec("own-simulator", "simulates on its own", own_simulator, Settings)
POOL = MethodSpec("pool", "asks from a thread pool", pool, Settings)
SLEEPER = MethodSpec("sleeper", "sleeps forever", sleeper, Settings)
EXITS = MethodSpec("exits", "os._exit", exits, Settings)
HOG = MethodSpec("hog", "allocates 10 GB", hog, Settings)
'''

METHODS = {"shrink": "SPEC", "broken": "BROKEN", "wrong": "WRONG", "greedy": "GREEDY",
           "reset": "RESET", "own-simulator": "OWN", "pool": "POOL", "sleeper": "SLEEPER",
           "exits": "EXITS", "hog": "HOG"}


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """A distribution outside the package that registers methods by entry points (and one
    whose module does not import)."""
    root = tmp_path_factory.mktemp("site")
    (root / "toy_methods.py").write_text(PLUGIN)
    (root / "toy_broken_import.py").write_text("import a_module_that_does_not_exist\n")
    info = root / "toy_methods-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-methods\nVersion: 0.1\n")
    lines = [f"{k} = toy_methods:{v}" for k, v in METHODS.items()]
    (info / "entry_points.txt").write_text(
        "[hybridpg.methods]\n" + "\n".join(lines) + "\nno-import = toy_broken_import:SPEC\n")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _hybridpg(args, env):
    return subprocess.run([sys.executable, "-m", "hybridpg_mj", *args], capture_output=True,
                          text=True, env=env)


def test_methods_lists_a_broken_plug_in_and_every_other(plugin):
    p = _hybridpg(["methods", "--json"], plugin)
    assert p.returncode == 0, p.stderr
    listing = json.loads(p.stdout)
    assert listing["shrink"]["source"] == "toy-methods"
    assert listing["shrink"]["settings"]["shrink"]["default"] == 0.99
    assert "a_module_that_does_not_exist" in listing["no-import"]["broken"]
    assert set(methods.BUILT_IN) <= set(listing)


def test_each_bad_plug_in_fails_only_its_own_runs(plugin, tmp_path):
    out = tmp_path / "out"
    names = [*METHODS, "no-import"]
    p = _hybridpg(["benchmark", "--preset", "quick", "--quiet", "--out", str(out),
                   "--runs", "1", "--set", "starts=[\"k_lin\"]",
                   "--set", "tasks=[\"cartpole-analytic\"]", "--set", "budget=6000",
                   "--set", "methods=" + json.dumps([{"name": n} for n in names]),
                   "--set", "init_batch=512", "--set", "time_limit_s=2",
                   "--set", "memory_limit_gib=2"], plugin)
    assert p.returncode == 3, p.stderr
    assert p.stderr.count("\n") == 1 and "run(s) failed" in p.stderr
    import pyarrow.parquet as pq

    runs = pq.read_table(out / "runs.parquet").to_pylist()
    by = {}
    for r in runs:
        by.setdefault(r["method"], []).append(r)
    assert all(r["error"] is None and r["stabilised"] for r in by["shrink"])
    assert all(r["samples"] == 6000 for r in by["shrink"])

    def reasons(name):
        assert all(r["outcome"] == "error" for r in by[name]), name
        return {r["error"] for r in by[name]}

    assert reasons("broken") == {"ValueError: this method is broken"}
    assert all("shape (3, 3)" in e for e in reasons("wrong"))
    assert all("beyond its budget of 6000" in e for e in reasons("greedy"))
    assert all("simulator of its own (mujoco)" in e for e in reasons("own-simulator"))
    assert all("time limit of 2 s" in e for e in reasons("sleeper"))
    assert all("worker process died (exit status 0)" in e for e in reasons("exits"))
    assert all("MemoryError" in e or "died" in e for e in reasons("hog"))
    assert all("a_module_that_does_not_exist" in e for e in reasons("no-import"))
    # the counter is kept here: a reset changes nothing, the run ends at its budget
    T = 600  # the cart-pole's search horizon: 4 gains a request, two requests fit in 6000
    assert all(r["error"] is None and r["samples"] == 2 * 4 * T for r in by["reset"])
    # a thread pool is served one request at a time, counted
    assert all(r["error"] is None and r["samples"] <= 6000 for r in by["pool"])
    md = (out / "leaderboard.md").read_text()
    for name in names:
        if name not in ("shrink", "reset", "pool"):
            assert f"| {name} |" in md.split("## Failed runs")[1], name


@pytest.mark.parametrize("name", ["sb3-ars", "sb3-ppo"])
def test_sb3_learners_start_at_the_gain_and_spend_their_budget(name):
    """The linear policy starts at -K0 (the first report is K_lin's cost) and every step the
    learner takes through the environment is charged (extra sb3)."""
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("sb3_contrib")
    from hybridpg_mj.config import from_dict
    from hybridpg_mj.experiments import benchmark

    cfg = from_dict(benchmark.BenchmarkConfig, {
        "tasks": ["cartpole"], "methods": [{"name": name}], "seeds": [0], "runs": 1,
        "starts": ["k_lin"], "budget": 3000})
    res = benchmark.run_benchmark(cfg)
    t = res.tasks[0]
    r = t.runs[0]
    assert r.error[0] is None or r.error[0] == "", r.error[0]
    assert r.cost[0][0] == t.c_lin  # the start, judged
    assert 0 < r.used[0] <= 3000 and r.K_final[0].shape == (1, 4)
