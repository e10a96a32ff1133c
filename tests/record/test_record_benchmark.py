"""The leaderboard's recording: every run's learning curve is the one in curves.parquet."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd

from hybridpg_mj.record import read_properties
from tests.record.test_record import ENV, chunks, scalar_rows, verify


def test_benchmark_recording_holds_every_runs_curve(tmp_path):
    out = tmp_path / "b"
    methods = json.dumps([{"name": "zo"}, {"name": "random-search"}])
    cmd = [sys.executable, "-m", "hybridpg_mj", "benchmark", "--preset", "quick", "--quiet",
           "--set", 'tasks=["cartpole"]', "--set", f"methods={methods}",
           "--set", "budget=9600", "--runs", "1", "--out", str(out), "--rerun"]
    subprocess.run(cmd, check=True, env=ENV, capture_output=True, timeout=600)
    rrd = out / "recording.rrd"
    assert verify(rrd).returncode == 0
    data = chunks(rrd)
    curves = pd.read_parquet(out / "curves.parquet")
    assert len(curves.groupby(["method", "start", "seed", "run"])) == 4
    for (method, start, seed, run), c in curves.groupby(["method", "start", "seed", "run"]):
        base = f"/benchmark/cartpole/{start}/{method}/seed{seed}_run{run}"
        t, v = scalar_rows(data[f"{base}/progress"], timeline="samples")
        np.testing.assert_array_equal(t, c["samples"].to_numpy())
        want = c["progress"].to_numpy()
        np.testing.assert_array_equal(v[:, 0], np.where(np.isfinite(want), want, np.nan))
        t, v = scalar_rows(data[f"{base}/cost"], timeline="samples")
        np.testing.assert_array_equal(v[:, 0], np.where(np.isfinite(c["cost"]), c["cost"],
                                                        np.nan))
    props = read_properties(rrd)
    assert props["config"] == json.loads((out / "config.json").read_text())
