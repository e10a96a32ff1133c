"""The experiment protocol: configs from presets, files and --set; tidy tables; figures
redrawn from a results directory; bad keys refused with one line."""

import json

import numpy as np
import pytest

from hybridpg_mj.cli import main


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("proto") / "res"
    code = main(["pendulum", "--plant", "cartpole-analytic", "--runs", "3", "--iterations", "4",
                 "--set", "search.eta=0.0015", "--out", str(out), "--quiet"])
    assert code == 0
    return out


def test_config_json_fed_back_reproduces_the_summary_byte_for_byte(result_dir, tmp_path):
    config = json.loads((result_dir / "config.json").read_text())
    assert config["search"]["eta"] == 0.0015 and config["runs"] == 3
    again = tmp_path / "again"
    assert main(["pendulum", "--config", str(result_dir / "config.json"), "--out", str(again),
                 "--quiet"]) == 0
    assert (again / "summary.json").read_bytes() == (result_dir / "summary.json").read_bytes()


def test_print_config_to_toml_file_round_trip(tmp_path, capsys):
    assert main(["pendulum", "--preset", "plain", "--set", "search.J=2",
                 "--print-config"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["preset"] == "plain" and printed["search"]["J"] == 2
    toml = tmp_path / "c.toml"
    toml.write_text('experiment = "pendulum"\nruns = 7\n[search]\nJ = 2\nstep = "adam"\n')
    assert main(["pendulum", "--config", str(toml), "--print-config"]) == 0
    loaded = json.loads(capsys.readouterr().out)
    assert loaded["runs"] == 7 and loaded["search"]["step"] == "adam"
    assert loaded["search"]["J"] == 2 and loaded["search"]["M"] == 120  # rest: the default


@pytest.mark.parametrize("argv,needle", [
    (["--set", "search.eta=fast"], "search.eta"),
    (["--set", "search.nope=1"], "search.nope"),
    (["--set", "runs=true"], "runs"),
    (["--set", "runs=2.5"], "runs"),
    (["--set", "x0=[0,0,0,0]"], "x0"),
    (["--set", "x0=\"abc\""], "x0"),
    (["--set", "search.eta=-1"], "eta"),
    (["--set", "verdict.horizon_s=0"], "horizon_s"),
    (["--set", "runs=100000", "--set", "search.M=100000"], "GiB"),
    (["--set", "noequals"], "KEY=VALUE"),
])
def test_bad_keys_and_values_exit_2_with_one_line(argv, needle, tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["pendulum", *argv, "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and not out.exists()


def test_parquet_medians_equal_the_summary_with_minus_inf(result_dir):
    pd = pytest.importorskip("pandas")
    runs = pd.read_parquet(result_dir / "runs.parquet")
    summary = json.loads((result_dir / "summary.json").read_text())
    med = runs.groupby("method", observed=True).improvement.quantile(0.5, interpolation="lower")
    for method, m in summary["methods"].items():
        expected = m["improvement_median"]
        assert (med[method] == -np.inf) if expected is None else med[method] == expected
    assert runs.improvement.dtype == np.float64
    it = pd.read_parquet(result_dir / "iterations.parquet")
    assert len(it) == 6 * 5 and set(it.outcome) <= {"converged", "slow", "fell", "unstable",
                                                    "diverged"}
    # the per-iteration cost of the final iterate is the run's final cost
    last = it[it.m == 4].sort_values("run")
    np.testing.assert_array_equal(last.cost.to_numpy(), runs.sort_values("run").final_cost)


def test_plot_refuses_a_directory_without_results(tmp_path, capsys):
    assert main(["plot", str(tmp_path)]) == 2
    assert "not a results directory" in capsys.readouterr().err


@pytest.fixture
def tuned_card(monkeypatch):
    """The cart-pole card with settings for ``default`` and a 50 s evaluation horizon."""
    import dataclasses

    from hybridpg_mj.plants import tasks

    card = dataclasses.replace(tasks.TASKS["cartpole"], horizon_s=50.0,
                               settings={"default": {"search": {"eta": 0.0042, "J": 2}}})
    monkeypatch.setitem(tasks.TASKS, "cartpole", card)
    return card


def _printed(capsys, *argv):
    assert main(["pendulum", *argv, "--print-config"]) == 0
    return json.loads(capsys.readouterr().out)


def test_card_settings_adapt_the_preset_and_the_user_still_wins(tuned_card, capsys, tmp_path):
    c = _printed(capsys)
    assert (c["search"]["eta"], c["search"]["J"], c["verdict"]["horizon_s"]) == (0.0042, 2, 50.0)
    assert c["search"]["T"] == 600  # untouched fields stay the preset's
    c = _printed(capsys, "--set", "search.eta=0.001")
    assert (c["search"]["eta"], c["search"]["J"]) == (0.001, 2)
    toml = tmp_path / "c.toml"
    toml.write_text('[search]\neta = 0.003\n[verdict]\nhorizon_s = 80.0\n')
    c = _printed(capsys, "--config", str(toml))
    assert (c["search"]["eta"], c["search"]["J"], c["verdict"]["horizon_s"]) == (0.003, 2, 80.0)
    # other presets get the horizon only; the paper's settings are never adapted
    c = _printed(capsys, "--preset", "plain")
    assert (c["search"]["eta"], c["verdict"]["horizon_s"]) == (2e-3, 50.0)
    c = _printed(capsys, "--preset", "paper")
    assert (c["search"]["eta"], c["search"]["J"], c["verdict"]["horizon_s"]) == (0.01, 3, 100.0)
    # another plant (given by --set, a file or a flag) gets its own card's settings
    c = _printed(capsys, "--set", "plant=cartpole-analytic")
    assert (c["search"]["eta"], c["verdict"]["horizon_s"]) == (1e-3, 100.0)


def test_card_settings_reach_sweep_units(tuned_card, tmp_path):
    from hybridpg_mj.jobs.sweep import load_plan

    plan = tmp_path / "s.toml"
    plan.write_text('[[experiment]]\nkind = "pendulum"\nruns = 2\n'
                    '[experiment.grid]\nplant = ["cartpole", "cartpole-analytic"]\n')
    docs = {u.config["plant"]: u.config for u in load_plan(plan).units}
    assert docs["cartpole"]["search"]["eta"] == 0.0042
    assert docs["cartpole-analytic"]["search"]["eta"] == 1e-3
