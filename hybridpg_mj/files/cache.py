"""The user's cache of reference optima (``K*``): one small JSON file per optimum.

``K*`` is BFGS from several starts on the exact cost: 15 of the 17 s of a one-run,
one-iteration pendulum run.  It is a function of the plant, the task, the verdict and the
code, so it is kept, keyed by the sha256 of all of those (the experiment's key, see
:func:`hybridpg_mj.experiments.common.optimum_key`, and :func:`code_version`: the source of
the rooms that compute it, the shipped models and the versions of MuJoCo, numpy and scipy).

Where: ``$HYBRIDPG_CACHE_DIR``, else ``$XDG_CACHE_HOME/hybridpg_mj``, else
``~/.cache/hybridpg_mj``, in ``optima/``.  Each file is written aside and renamed in
(:func:`~hybridpg_mj.files.fs.write_bytes`), so concurrent runs that compute the same
optimum each write the same bytes whole, and a reader sees a whole file or none; a file
that is not a record is ignored (computed again and replaced).  ``--no-cache`` (or
``HYBRIDPG_NO_CACHE=1``) computes every time and writes nothing.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from hybridpg_mj.files import fs
from hybridpg_mj.jsonio import dumps


def cache_root() -> Path:
    """The user's cache directory of this tool."""
    if os.environ.get("HYBRIDPG_CACHE_DIR"):
        return Path(os.environ["HYBRIDPG_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hybridpg_mj"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """sha256 of what computes an optimum: the source files of the core rooms and of the
    experiments, the shipped MJCF models, and the numerical libraries' versions."""
    import mujoco
    import numpy
    import scipy

    package = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(f"{mujoco.__version__} {numpy.__version__} {scipy.__version__}"
                       .encode())
    parts = ["plants", "control", "search", "experiments", "rollout.py", "verdict.py",
             "models"]
    for part in parts:
        root = package / part
        files = sorted(root.rglob("*")) if root.is_dir() else [root]
        for f in files:
            if f.suffix in (".py", ".xml") and f.is_file():
                h.update(str(f.relative_to(package)).encode() + b"\0" + f.read_bytes())
    models = Path(str(package.parent / "models"))  # the source tree's models/ (editable)
    for f in sorted(models.glob("*.xml")) if models.is_dir() else []:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


class DiskMemo:
    """:class:`~hybridpg_mj.experiments.common.Memo` in ``root/optima``."""

    def __init__(self, root: Path | None = None):
        self.dir = Path(root or cache_root()) / "optima"

    def _path(self, key: str) -> Path:
        return self.dir / f"{hashlib.sha256((key + code_version()).encode()).hexdigest()}.json"

    def get(self, key: str) -> dict | None:
        rec = fs.read_own_json(self._path(key), limit=2**20)
        return rec if isinstance(rec, dict) else None

    def put(self, key: str, value: dict) -> None:
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            fs.write_bytes(self._path(key), dumps(value) + "\n")
        except (OSError, ValueError):
            pass  # a read-only or full cache: the run goes on, it computes next time too


def enabled(no_cache: bool = False) -> bool:
    """Whether runs use the cache (``--no-cache`` or ``HYBRIDPG_NO_CACHE=1``: no)."""
    return not no_cache and os.environ.get("HYBRIDPG_NO_CACHE", "") in ("", "0")

