"""A battery of bad input, run in-process through the command line's ``main``: every case
exits with status 2 and one line ``hybridpg: error: ...`` naming what is wrong, and writes
nothing (the working directory stays as the test made it).

The numeric cases are generated from the config dataclasses: every int or float setting of
every experiment gets values no setting accepts (NaN, ±Infinity, a string, a boolean, a
list, a table).
"""

import contextlib
import dataclasses
import io
import os
import typing
from pathlib import Path

import pytest

from hybridpg_mj import experiments
from hybridpg_mj.cli import main

BAD_NUMBERS = ["NaN", "Infinity", "-Infinity", '"x"', "true", "[1,2]", "{}"]
RANGES = {"k_range", "k1_range", "k2_range"}  # a pair of numbers is what these take


def numeric_keys(cls, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        t = hints[f.name]
        if dataclasses.is_dataclass(t):
            yield from numeric_keys(t, f"{prefix}{f.name}.")
            continue
        base = [a for a in (typing.get_args(t) or (t,)) if a is not type(None)]
        if base and all(a in (int, float) for a in base) and f.name not in RANGES:
            yield f"{prefix}{f.name}"


def run(argv: list[str]) -> tuple[int, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as e:  # argparse's own errors
            rc = e.code
    return rc, err.getvalue()


def refused(argv: list[str], fragment: str) -> str | None:
    """None if ``argv`` is refused as it should be, else what went wrong."""
    rc, err = run(argv)
    lines = err.strip().splitlines()
    if rc != 2 or len(lines) != 1 or not lines[0].startswith("hybridpg: error: "):
        return f"{argv}: exit {rc}, stderr {err.strip()[:200]!r}"
    if fragment.lower() not in lines[0].lower():
        return f"{argv}: {lines[0]!r} does not name {fragment!r}"
    return None


def numeric_cases() -> list[tuple[list[str], str]]:
    cases = []
    for name in experiments.EXPERIMENTS:
        exp = experiments.load(name)
        for key in numeric_keys(exp.config_type):
            for value in BAD_NUMBERS:
                if value == "Infinity" and key.endswith("bound"):
                    continue  # an infinite divergence bound is allowed (no bound)
                cases.append(([name, "--set", f"{key}={value}", "--print-config"],
                              key.split(".")[-1]))
    return cases


def other_cases(tmp) -> list[tuple[list[str], str]]:
    (tmp / "list.json").write_text("[1, 2]")
    (tmp / "string.json").write_text('"x"')
    (tmp / "binary.json").write_bytes(b"\xff\xfe\x00")
    (tmp / "broken.json").write_text("{")
    (tmp / "broken.toml").write_text("runs = ")
    (tmp / "synthetic.json").write_text('{"experiment": "synthetic"}')
    (tmp / "folder").mkdir()
    (tmp / "latin1.toml").write_bytes(b'description = "caf\xe9"\n')
    os.mkfifo(tmp / "fifo.json")
    deep = "[" * 60_000 + "]" * 60_000
    long_x0 = "[" + ",".join(["0.1"] * 40_000) + "]"
    axis = ", ".join(str(1e-4 * (i + 1)) for i in range(1000))
    (tmp / "huge.toml").write_text(f'[[experiment]]\nkind = "pendulum"\nruns = 1\n'
                                   f'grid = {{ "search.eta" = [{axis}], "search.r" = [{axis}] }}\n')
    cases = []
    for name in ("pendulum", "synthetic", "mismatch", "benchmark"):
        cases += [
            ([name, "--set", "nope=1", "--print-config"], "nope"),
            ([name, "--set", "novalue", "--print-config"], "KEY=VALUE"),
            ([name, "--preset", "nope", "--print-config"], "nope"),
            ([name, "--config", str(tmp / "missing.json"), "--print-config"], "missing.json"),
            ([name, "--config", str(tmp / "folder"), "--print-config"], "folder"),
            ([name, "--config", str(tmp / "list.json"), "--print-config"], "list.json"),
            ([name, "--config", str(tmp / "string.json"), "--print-config"], "string.json"),
            ([name, "--config", str(tmp / "binary.json"), "--print-config"], "UTF-8"),
            ([name, "--config", str(tmp / "broken.json"), "--print-config"], "broken.json"),
            ([name, "--config", str(tmp / "broken.toml"), "--print-config"], "broken.toml"),
            ([name, "--runs", "0"], "--runs"), ([name, "--runs", "-1"], "--runs"),
            ([name, "--runs", "x"], "--runs"), ([name, "--runs", "1e9"], "--runs"),
            ([name, "--threads", "0"], "--threads"), ([name, "--threads", "100000"], "--threads"),
        ]
    for name, key in (("benchmark", "condition"), ("pendulum", "task.condition")):
        cases += [  # issue 27: conditions
            ([name, "--set", f"{key}=spread+nope", "--print-config"], "nope"),
            ([name, "--set", f"{key}.initial.spread=[-0.1,0,0,0]", "--print-config"], "spread"),
            ([name, "--set", f"{key}.initial.kind=cube", "--print-config"], "kind"),
            ([name, "--set", f"{key}={key == 'condition' and 1 or 2}", "--print-config"],
             "condition"),
            ([name, "--set", f"{key}=wrong", "--set", f"{key}.model.errors.nope=2",
              "--print-config"], "nope"),
            ([name, "--set", f"{key}=wrong", "--set", f"{key}.model.errors.pole_mass=-1",
              "--print-config"], "pole_mass"),
            ([name, "--set", f"{key}.noise.process=NaN", "--print-config"], "process"),
            ([name, "--config", str(Path(__file__).parents[2] / "runners" / "leaderboard.toml"),
              "--print-config"], "hybridpg sweep"),
        ]
    for name in ("pendulum", "mismatch"):
        cases += [
            ([name, "--config", str(tmp / "synthetic.json"), "--print-config"], "synthetic"),
            ([name, "--plant", "nope"], "nope"),
            ([name, "--model", str(tmp / "missing.xml")], "missing.xml"),
            ([name, "--integrator", "nope"], "nope"),
            ([name, "--seed", "-1"], "--seed"),
            ([name, "--iterations", "0"], "--iterations"),
            ([name, "--set", "preset=../../escaped", "--print-config"], "preset"),
            ([name, "--set", "search.T=1000000000", "--print-config"], "T"),
            ([name, "--set", "runs=1000000", "--print-config"], "runs"),
            ([name, "--set", "verdict.max_horizon_s=1e12", "--print-config"], "max_horizon_s"),
            ([name, "--set", "search.estimator=nope", "--print-config"], "estimator"),
            ([name, "--set", "search.step=nope", "--print-config"], "step"),
            ([name, "--set", "search.adam_betas=[2,3]", "--print-config"], "adam_betas"),
            ([name, "--set", "search.top=9", "--print-config"], "top"),
            ([name, "--set", "task.x0=[0,0,0,0]", "--print-config"], "x0"),
            ([name, "--set", "task.r=[0]", "--print-config"], "task.r"),
            ([name, "--set", "task.box=[[1,0]]", "--print-config"], "box"),
        ]
    cases += [
        (["pendulum", "--seeds", "3-1"], "--seeds"), (["pendulum", "--seeds", "x"], "--seeds"),
        (["pendulum", "--linear-model", "nope"], "nope"),
        (["synthetic", "--set", "ells=[]", "--print-config"], "ells"),
        (["synthetic", "--set", "verdict.horizon_s=1e12", "--print-config"], "horizon_s"),
        (["landscape", "--example", "3"], "--example"),
        (["landscape", "--set", "example1.T=0", "--print-config"], "example1.T"),
        (["landscape", "--set", "example2.k1_range=[1,0]", "--print-config"], "k1_range"),
        (["landscape", "--set", "lrs=[-1]", "--print-config"], "lrs"),
        (["benchmark", "--set", 'methods=[{"name": "nope"}]', "--print-config"], "nope"),
        (["benchmark", "--set", 'methods=[]', "--print-config"], "methods"),
        (["benchmark", "--set", 'methods=[{"name": "cma-es", "preset": "x"}]',
          "--print-config"], "preset"),
        (["benchmark", "--set", 'methods=[{"name": "cma-es", "settings": {"sigma": -1}}]',
          "--print-config"], "sigma"),
        (["benchmark", "--set", 'methods=[{"name": "cma-es", "settings": {"nope": 1}}]',
          "--print-config"], "nope"),
        (["benchmark", "--set", 'methods=[{"name": "zo"}, {"name": "zo"}]', "--print-config"],
         "label"),
        (["benchmark", "--set", 'tasks=["nope"]', "--print-config"], "nope"),
        (["benchmark", "--set", 'tasks=[]', "--print-config"], "tasks"),
        (["benchmark", "--set", 'starts=["middle"]', "--print-config"], "starts"),
        (["benchmark", "--set", "budget=0", "--print-config"], "budget"),
        (["benchmark", "--set", "runs=1000000", "--print-config"], "runs"),
        (["cost", "--K", "[[1,2]]"], "K"), (["cost", "--K", "x"], "K"),
        (["cost", "--K", "[[1,2,3,NaN]]"], "K"), (["cost", "--K", '[["a",1,2,3]]'], "K"),
        (["cost", "--K", "[[1,2,3,4]]", "--horizon", "-1"], "horizon"),
        (["cost", "--K", "[[1,2,3,4]]", "--tol", "2"], "tol"),
        (["cost", "--K", "[[1,2,3,4]]", "--plant", "nope"], "nope"),
        (["cost", "--K", "[[1,2,3,4]]", "--x0", "[1,2]"], "x0"),
        (["linearize", "--plant", "nope"], "nope"),
        (["linearize", "--model", str(tmp / "missing.xml")], "missing.xml"),
        (["linearize", "--set", "task.q=[1]"], "q"),
        (["bench", "--batch", "0"], "--batch"), (["bench", "--steps", "x"], "--steps"),
        (["bench", "--batch", "1000000", "--steps", "1000"], "--batch"),
        (["bench", "--threads", "100000"], "--threads"),
        (["plot", str(tmp / "missing")], "missing"), (["plot", str(tmp / "folder")], "folder"),
        (["sweep", str(tmp / "missing.toml")], "missing.toml"),
        (["sweep", str(tmp / "broken.toml")], "broken.toml"),
        (["sweep", str(tmp / "huge.toml"), "--print-plan"], "1,000,000 units"),
        (["pendulum", "--plant", "cartpole-analytic", "--runs", "1", "--iterations", "1",
          "--rerun-connect", "not a url::", "--out", str(tmp / "out")], "not a URL"),
        (["nope"], "nope"),
        # absurd sizes, refused from the cost model before any work (a run as --print-config)
        (["pendulum", "--set", "runs=1000000", "--iterations", "1", "--out",
          str(tmp / "out")], "GiB"),
        (["benchmark", "--preset", "quick", "--set",
          'methods=[{"name": "cma-es", "settings": {"popsize": 1000000000}}]',
          "--out", str(tmp / "out")], "GiB"),
        (["benchmark", "--preset", "quick", "--set",
          'methods=[{"name": "random-search", "settings": {"candidates": 1000000000}}]',
          "--out", str(tmp / "out")], "GiB"),
        # settings that need the plant: the same refusal in a run and in --print-config
        (["pendulum", "--set", "search.J=5", "--set", "search.orthogonal=true", "--out",
          str(tmp / "out")], "search.J"),
        (["pendulum", "--set", "search.J=5", "--set", "search.orthogonal=true",
          "--print-config"], "search.J"),
        (["benchmark", "--set", 'methods=[{"name": "zo", "settings": {"J": 9}}]',
          "--print-config"], "settings.J"),
        (["pendulum", "--set", "verdict.chunk_s=1e-9", "--print-config"], "chunk_s"),
        (["pendulum", "--set", f"task.x0={long_x0}", "--print-config"], "task.x0"),
        (["pendulum", "--set", "task.x0=[1e300,0,0,0]", "--print-config"], "task.x0"),
        (["cost", "--K", "[[1,2,3,4]]", "--x0", "[1e300,0,0,0]"], "--x0"),
        (["cost", "--K", deep], "--K"),
        # readers: bounded, regular files only, one line naming the file
        (["pendulum", "--config", "/dev/zero", "--print-config"], "/dev/zero"),
        (["pendulum", "--config", str(tmp / "fifo.json"), "--print-config"], "fifo.json"),
        (["sweep", "/dev/zero"], "/dev/zero"),
        (["sweep", str(tmp / "latin1.toml")], "UTF-8"),
        (["pendulum", "--set", f"seed={'7' * 5000}", "--print-config"], "seed"),
        (["pendulum", "--set", f"task.x0={deep}", "--print-config"], "task.x0"),
        (["pendulum", "--set", "seed=18446744073709551616", "--print-config"], "seed"),
        (["pendulum", "--plant", "cartpole-analytic", "--runs", "1", "--iterations", "1",
          "--rerun-connect", "x" * 5000, "--out", str(tmp / "out")], "rerun-connect"),
        # nonsense that used to run
        (["synthetic", "--set", "preset=nonexistent", "--print-config"], "nonexistent"),
        (["mismatch", "--set", "factors=[]", "--print-config"], "factors"),
    ]
    return cases


def test_at_least_nine_hundred_cases(tmp_path):
    assert len(numeric_cases()) + len(other_cases(tmp_path)) >= 900


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_every_bad_number_is_refused(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    wrong = [w for argv, frag in numeric_cases() if argv[0] == name
             if (w := refused(argv, frag)) is not None]
    assert wrong == []
    assert list(tmp_path.iterdir()) == []


def test_every_other_bad_input_is_refused(tmp_path, monkeypatch):
    cases = other_cases(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    monkeypatch.chdir(tmp_path)
    wrong = [w for argv, frag in cases if (w := refused(argv, frag)) is not None]
    assert wrong == []
    assert sorted(p.name for p in tmp_path.iterdir()) == before
