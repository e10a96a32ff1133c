"""Settings as Rerun recording properties, and reading them back with Rerun's own reader.

A property ``NAME`` (``/__properties/NAME``) holds one component per leaf of a nested dict,
named by its dotted key (``search.M``).  Scalars (bool, int, float, str) are stored as
themselves; a flat list of numbers as a numeric array (component type ``hybridpg.list``);
anything else (``null``, nested lists, empty containers) as its strict JSON text
(component type ``hybridpg.json``).  :func:`read_properties` inverts this exactly, so the
``config`` property read back equals ``config.json``.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import rerun as rr

from hybridpg_mj.jsonio import jsonable
from hybridpg_mj.record.sinks import TeeStream

LIST_TYPE = "hybridpg.list"
JSON_TYPE = "hybridpg.json"
PROPERTIES = "/__properties/"


def flatten(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` → ``{"a.b": 1}``; a key with a dot keeps its subtree whole."""
    out: dict = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value and "." not in str(key):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def unflatten(flat: dict) -> dict:
    out: dict = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        node = out
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def _is_number_list(value) -> bool:
    if not isinstance(value, list) or not value:
        return False
    kinds = {type(v) for v in value}
    return kinds in ({int}, {float}, {bool})


def as_any_values(tree: dict) -> rr.AnyValues:
    """The components of one property (``tree`` is made JSON-ready first: NaN/inf → null)."""
    values = rr.AnyValues()
    for name, value in flatten(jsonable(tree)).items():
        if isinstance(value, (bool, int, float, str)):
            values.with_component_from_data(name, value)
        elif _is_number_list(value):
            values.with_component_override(name, LIST_TYPE, value)
        else:
            text = json.dumps(value, allow_nan=False)
            values.with_component_override(name, JSON_TYPE, text)
    return values


def send_properties(rec: TeeStream, properties: dict[str, dict]) -> None:
    """Send each ``{name: tree}`` as the recording property ``name``."""
    for name, tree in properties.items():
        rec.send_property(name, as_any_values(tree))


def read_properties(path: Path) -> dict[str, dict]:
    """Every property of the (first) recording in ``path``, decoded (later values win, as in
    the viewer).  ``RecordingInfo`` (name, start time) is under ``"__recording"``."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():  # a killed writer leaves no footer: a scan, not an error
        warnings.simplefilter("ignore")
        reader = RrdReader(path)
        chunks = list(reader.stream())
    flat: dict[str, dict] = {}
    for chunk in chunks:
        entity = chunk.entity_path
        if entity == PROPERTIES.rstrip("/"):
            name = "__recording"
        elif entity.startswith(PROPERTIES):
            name = entity[len(PROPERTIES):]
        else:
            continue
        batch = chunk.to_record_batch()
        target = flat.setdefault(name, {})
        for field in batch.schema:
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") != b"data":
                continue
            key = meta.get(b"rerun:component", field.name.encode()).decode()
            kind = meta.get(b"rerun:component_type", b"").decode()
            for row in batch.column(field.name).to_pylist():
                if row is None:
                    continue
                if kind == LIST_TYPE:
                    target[key] = list(row)
                elif kind == JSON_TYPE:
                    target[key] = json.loads(row[0])
                else:
                    target[key] = row[0] if len(row) == 1 else list(row)
    return {name: unflatten(values) for name, values in flat.items()}
