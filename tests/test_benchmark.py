"""The leaderboard's numbers for the built-in search equal those of ``hybridpg pendulum`` for
the same seeds, exactly (same starts, same generators, same verdicts, same K*)."""

import numpy as np

from hybridpg_mj.experiments import benchmark, pendulum
from hybridpg_mj.experiments.protocol import build_config
from hybridpg_mj.methods import runs


def test_built_in_numbers_equal_the_pendulum_experiment():
    pc = build_config(pendulum.SPEC, "default", [{"plant": "cartpole-analytic", "runs": 2,
                                                  "seeds": [0, 3], "search": {"M": 3},
                                                  "init_batch": 512}])
    pr = pendulum.run_pendulum(pc)
    ps = pendulum.summary(pr)
    bc = benchmark.BenchmarkConfig(tasks=("cartpole-analytic",),
                                   methods=(benchmark.MethodChoice("zo"),), seeds=(0, 3),
                                   runs=2, budget=3 * 4800, init_batch=512)
    br = benchmark.run_benchmark(bc)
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
        assert [rows[start]["stabilised_lo"], rows[start]["stabilised_hi"]] == \
            m["intervals"]["stabilised_rate"]


def test_reports_are_thinned_to_one_per_window():
    K = [np.full((1, 1), float(i)) for i in range(7)]
    reports = [[(0, K[0]), (40, K[1]), (90, K[2]), (110, K[3]), (200, K[4]), (230, K[5])]]

    class Judged:
        def judge(self, runs, gains):
            from hybridpg_mj.verdict import Judgement

            g = gains[:, 0, 0]
            z = np.zeros(len(g))
            return Judgement(outcome=np.array(["converged"] * len(g)), cost=g, truncated=g,
                             rho=z, decided_s=z, samples=z.astype(int), ratio=z)

    class Used:
        used = 230

    res = runs.judge_reports("m", Judged(), reports, [Used()], [""], 100, 300)
    # windows (0, 100], (100, 200], (200, 300]: the last report in each, and the start
    np.testing.assert_array_equal(res.samples[0], [0, 90, 200, 230])
    np.testing.assert_array_equal(res.cost[0], [0.0, 2.0, 4.0, 5.0])
