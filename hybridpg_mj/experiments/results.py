"""Result files shared by the experiments: a results directory written all or nothing.

``ResultsDir`` writes into a hidden temporary directory beside the target and moves it
into place only when every file is written, so an error or an interrupt never leaves a
half-written results directory.  A non-empty target is refused unless ``force``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import dumps, write_json


def check_out_dir(out: Path, force: bool) -> Path:
    """Refuse a non-empty ``out`` unless ``force``, a file in its place or on its path, the
    root, and a path whose nearest existing ancestor is not writable.  Returns it resolved."""
    out = Path(out).expanduser().resolve()
    if out.parent == out:
        raise InputError(f"--out {out} is the root of the file system")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise InputError(f"--out {out} is not empty; pass --force to overwrite it")
    ancestor = out.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"--out {out}: {ancestor} is a file, not a directory")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: {ancestor} is not writable")
    return out


class ResultsDir:
    """Context manager: ``with ResultsDir(out, force) as d: d.json("summary.json", obj)``."""

    def __init__(self, out: Path, force: bool = False):
        self.out = check_out_dir(out, force)
        self.path: Path | None = None
        self._made: list[Path] = []  # parent directories this writer created

    def __enter__(self) -> ResultsDir:
        missing = [a for a in reversed(self.out.parents) if not a.exists()]
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._made = missing
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=self.out.parent))
        umask = os.umask(0)
        os.umask(umask)
        self.path.chmod(0o777 & ~umask)  # mkdtemp makes it private; results are not
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.path is not None
        if exc_type is not None:
            shutil.rmtree(self.path, ignore_errors=True)
            for made in reversed(self._made):  # leave the tree as it was
                if made.is_dir() and not any(made.iterdir()):
                    made.rmdir()
            return
        if self.out.exists():
            trash = self.out.with_name(f".{self.out.name}.old")
            shutil.rmtree(trash, ignore_errors=True)
            self.out.rename(trash)
            self.path.rename(self.out)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            self.path.rename(self.out)

    def file(self, name: str) -> Path:
        """Path of ``name`` inside the (temporary) directory being written."""
        assert self.path is not None
        return self.path / name

    def json(self, name: str, obj: Any) -> None:
        write_json(self.file(name), obj)

    def jsonl(self, name: str, rows: list[Any]) -> None:
        with self.file(name).open("w") as fh:
            for row in rows:
                fh.write(dumps(row) + "\n")


def check_run_settings(runs: int, seed: int, search) -> None:
    """The settings every experiment shares: ``runs >= 1``, ``seed >= 0``, a valid search."""
    if runs < 1:
        raise InputError(f"runs must be >= 1, got {runs}")
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    try:
        search.validate()
    except ValueError as err:
        raise InputError(str(err)) from None


def quantile(values: np.ndarray, q: float) -> float:
    """Quantile without interpolation (a value of some run; ``±inf`` values allowed)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan")
    return float(np.quantile(values, q, method="inverted_cdf"))


def load_jsonl(path: Path) -> list[dict]:
    """Read a ``.jsonl`` file back (for tests and the recording)."""
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line]
