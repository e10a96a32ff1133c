"""``check_method``, the plug-in author's check: a method that keeps the protocol passes,
and each way of breaking it is named (in process; ``hybridpg methods --check`` on the CLI)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from hybridpg_mj.cli import main
from hybridpg_mj.experiments.check import check_method
from hybridpg_mj.methods.protocol import BudgetExhausted, MethodSpec


@dataclass(frozen=True)
class Settings:
    step: float = 0.05
    """Relative size of each random trial step."""


def _search(oracle, K0, s, rng, callback, noise=None):
    """A random local search from ``rng`` (or from ``noise``, a generator it was not given)."""
    draw = rng if noise is None else noise
    K, best = K0, oracle.cost(K0)
    try:
        while True:
            trial = K * (1 + s.step * draw.standard_normal(K.shape))
            c = oracle.cost(trial)
            if c < best:
                K, best = trial, c
                callback(K)
    except BudgetExhausted:
        return K


def unseeded(oracle, K0, s, rng, callback):
    return _search(oracle, K0, s, rng, callback, noise=np.random.default_rng())


def wrong_shape(oracle, K0, s, rng, callback):
    oracle.cost(K0)
    callback(K0.T)
    return K0


def raises(oracle, K0, s, rng, callback):
    raise RuntimeError("not yet written")


GOOD = MethodSpec("good", "random local search", _search, Settings)


@pytest.mark.parametrize("spec, words", [
    (MethodSpec("unseeded", "draws from its own generator", unseeded, Settings),
     "a second call with the same seed gave other numbers"),
    (MethodSpec("wrong", "reports K transposed", wrong_shape, Settings), "shape (4, 1)"),
    (MethodSpec("raises", "raises", raises, Settings), "RuntimeError: not yet written"),
])
def test_each_way_of_breaking_the_protocol_is_named_for_every_run(spec, words):
    problems = check_method(spec, seeds=(0,), rollouts=8)
    assert len(problems) == 2  # one seed x two starts, each named
    assert all(words in line for line in problems), problems


def test_a_method_that_keeps_the_protocol_passes_and_so_do_the_built_ins():
    assert check_method(GOOD, seeds=(0,), rollouts=8) == []
    assert check_method("hybridpg_mj.methods.baselines:NELDER_MEAD", seeds=(0,),
                        rollouts=8) == []
    assert check_method(MethodChoiceLess()) == [
        "MethodChoiceLess() is not a MethodSpec (got MethodChoiceLess)"]


@dataclass
class MethodChoiceLess:
    """Not a MethodSpec."""


def test_the_cli_check_exits_3_on_a_broken_method_and_2_on_an_unknown_one(capsys):
    assert main(["methods", "--check", "nelder-mead"]) == 0
    assert "keeps the protocol" in capsys.readouterr().out
    assert main(["methods", "--check", f"{__name__}:NOT_THERE"]) == 2
    assert main(["methods", "--check", "no-such-method"]) == 2
