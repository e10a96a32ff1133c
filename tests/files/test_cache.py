"""The reference optimum K* kept between runs: a run that takes it from the cache writes
the same bytes as one that computes it, a changed model (or task) is computed afresh, and a
damaged cache file is ignored."""

import json
import shutil

import pytest

from hybridpg_mj.cli import main
from hybridpg_mj.plants.mujoco_plant import model_path

SHORT = ["--runs", "1", "--iterations", "1", "--quiet", "--set", "verdict.horizon_s=20",
         "--set", "verdict.max_horizon_s=20", "--set", "init_batch=256"]


def test_a_cached_optimum_gives_the_same_bytes_and_a_changed_model_is_recomputed(
        tmp_path, monkeypatch):
    monkeypatch.setenv("HYBRIDPG_CACHE_DIR", str(tmp_path / "cache"))
    model = tmp_path / "cartpole.xml"
    shutil.copy(model_path("cartpole.xml"), model)
    argv = ["pendulum", "--model", str(model), *SHORT]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    optima = tmp_path / "cache" / "optima"
    assert len(list(optima.iterdir())) == 1
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0  # from the cache
    assert main([*argv, "--no-cache", "--out", str(tmp_path / "c")]) == 0  # computed again
    a, b, c = ((tmp_path / d / "summary.json").read_bytes() for d in "abc")
    assert a == b == c and len(list(optima.iterdir())) == 1
    # the pole twice as heavy: another plant, another K*, another cache entry
    text = model.read_text()
    heavier = text.replace('mass="0.2"', 'mass="0.4"', 1)
    assert heavier != text
    model.write_text(heavier)
    assert main([*argv, "--out", str(tmp_path / "d")]) == 0
    assert len(list(optima.iterdir())) == 2
    k_star = [json.loads((tmp_path / d / "summary.json").read_text())["k_star"] for d in "ad"]
    assert k_star[0] != k_star[1]
    # a damaged entry is not an optimum: computed again, replaced, the same result
    for f in optima.iterdir():
        f.write_text("{\"K\": 1}\n")
    assert main([*argv, "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e" / "summary.json").read_bytes() == \
        (tmp_path / "d" / "summary.json").read_bytes()


@pytest.mark.slow  # three K* from scratch; the key's model part is tested above
def test_another_task_is_another_entry(tmp_path, monkeypatch):
    monkeypatch.setenv("HYBRIDPG_CACHE_DIR", str(tmp_path / "cache"))
    argv = ["pendulum", "--plant", "cartpole-analytic", *SHORT]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--set", "task.x0=[0.5,0.5,0.2,0.2]", "--out", str(tmp_path / "b")]) == 0
    assert main([*argv, "--set", "task.q=[2,1,1,1]", "--out", str(tmp_path / "c")]) == 0
    assert len(list((tmp_path / "cache" / "optima").iterdir())) == 3
