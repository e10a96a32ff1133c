"""The documentation cannot drift from the code: every runner starts (``--help``), and every
``hybridpg`` command line in a ``bash`` block of the README and of ``docs/`` is accepted as
written (experiments with ``--print-config``, which resolves and validates the whole config;
sweeps with ``--print-plan``; the tools on a tiny size)."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from hybridpg_mj.experiments import EXPERIMENTS

ROOT = Path(__file__).resolve().parents[1]
RUNNERS = sorted((ROOT / "runners").glob("*.py"))


@pytest.mark.parametrize("runner", RUNNERS, ids=[r.name for r in RUNNERS])
def test_every_runner_starts(runner):
    proc = subprocess.run([sys.executable, str(runner), "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("usage:") and proc.stderr == ""


@pytest.mark.parametrize("runner", RUNNERS, ids=[r.name for r in RUNNERS])
def test_every_runner_needs_nothing_for_help_and_says_what_is_missing(runner):
    """Under a Python without site-packages (``-S -I``: no numpy, no project) ``--help``
    still works, and a run is one line naming the missing module, exit 2."""
    bare = [sys.executable, "-S", "-I", str(runner)]
    proc = subprocess.run([*bare, "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.startswith("usage:"), proc.stderr
    if "except ImportError as err:" not in runner.read_text():  # needs only the stdlib
        return
    proc = subprocess.run(bare, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "No module named" in proc.stderr


def command_lines(text: str) -> list[str]:
    """The ``hybridpg ...`` commands of the ``bash`` blocks of a Markdown text (with line
    continuations joined; a prefix such as ``.venv/bin/`` or ``cd X &&`` dropped)."""
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        block = block.replace("\\\n", " ")
        for line in block.splitlines():
            for part in re.split(r"&&|;", line):
                part = part.strip()
                m = re.match(r"^(?:\S*/)?hybridpg\s(.*)$", part)
                if m:
                    lines.append(m.group(1).split(" #")[0].strip())
    return lines


def documented() -> list[tuple[str, str]]:
    out = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        out += [(doc.name, line) for line in command_lines(doc.read_text())]
    return out


def test_the_readme_has_commands_to_check():
    names = {shlex.split(c)[0] for _, c in documented() if c}
    assert {"pendulum"} <= names  # the main job is among them


def checked(argv: list[str]) -> list[str] | None:
    """The command as it is checked (None: it cannot be checked without its own files)."""
    if not argv:
        return argv
    head = argv[0]
    if head in EXPERIMENTS:
        return [a for a in argv if a not in ("--rerun", "--rerun-serve")] + ["--print-config"]
    if head == "sweep":
        return argv + ["--print-plan"]
    if head == "bench":
        return [head, "--batch", "8", "--steps", "10", *[a for a in argv[1:] if a == "--json"]]
    if head == "plot":
        return None  # needs a results directory
    return argv


@pytest.mark.parametrize("where, line", documented(),
                         ids=[f"{w}:{c[:60]}" for w, c in documented()])
def test_documented_command_is_accepted(where, line, tmp_path):
    argv = checked(shlex.split(line))
    if argv is None:
        pytest.skip("needs a finished results directory")
    proc = subprocess.run([sys.executable, "-m", "hybridpg_mj", *argv], capture_output=True,
                          text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, f"{where}: hybridpg {line}\n{proc.stderr}"


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces -> -."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    return {_slug(m.group(1)) for m in re.finditer(r"^#+ (.+)$", path.read_text(), re.M)}


def test_every_link_and_anchor_in_the_docs_and_docstrings_exists():
    """Links between the Markdown files (and the ``docs/FILE.md#anchor`` pointers in the
    package's docstrings and messages) name files and headings that exist."""
    root = Path(__file__).resolve().parents[1]
    wrong = []
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+://", target):
                continue
            file, _, anchor = target.partition("#")
            dest = (page.parent / file) if file else page
            if not dest.exists():
                wrong.append(f"{page.name}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                wrong.append(f"{page.name}: {target} (no such heading)")
    for source in sorted((root / "hybridpg_mj").rglob("*.py")):
        for file, anchor in re.findall(r"(docs/[\w.]+\.md|README\.md)#([\w-]+)",
                                       source.read_text()):
            if anchor not in _anchors(root / file):
                wrong.append(f"{source.relative_to(root)}: {file}#{anchor}")
    assert wrong == []
