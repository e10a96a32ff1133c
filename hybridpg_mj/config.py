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


def flatten(data: Mapping, prefix: str = "") -> dict:
    """``{"search": {"M": 8}, "runs": 4}`` -> ``{"search.M": 8, "runs": 4}`` (dotted keys
    kept as they are)."""
    out: dict = {}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{full}."))
        else:
            out[full] = value
    return out


def nest(flat: Mapping[str, Any], what: str = "") -> dict:
    """``{"search.M": 8}`` -> ``{"search": {"M": 8}}``; later keys win; a key set both as a
    value and as a table is an :class:`InputError` (prefixed by ``what``)."""
    out: dict = {}
    for key, value in flat.items():
        node = out
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise InputError(f"{what}{key}: {part} is set both as a value and as a table")
        if isinstance(node.get(last), dict) and not isinstance(value, Mapping):
            raise InputError(f"{what}{key} is set both as a value and as a table")
        node[last] = value
    return out


def overrides_to_dict(items: Iterable[str]) -> dict:
    """Nested dict of dotted ``KEY=VALUE`` overrides (later ones win)."""
    flat: dict = {}
    for text in items:
        path, value = parse_override(text)
        flat[".".join(path)] = value
    return nest(flat, "--set ")


def load_file(path: Path) -> dict:
    """A TOML or JSON config file as a dict (``.toml`` is TOML, anything else JSON)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InputError(f"--config {path}: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise InputError(f"--config {path}: not UTF-8 text (byte {err.start})") from None
    try:
        if path.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except (ValueError, TypeError, RecursionError) as err:
        raise InputError(f"--config {path}: not valid {path.suffix[1:] or 'JSON'}: "
                         f"{str(err).splitlines()[0] if str(err) else type(err).__name__}"
                         ) from None
    if not isinstance(data, dict):
        raise InputError(f"--config {path}: must hold one table/object of settings, not a "
                         f"{type(data).__name__}")
    return data


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (first paragraph, one line):
    the help text of the command line's flags comes from here."""
    import ast
    import inspect
    import textwrap

    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__[:-1]):
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError, SyntaxError):
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                text = nxt.value.value.strip().split("\n\n")[0]
                docs[node.target.id] = " ".join(text.split())
    return docs


def field_of(cls: type, key: str) -> tuple[type, Any, str]:
    """``(type, owner dataclass, field name)`` of the dotted ``key`` of dataclass ``cls``."""
    owner, *_ = (cls,)
    parts = key.split(".")
    for part in parts[:-1]:
        owner = typing.get_type_hints(owner)[part]
    return typing.get_type_hints(owner)[parts[-1]], owner, parts[-1]


def value_at(config: Any, key: str) -> Any:
    """The value of the dotted ``key`` in a config dataclass instance."""
    for part in key.split("."):
        config = getattr(config, part)
    return config
