"""Experiment configs as data: frozen dataclasses <-> JSON-ready dicts, files and overrides.

The dataclasses are the one source of truth.  Three ways to set a field, applied in this
order: a named preset (a full config), a file (``--config FILE``, TOML or JSON, the same
shape as the ``config.json`` a run writes), and dotted overrides (``--set
search.eta=0.002``).  Types are checked strictly by pydantic (a string is not a number, a
boolean is not an integer); unknown keys are refused; ranges are checked by each config's
``validate()``.  Every error is an :class:`~hybridpg_mj.errors.InputError` naming the key.

``to_dict`` writes ``None`` for "none" (e.g. ``search.max_step``: no clipping): config
files never need a non-finite number.
"""

from __future__ import annotations

import dataclasses
import json
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from hybridpg_mj.errors import InputError
from hybridpg_mj.jsonio import jsonable

C = TypeVar("C")


def to_dict(config: Any) -> dict:
    """A config dataclass as a JSON-ready dict (nested dataclasses as dicts)."""
    return jsonable(dataclasses.asdict(config))


def _check_keys(cls: type, data: Mapping, prefix: str = "") -> None:
    """Refuse keys that are not fields of ``cls`` (recursively into nested dataclasses)."""
    if not isinstance(data, Mapping):
        raise InputError(f"{prefix.rstrip('.') or 'config'} must be a table/object, "
                         f"got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in fields:
            known = ", ".join(fields)
            raise InputError(f"unknown config key {prefix}{key} (known: {known})")
        sub = hints[key]
        if dataclasses.is_dataclass(sub) and isinstance(value, Mapping):
            _check_keys(sub, value, f"{prefix}{key}.")


def from_dict(cls: type[C], data: Mapping, base: C | None = None) -> C:
    """Build ``cls`` from ``data`` (missing keys from ``base`` or the defaults), strictly typed.

    Nested tables are merged field by field into ``base``'s nested configs.
    """
    _check_keys(cls, data)
    merged = _merge(to_dict(base) if base is not None else {}, data)
    from pydantic import TypeAdapter, ValidationError

    try:
        return TypeAdapter(cls).validate_json(json.dumps(merged), strict=True)
    except ValidationError as err:
        e = err.errors()[0]
        key = ".".join(str(p) for p in e["loc"])
        raise InputError(f"config key {key}: {e['msg'].lower()} (got {e.get('input')!r})"
                         ) from None


def _merge(base: dict, data: Mapping) -> dict:
    out = dict(base)
    for key, value in data.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """``"search.eta=0.002"`` -> ``(["search", "eta"], 0.002)``; the value is JSON if it
    parses as JSON (numbers, lists, true/false, null), else the bare string."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise InputError(f"--set {text!r}: expected KEY=VALUE, e.g. search.eta=0.002")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip().split("."), value


def overrides_to_dict(items: Iterable[str]) -> dict:
    """Nested dict of dotted ``KEY=VALUE`` overrides (later ones win)."""
    out: dict = {}
    for text in items:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"--set {text!r}: {part} is set as a value and a table")
        node[path[-1]] = value
    return out


def load_file(path: Path) -> dict:
    """A TOML or JSON config file as a dict (``.toml`` is TOML, anything else JSON)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise InputError(f"--config {path}: {err.strerror or err}") from None
    try:
        if path.suffix == ".toml":
            import tomllib

            return tomllib.loads(text)
        return json.loads(text)
    except (ValueError, TypeError) as err:
        raise InputError(f"--config {path}: not valid {path.suffix[1:] or 'JSON'}: "
                         f"{str(err).splitlines()[0]}") from None
