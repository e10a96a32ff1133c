"""Strict JSON: numpy to plain Python, non-finite numbers to ``null``, ``allow_nan=False``.

A value that may be non-finite is always written beside an explicit flag (for example
``{"cost": null, "stabilised": false}``), so ``null`` is never ambiguous.  Text only: the
files are written by :mod:`hybridpg_mj.files` (``fs.write_json``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np


def jsonable(obj: Any) -> Any:
    """Convert ``obj`` to JSON-ready Python; NaN and ±inf become ``None``."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return jsonable(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def dumps(obj: Any, indent: int | None = None) -> str:
    """Strict JSON text of ``obj`` (raises on anything :func:`jsonable` cannot make finite)."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False, sort_keys=False)
