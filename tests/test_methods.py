"""Methods as plug-ins: the registry, the sample accounting of every protocol method
(counted here at the engine, independently of the oracle), batching that changes no
number, a method from outside the package through the command line, and methods that
break the protocol failing their own runs only."""

import json
import os
import subprocess
import sys
import textwrap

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

PROTOCOL = ["cma-es", "nelder-mead", "powell", "random-search"]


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

    def counting(self, runs, K, x0, T):
        asked.append(len(K) * T)  # what the engine is asked for, counted here
        return rollouts(self, runs, K, x0, T)

    monkeypatch.setattr(Problem, "rollouts", counting)
    spec = methods.load(name)
    K0 = np.repeat(cartpole[4][None], 3, axis=0)
    rngs = [np.random.default_rng(i) for i in range(3)]
    budget = 40 * 100
    res = runs.protocol_runs(spec, problem, K0, budget, 500, spec.settings(), rngs, 100,
                                  "cartpole-analytic")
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
import numpy as np
from dataclasses import dataclass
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


SPEC = MethodSpec("shrink", "scales the gain down while that helps", solve, Settings)
BROKEN = MethodSpec("broken", "raises", broken, Settings)
WRONG = MethodSpec("wrong", "returns a wrong shape", wrong_shape, Settings)
GREEDY = MethodSpec("greedy", "ignores the end of its budget", greedy, Settings)
'''


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """A distribution outside the package that registers three methods by entry points."""
    root = tmp_path_factory.mktemp("site")
    (root / "toy_methods.py").write_text(PLUGIN)
    info = root / "toy_methods-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-methods\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent("""\
        [hybridpg.methods]
        shrink = toy_methods:SPEC
        broken = toy_methods:BROKEN
        wrong = toy_methods:WRONG
        greedy = toy_methods:GREEDY
        """))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def _hybridpg(args, env):
    return subprocess.run([sys.executable, "-m", "hybridpg_mj", *args], capture_output=True,
                          text=True, env=env)


def test_a_plug_in_runs_through_the_command_line(plugin, tmp_path):
    listing = json.loads(_hybridpg(["methods", "--json"], plugin).stdout)
    assert listing["shrink"]["source"] == "toy-methods"
    assert listing["shrink"]["settings"]["shrink"]["default"] == 0.99
    out = tmp_path / "out"
    p = _hybridpg(["benchmark", "--preset", "quick", "--quiet", "--out", str(out),
                   "--set", "tasks=[\"cartpole-analytic\"]", "--set", "budget=6000",
                   "--set", 'methods=[{"name": "shrink"}, {"name": "broken"}, '
                            '{"name": "wrong"}, {"name": "greedy"}]', "--set",
                   "init_batch=512"], plugin)
    assert p.returncode == 0, p.stderr
    rows = {(r["method"], r["start"]): r
            for r in json.loads((out / "summary.json").read_text())["leaderboard"]}
    assert rows[("shrink", "k_lin")]["errors"] == 0
    assert rows[("shrink", "k_lin")]["stabilised_rate"] == 1.0
    # a broken method fails its own runs, with the error recorded; the others are unharmed
    assert rows[("broken", "k_lin")]["errors"] == 2 and rows[("wrong", "box")]["errors"] == 2
    import pyarrow.parquet as pq

    runs = pq.read_table(out / "runs.parquet").to_pylist()
    errors = {r["error"] for r in runs if r["method"] == "broken"}
    assert errors == {"ValueError: this method is broken"}
    assert all("shape (3, 3)" in r["error"] for r in runs if r["method"] == "wrong")
    assert all("beyond its budget of 6000" in r["error"] and r["samples"] <= 6000
               for r in runs if r["method"] == "greedy")
    assert all(r["outcome"] == "error" for r in runs if r["method"] != "shrink")
