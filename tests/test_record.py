"""Rerun recordings: the file verifies, has the entity tree, and its K iterates are the run's."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from hybridpg_mj.cli import main
from hybridpg_mj.experiments.results import load_jsonl


def _rerun_cli() -> str:
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else (shutil.which("rerun") or "rerun")


def _chunks(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


@pytest.fixture(scope="module")
def pendulum_rrd(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec") / "res"
    code = main(["pendulum", "--plant", "cartpole-analytic", "--runs", "2", "--iterations", "4",
                 "--out", str(out), "--quiet", "--rerun"])
    assert code == 0
    return out


def test_rrd_verifies(pendulum_rrd):
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    proc = subprocess.run([_rerun_cli(), "rrd", "verify", str(pendulum_rrd / "recording.rrd")],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr


def test_entity_tree_and_k_iterates_match_runs_jsonl(pendulum_rrd):
    chunks = _chunks(pendulum_rrd / "recording.rrd")
    paths = set(chunks)
    for expected in ("/config", "/summary/hybrid/median", "/summary/model_free/p90",
                     "/cartpole/lqr/cart", "/cartpole/hybrid/cart/pole", "/cartpole/lqr/x",
                     "/cartpole/model_free/u", "/runs/hybrid/0/K", "/runs/model_free/3/cost",
                     "/runs/hybrid/1/outcome", "/runs/model_free/2/grad_norm"):
        assert expected in paths, expected
    runs = load_jsonl(pendulum_rrd / "runs.jsonl")
    for r in runs:
        batches = [b for b in chunks[f"/runs/{r['method']}/{r['run']}/K"]
                   if "Scalars:scalars" in b.schema.names]
        its = np.concatenate([b.column("iteration").to_numpy() for b in batches])
        K = np.concatenate([np.array(b.column("Scalars:scalars").to_pylist()) for b in batches])
        K = K[np.argsort(its)]
        np.testing.assert_array_equal(K, np.array(r["K_curve"]))


def test_config_in_recording_names_every_setting(pendulum_rrd):
    chunks = _chunks(pendulum_rrd / "recording.rrd")
    text = chunks["/config"][0].column("TextDocument:text").to_pylist()[0][0]
    config = json.loads(text.split("```json\n", 1)[1].rsplit("```", 1)[0])
    saved = json.loads((pendulum_rrd / "config.json").read_text())
    assert config == saved and config["search"]["M"] == 4


def test_landscape_recording(tmp_path):
    out = tmp_path / "ex2"
    assert main(["landscape", "--example", "2", "--quick", "--out", str(out), "--quiet",
                 "--rerun"]) == 0
    paths = set(_chunks(out / "recording.rrd"))
    assert {"/landscape/finite", "/landscape/k_lin", "/landscape/k_star",
            "/landscape/limit_state", "/config"} <= paths
