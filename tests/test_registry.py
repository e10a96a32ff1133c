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

TINY = {
    "pendulum": {"plant": "cartpole-analytic", "runs": 1, "search": {"M": 1},
                 "init_batch": 512},
    "synthetic": {"runs": 1, "ells": [0.02, 0.05], "search": {"M": 1}},
    "mismatch": {"plant": "cartpole-analytic", "runs": 1, "search": {"M": 1}, "init_batch": 512,
                 "parameters": ["pole_mass"], "factors": [0.8], "sysid_samples": [30],
                 "scan": [0.5, 1.0, 2.0]},
    "landscape": {"quick": True, "example": 1},
    "benchmark": {"tasks": ["cartpole-analytic"], "seeds": [0], "runs": 1, "budget": 9600,
                  "methods": [{"name": "zo"}, {"name": "random-search"}], "init_batch": 512},
}


def test_every_registered_experiment_has_a_tiny_config():
    assert set(TINY) == set(experiments.EXPERIMENTS)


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
    config = build_config(exp, "default", [TINY[name]])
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
