"""One contract over every registered experiment (as dm_control's ``suite_test`` over
``ALL_TASKS``): its presets resolve and validate, ``config.json`` round-trips byte for byte,
a tiny run completes through the job, ``summarise`` is pure (it simulates nothing and gives
the same object twice), and ``plot`` redraws the figures to the same bytes."""

import json

import pytest

from hybridpg_mj import experiments, report
from hybridpg_mj.config import from_dict
from hybridpg_mj.experiments.protocol import build_config, config_document
from hybridpg_mj.jobs.run import run_experiment
from hybridpg_mj.jsonio import dumps


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_every_face_of_an_entry_loads(name):
    """The spec, the report module and the recorder an entry names exist, and a recorder is
    there exactly where ``--rerun`` is offered."""
    from hybridpg_mj.registry import load

    e = experiments.entry(name)
    assert e.help and load(e.target).name == name
    assert hasattr(report.load(name), "write") and hasattr(report.load(name), "table")
    if e.recorder is not None:
        cls = load(e.recorder)
        assert callable(cls.finish)


def test_a_registry_refuses_a_second_entry_and_names_the_choices():
    from hybridpg_mj.errors import InputError
    from hybridpg_mj.registry import Entry, Registry

    reg = Registry("thing", of_type=int)
    reg.register(Entry("pi", "math:pi"))
    reg.register(Entry("e", "math:e"))
    with pytest.raises(ValueError, match="registered twice"):
        reg.register(Entry("pi", "math:tau"))
    assert reg.names() == ["pi", "e"] and "pi" in reg and "tau" not in reg
    with pytest.raises(InputError, match="unknown thing 'tau'; choose one of pi, e"):
        reg.get("tau")
    with pytest.raises(InputError, match="thing pi .* is a float, not a int"):
        reg.get("pi")
    reg.register(Entry("gone", "a_module_that_does_not_exist:X", source="someone"))
    with pytest.raises(InputError, match="thing gone \\(someone\\).*does not load"):
        reg.get("gone")


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_presets_resolve_and_config_json_round_trips(name):
    exp = experiments.load(name)
    assert exp.name == name
    for preset in exp.presets:
        config = build_config(exp, preset, [])
        config.validate()
        doc = config_document(exp, config)
        text = dumps(doc, indent=2)
        back = from_dict(exp.config_type, {k: v for k, v in json.loads(text).items()
                                           if k != "experiment"})
        assert dumps(config_document(exp, back), indent=2) == text


@pytest.mark.parametrize("name", list(experiments.EXPERIMENTS))
def test_tiny_run_summarise_is_pure_and_plot_redraws_identically(name, tmp_path, monkeypatch):
    exp = experiments.load(name)
    config = build_config(exp, "default", [exp.smoke])
    config.validate()
    out = tmp_path / "out"
    outcome = run_experiment(exp, config, out)
    assert json.loads((out / "summary.json").read_text()) == json.loads(
        dumps(outcome.summary))
    assert json.loads((out / "config.json").read_text()) == json.loads(
        dumps(config_document(exp, config)))
    res = outcome.result

    def no_simulation(*a, **k):
        raise AssertionError("summarise simulated")

    monkeypatch.setattr("hybridpg_mj.rollout.ClosedLoop.run", no_simulation)
    first, second = dumps(exp.summarise(res)), dumps(exp.summarise(res))
    assert first == second == dumps(outcome.summary)
    monkeypatch.undo()
    module = report.load(name)
    if not hasattr(module, "redraw"):
        return
    figures = sorted(p for p in out.iterdir() if p.suffix in (".png", ".pdf"))
    assert figures, f"{name} wrote no figures"
    before = {p.name: p.read_bytes() for p in figures}
    module.redraw(out)
    assert {p.name: p.read_bytes() for p in figures} == before


TOY_EXPERIMENT = '''
"""A throw-away experiment: n draws of a standard normal."""
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.protocol import Experiment, Stage, Sweepable


@dataclass(frozen=True)
class ToyConfig:
    preset: str = "default"
    """The preset it came from."""
    seed: int = 0
    """Root seed."""
    n: int = 100
    """Draws."""

    def validate(self):
        if not 1 <= self.n <= 10_000:
            raise InputError(f"n must be in [1, 10000], got {self.n}")


def run(config, progress):
    x = np.random.default_rng(config.seed).standard_normal(config.n)
    if progress is not None:
        progress(Stage(1, "drawn"))
    return {"config": config, "x": x}


def summary(res):
    return {"preset": res["config"].preset, "seed": res["config"].seed,
            "mean": float(res["x"].mean()), "methods": {"toy": {"stabilised_rate": 1.0}}}


SPEC = Experiment(
    name="toy", config_type=ToyConfig, presets={"default": ToyConfig}, run=run,
    summarise=summary, out_name=lambda c: f"toy-{c.seed}", iterations=lambda c: 1,
    smoke={"n": 5},
    sweep=Sweepable(runs=lambda c: 1, per=lambda c: "in all", budget=lambda c: c.n,
                    samples=lambda r: (len(r["x"]), None),
                    rows=lambda s: [{"method": "toy", "stabilised_rate": 1.0}]))
'''
TOY_REPORT = '''
from hybridpg_mj.experiments.protocol import config_document
from toy_exp.experiment import summary


def write(res, d):
    s = summary(res)
    d.json("config.json", config_document("toy", res["config"]))
    d.json("summary.json", s)
    return s


def table(s, out):
    return f"toy: mean {s['mean']:.4f} ({out})"
'''
TOY_RECORDER = '''
import rerun as rr

from hybridpg_mj.record.properties import send_properties
from hybridpg_mj.record.sinks import open_stream


class ToyRecording:
    web_url = None
    notices = []

    def __init__(self, sinks, config):
        self.sinks = sinks

    def __call__(self, it):
        pass

    def finish(self, res, summary, config):
        rec = open_stream("hybridpg_toy", self.sinks)
        for k, v in enumerate(res["x"]):
            rec.set_time("draw", sequence=k)
            rec.log("toy/x", rr.Scalars(float(v)))
        send_properties(rec, {"config": config, "summary": summary})
        rec.flush()
        rec.disconnect()
'''


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """A new experiment in three files of its own and one entry (removed afterwards)."""
    pkg = tmp_path / "toy_exp"
    pkg.mkdir()
    for name, text in (("experiment", TOY_EXPERIMENT), ("report", TOY_REPORT),
                       ("recorder", TOY_RECORDER)):
        (pkg / f"{name}.py").write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    entry = experiments.ExperimentEntry("toy", "toy_exp.experiment:SPEC",
                                        help="a throw-away experiment",
                                        report="toy_exp.report",
                                        recorder="toy_exp.recorder:ToyRecording")
    experiments.EXPERIMENTS.register(entry)
    yield entry
    del experiments.EXPERIMENTS._entries["toy"]


def test_a_new_experiment_runs_records_and_sweeps_from_one_entry(toy, tmp_path, capsys):
    """Three files and one ExperimentEntry, no other edit: the command line runs it (with
    its flags from the config), --rerun records it, a sweep runs a grid of it, plot reads
    it, and the contract tests above would cover it."""
    from hybridpg_mj.cli import main
    from hybridpg_mj.record import read_properties

    out = tmp_path / "run"
    assert main(["toy", "--set", "n=7", "--out", str(out), "--rerun", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads((out / "config.json").read_text()) == {
        "experiment": "toy", "preset": "default", "seed": 0, "n": 7}
    assert read_properties(out / "recording.rrd")["summary"] == summary
    assert main(["toy", "--set", "n=0", "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
    sweep = tmp_path / "toy.toml"
    sweep.write_text('[[experiment]]\nkind = "toy"\ngrid = { seed = [1, 2], n = [3, 4] }\n')
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "s"), "--local-pool",
                 "thread", "--workers", "1", "--quiet"]) == 0
    points = json.loads((tmp_path / "s" / "summary.json").read_text())["points"]
    assert [p["grid"] for p in points] == [{"seed": s, "n": n} for s in (1, 2) for n in (3, 4)]
    assert main(["plot", str(tmp_path / "s")]) == 0
    capsys.readouterr()
    test_every_face_of_an_entry_loads("toy")  # and the registry's contracts hold for it
    test_presets_resolve_and_config_json_round_trips("toy")
