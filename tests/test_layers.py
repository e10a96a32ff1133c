"""The rooms of the package and who may use whom (every import, also those inside
functions, read from the source with ``ast``):

    cli -> jobs -> (report, record) -> experiments -> methods -> envs -> core (plants,
    control, rollout, verdict, search, bench, conditions) -> base (errors, jsonio, config,
    interrupts, registry)

``files`` (the disk) is used by jobs, report, record and the command line, never by the
experiments or the core.  No module imports itself back through others (no cycles), and the
experiments compute only: no printing, no files, no flags, no progress bars, no plots, no
recording.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hybridpg_mj"
BASE = {"__init__", "errors", "jsonio", "config", "interrupts", "registry"}
CORE = {"plants", "control", "rollout", "verdict", "search", "bench", "conditions"}
ALLOWED = {
    "base": {"base"},
    "core": {"base", "core"},
    "files": {"base", "files"},
    "envs": {"base", "core", "envs"},
    "methods": {"base", "core", "envs", "methods"},
    "experiments": {"base", "core", "envs", "methods", "experiments"},
    "report": {"base", "core", "methods", "experiments", "files", "report"},
    "record": {"base", "core", "experiments", "files", "record"},
    "jobs": {"base", "core", "experiments", "files", "report", "record", "jobs"},
    "cli": {"base", "core", "methods", "experiments", "files", "report", "record", "jobs",
            "cli"},
    "__main__": {"base", "cli", "__main__"},
}


def room(module: str) -> str:
    """``hybridpg_mj.search.policy_search`` -> ``core``."""
    parts = module.split(".")
    if parts[-1] == "__main__":
        return "__main__"
    top = parts[1] if len(parts) > 1 else "__init__"
    if top in BASE:
        return "base"
    if top in CORE:
        return "core"
    return top


def modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts)
        out[name.removesuffix(".__init__")] = path
    return out


def imports(path: Path) -> set[str]:
    """Every ``hybridpg_mj`` module ``path`` imports, anywhere in the file."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("hybridpg_mj")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.startswith("hybridpg_mj"):
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    known = modules()
    return {m for m in found if m in known}


def test_every_import_follows_the_arrows():
    wrong = []
    for name, path in modules().items():
        r = room(name)
        for target in imports(path):
            if room(target) not in ALLOWED[r]:
                wrong.append(f"{name} ({r}) imports {target} ({room(target)})")
    assert wrong == []


def test_no_recorder_or_report_simulates():
    """A recording and a report show what the result holds: they import no engine, search
    or linearisation (a recording that animates gains asks the experiment's room,
    ``experiments.pendulum.showcase``, for the trajectories; the verdict's outcome names
    are vocabulary)."""
    simulating = ("hybridpg_mj.rollout", "hybridpg_mj.search", "hybridpg_mj.control",
                  "hybridpg_mj.bench")
    wrong = [f"{name} imports {t}" for name, path in modules().items()
             if room(name) in ("record", "report") for t in imports(path)
             if t.startswith(simulating)]
    assert wrong == []


def test_no_cycles():
    graph = {name: {t for t in imports(path) if t != name} for name, path in modules().items()}
    # a package's __init__ importing its own submodules is how lazy registries hand names on
    graph = {n: {t for t in ts if not t.startswith(n + ".")} for n, ts in graph.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(n: str, stack: list[str]) -> None:
        state[n] = 1
        for t in sorted(graph.get(n, ())):
            if state.get(t) == 1:
                cycles.append(" -> ".join(stack[stack.index(t):] + [n, t]) if t in stack
                              else f"{n} -> {t}")
            elif t not in state:
                visit(t, stack + [n])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [])
    assert cycles == []


FORBIDDEN_IN_COMPUTE = {"argparse", "tqdm", "matplotlib", "rerun", "pyarrow"}


COMPUTE = ("experiments", "methods", "envs", "core")


@pytest.mark.parametrize("name", [n for n in modules() if room(n) in COMPUTE])
def test_compute_rooms_do_no_io(name):
    tree = ast.parse(modules()[name].read_text())
    used = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            used |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            used.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("print", "open"):
            used.add(node.func.id + "()")
        elif isinstance(node, ast.Attribute) and node.attr in ("write_text", "write_bytes",
                                                               "mkdir", "unlink"):
            used.add("." + node.attr)
    assert used & (FORBIDDEN_IN_COMPUTE | {"print()", "open()", ".write_text",
                                           ".write_bytes", ".mkdir", ".unlink"}) == set()


def test_the_layer_test_sees_a_wrong_import(tmp_path):
    """The rule is not vacuous: an experiment importing the report is caught."""
    assert "report" not in ALLOWED["experiments"] and room("hybridpg_mj.report.pendulum") == \
        "report"
    assert room("hybridpg_mj.experiments.pendulum") == "experiments"
    probe = tmp_path / "probe.py"
    probe.write_text("from hybridpg_mj.report import pendulum\n")
    assert "hybridpg_mj.report.pendulum" in imports(probe)
