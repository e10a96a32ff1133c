"""One vocabulary of flags across subcommands: the experiments' ``--set task.*`` keys on the
tools, ``--json`` = one line of JSON on stdout everywhere, every flag documented, and
``--print-plan`` reading as the sweep file says."""

import argparse
import json

import pytest

from hybridpg_mj.cli import build_parser, flags, main

K = "[[-0.221, 13.316, -4.104, 9.524]]"  # a stabilising gain of cartpole
TOOLS = ("linearize", "cost", "plants", "bench", "methods")
METAVARS = {"N", "S", "X", "FILE", "JSON", "KEY=VALUE", "PLANT", "INTEGRATOR", "JOB", "METHOD"}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_set_task_x0_on_cost_is_exactly_the_x0_flag(capsys):
    x0 = "[0.3, -0.2, 0.1, 0.0]"
    by_flag = run(capsys, "cost", "--K", K, "--x0", x0, "--json")
    by_set = run(capsys, "cost", "--K", K, "--set", f"task.x0={x0}", "--json")
    assert by_flag[0] == by_set[0] == 0
    assert by_flag[1] == by_set[1]
    assert json.loads(by_set[1])["cost"] != json.loads(run(capsys, "cost", "--K", K,
                                                           "--json")[1])["cost"]


def test_set_task_q_on_linearize_is_exactly_the_q_flag(capsys):
    q = "[1, 2, 3, 4]"
    by_flag = run(capsys, "linearize", "--q", q, "--json")
    by_set = run(capsys, "linearize", "--set", f"task.q={q}", "--json")
    assert by_flag[0] == by_set[0] == 0 and by_flag[1] == by_set[1]
    assert by_set[1] != run(capsys, "linearize", "--json")[1]


def test_set_wins_over_the_flags_and_null_is_the_default(capsys):
    plain = run(capsys, "cost", "--K", K, "--json")[1]
    wanted = run(capsys, "cost", "--K", K, "--x0", "[0.1, 0.1, 0, 0]", "--r", "[2]",
                 "--json")[1]
    both = run(capsys, "cost", "--K", K, "--x0", "[0.5, 0.5, 0, 0]", "--r", "[9]",
               "--set", "task.x0=[0.1, 0.1, 0, 0]", "--set", "task.r=[2]", "--json")[1]
    assert both == wanted
    assert run(capsys, "cost", "--K", K, "--x0", "[0.5, 0.5, 0, 0]", "--set", "task.x0=null",
               "--json")[1] == plain


@pytest.mark.parametrize("argv, needle", [
    (["cost", "--K", K, "--set", "task.foo=1"], "unknown config key task.foo (known: "
                                                "task.x0, task.q, task.r)"),
    (["cost", "--K", K, "--set", "search.eta=0.002"], "unknown config key search.eta"),
    (["linearize", "--set", "task.qq=[1]"], "unknown config key task.qq (known: task.q, "
                                            "task.r)"),
    (["linearize", "--set", "task.x0=[1, 1, 1, 1]"], "known: task.q, task.r"),
    (["cost", "--K", K, "--set", "task.x0"], "expected KEY=VALUE"),
    (["cost", "--K", K, "--set", "task.x0=abc"], "task.x0 is not a JSON array"),
    (["cost", "--K", K, "--set", "task.x0=[1, 2]"], "task.x0 must have shape [4]"),
    (["cost", "--K", K, "--set", "task.x0=[0, 0, 0, 0]"], "task.x0 is the equilibrium"),
    (["linearize", "--set", "task.q=[1, 1, 1, -1]"], "semidefinite"),
])
def test_bad_set_is_one_line_on_stderr_and_exit_2(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert len(err.splitlines()) == 1 and err.startswith("hybridpg: error: ") and needle in err


JSON_RUNS = {
    "linearize": ["linearize"],
    "cost": ["cost", "--K", K],
    "plants": ["plants"],
    "bench": ["bench", "--batch", "8", "--steps", "10", "--threads", "1"],
    "methods": ["methods"],
}


@pytest.mark.parametrize("tool", TOOLS)
def test_json_is_exactly_one_line_that_parses(capsys, tool):
    code, out, _ = run(capsys, *JSON_RUNS[tool], "--json")
    assert code == 0 and out.endswith("\n") and len(out.splitlines()) == 1
    assert isinstance(json.loads(out), dict)


@pytest.mark.parametrize("tool", ["linearize", "cost"])
def test_default_output_of_linearize_and_cost_is_indented_json(capsys, tool):
    code, out, _ = run(capsys, *JSON_RUNS[tool])
    assert code == 0 and len(out.splitlines()) > 1 and out.startswith("{\n  \"")
    one_line = run(capsys, *JSON_RUNS[tool], "--json")[1]
    assert json.loads(out) == json.loads(one_line)


def test_default_output_of_plants_is_four_lines_per_card_and_one_per_preset(capsys):
    from hybridpg_mj.plants import TASKS

    code, out, _ = run(capsys, "plants")
    lines = out.splitlines()
    names = [line.split()[0] for line in lines if not line.startswith(" ")]
    assert code == 0 and names == list(TASKS)
    presets = sum(len(card.settings) for card in TASKS.values())
    assert len(lines) == 4 * len(TASKS) + presets
    assert sum(line.lstrip().startswith("with preset ") for line in lines) == presets


def test_default_output_of_bench_is_one_key_value_per_line(capsys):
    code, out, _ = run(capsys, *JSON_RUNS["bench"])
    one_line = json.loads(run(capsys, *JSON_RUNS["bench"], "--json")[1])
    keys = [line.split(":")[0].strip() for line in out.splitlines()]
    assert code == 0 and keys == list(one_line)
    assert all(": " in line for line in out.splitlines())


def _tool_parsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {name: sub.choices[name] for name in TOOLS}


@pytest.mark.parametrize("tool", TOOLS)
def test_every_tool_flag_has_help_metavar_choices_and_default(tool):
    p = _tool_parsers()[tool]
    formatter = flags.HelpFormatter(tool)
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = action.option_strings[0]
        assert action.help, f"{tool} {name}: no help"
        if action.nargs == 0:  # a switch
            continue
        assert action.metavar in METAVARS, f"{tool} {name}: metavar {action.metavar!r}"
        if action.choices is not None:
            assert "one of: " + ", ".join(action.choices) in action.help, name
        if not action.required and not isinstance(action, argparse._AppendAction):
            assert "default" in formatter._get_help_string(action), f"{tool} {name}"
        if action.default not in (None, False, []):
            assert f"default: {action.default}" in formatter._get_help_string(action) % {
                "default": action.default}, name


def test_json_means_one_thing_everywhere():
    for tool, p in _tool_parsers().items():
        (action,) = [a for a in p._actions if "--json" in a.option_strings]
        assert action.help.startswith(flags.JSON_HELP + " (default: "), tool


def test_shortcuts_name_their_set_key():
    parsers = _tool_parsers()
    for tool, keys in (("linearize", ("q", "r")), ("cost", ("x0", "q", "r"))):
        helps = {a.option_strings[0]: a.help for a in parsers[tool]._actions}
        for key in keys:
            assert f"(= --set task.{key}=...;" in helps[f"--{key}"], (tool, key)


def test_print_plan_shows_runs_per_method(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_text('[[experiment]]\nkind = "pendulum"\nruns = 4\nset = { "search.M" = 8 }\n'
                    'grid = { "search.eta" = [5e-4, 1e-3] }\n'
                    '[[experiment]]\nkind = "synthetic"\nruns = 3\nells = [0.0, 0.02]\n'
                    'set = { "search.M" = 8 }\n')
    code, out, _ = run(capsys, "sweep", str(path), "--out", str(tmp_path / "o"),
                       "--print-plan")
    lines = out.splitlines()
    assert code == 0 and len(lines) == 4 and lines[-1].startswith("3 units")
    assert all("  runs=4 per method (8 in all)  " in line for line in lines[:2])
    assert "  runs=3 per method x 2 ells (12 in all)  " in lines[2]
    assert "runs=8" not in out and not (tmp_path / "o").exists()


def test_a_config_value_never_becomes_a_path_outside_results(tmp_path, monkeypatch, capsys):
    """The default --out is built from plain names only: a preset that would climb out of
    the working directory is refused, one line, nothing written anywhere."""
    from hybridpg_mj.cli import main

    cwd = tmp_path / "a" / "b" / "cwd"
    cwd.mkdir(parents=True)
    monkeypatch.chdir(cwd)
    code = main(["pendulum", "--set", "preset=../../../../ESCAPED", "--runs", "1",
                 "--iterations", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "is not a preset of pendulum" in err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "cwd"]
