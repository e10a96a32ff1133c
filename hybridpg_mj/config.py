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
import os
import re
import stat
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
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key, value in data.items():
        if key not in fields:
            known = ", ".join(fields)
            name = f"{prefix}{key}"
            raise InputError(f"unknown config key {name if len(name) <= 80 else short_repr(name)}"
                             f" (known: {known})")
        sub = _dataclass_of(hints[key])
        if sub is not None and isinstance(value, Mapping):
            _check_keys(sub, value, f"{prefix}{key}.")


def _dataclass_of(hint: Any) -> type | None:
    """The dataclass a field holds (``X`` or ``X | None``), else ``None``."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return hint
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if len(args) == 1 and isinstance(args[0], type) and dataclasses.is_dataclass(args[0]):
        return args[0]
    return None


_HINTS: dict[type, dict] = {}


def _hints(cls: type) -> dict:
    """``typing.get_type_hints(cls)``, resolved once per class (a sweep plans thousands)."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def from_dict(cls: type[C], data: Mapping, base: C | None = None) -> C:
    """Build ``cls`` from ``data`` (missing keys from ``base`` or the defaults), strictly typed.

    Nested tables are merged field by field into ``base``'s nested configs.
    """
    data = expand_named(cls, data)
    _check_keys(cls, data)
    check_values(data)
    merged = _merge(to_dict(base) if base is not None else {}, data)
    from pydantic import ValidationError

    try:
        return _adapter(cls).validate_json(json.dumps(merged), strict=True)
    except ValidationError as err:
        e = err.errors()[0]
        key = ".".join(str(p) for p in e["loc"])
        raise InputError(f"config key {key}: {e['msg'].lower()} (got "
                         f"{short_repr(e.get('input'))})") from None


def expand_named(cls: type, data: Mapping) -> Mapping:
    """``data`` with every value that names a preset of a nested config (a string where a
    dataclass with a ``from_name`` is expected, e.g. ``condition = "spread+noisy"``)
    replaced by that preset's table."""
    if not isinstance(data, Mapping) or not dataclasses.is_dataclass(cls):
        return data
    hints = _hints(cls)
    out = dict(data)
    for key, value in data.items():
        sub = hints.get(key)
        if not (isinstance(sub, type) and dataclasses.is_dataclass(sub)):
            continue
        if isinstance(value, str) and hasattr(sub, "from_name"):
            out[key] = sub.from_name(value)
        elif isinstance(value, Mapping):
            out[key] = expand_named(sub, value)
    return out


_ADAPTERS: dict[type, Any] = {}


def _adapter(cls: type):
    """pydantic's ``TypeAdapter`` of ``cls``, built once (building one costs ~10 ms)."""
    if cls not in _ADAPTERS:
        from pydantic import TypeAdapter

        _ADAPTERS[cls] = TypeAdapter(cls)
    return _ADAPTERS[cls]


MAX_DEPTH = 16
"""The deepest nesting of tables and lists any setting takes (configs are at most 4 deep)."""
MAX_INT = 2**63 - 1
"""The largest integer any setting takes (seeds: 0..2⁶³−1)."""


def check_values(data: Any, key: str = "") -> None:
    """:class:`InputError` for a value no setting takes, before any type check: nesting
    deeper than :data:`MAX_DEPTH`, an integer outside ±:data:`MAX_INT`."""
    stack = [(data, key, 0)]
    while stack:
        value, where, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise InputError(f"config key {where or '(top)'}: nested deeper than {MAX_DEPTH} "
                             f"levels")
        if isinstance(value, Mapping):
            stack += [(v, f"{where}.{k}" if where else str(k), depth + 1)
                      for k, v in value.items()]
        elif isinstance(value, (list, tuple)):
            stack += [(v, where, depth + 1) for v in value]
        elif isinstance(value, int) and not isinstance(value, bool) and abs(value) > MAX_INT:
            raise InputError(f"config key {where or '(top)'}: the integer {short_repr(value)} "
                             f"is outside the range any setting takes (|n| <= 2**63 - 1)")


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a huge input never fills the screen)."""
    try:
        text = repr(value)
    except ValueError:  # an int too long to print
        return "a number with too many digits"
    return text if len(text) <= limit else f"{text[: limit - 5]} ...{text[-1]}"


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
        raise InputError(f"--set {short_repr(text)}: expected KEY=VALUE, e.g. "
                         f"search.eta=0.002")
    key = key.strip()
    if len(raw) > MAX_VALUE_CHARS:
        raise InputError(f"--set {short_repr(key)}: the value has {len(raw):,} characters, "
                         f"more than any setting takes ({MAX_VALUE_CHARS:,})")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    except (ValueError, RecursionError):  # an integer of > 4300 digits, or deep nesting
        raise InputError(f"--set {short_repr(key)}: the value is nested too deeply or has a "
                         f"number with too many digits") from None
    check_values(value, key)
    return key.split("."), value


MAX_VALUE_CHARS = 100_000
"""The longest ``--set`` value accepted."""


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


def load_file(path: Path, what: str = "--config") -> dict:
    """A TOML or JSON config file as a dict (``.toml`` is TOML, anything else JSON): a
    regular UTF-8 file of at most 16 MiB, nested at most :data:`MAX_DEPTH` deep."""
    path = Path(path)
    text = read_user_file(path, what)
    try:
        if path.suffix == ".toml":
            import tomllib

            data = tomllib.loads(text)
        else:
            data = json.loads(text)
    except (ValueError, TypeError, RecursionError) as err:
        raise InputError(f"{what} {path}: not valid {path.suffix[1:] or 'JSON'}: "
                         f"{str(err).splitlines()[0] if str(err) else type(err).__name__}"
                         ) from None
    if not isinstance(data, dict):
        raise InputError(f"{what} {path}: must hold one table/object of settings, not a "
                         f"{type(data).__name__}")
    check_values(data)
    return data


MAX_READ_BYTES = 16 * 2**20
"""The largest file a reader of user input (``--config``, a sweep file) accepts."""


def read_user_file(path: Path, what: str) -> str:
    """The UTF-8 text of a file the user named (``--config``, a sweep file): a regular file
    of at most :data:`MAX_READ_BYTES`; every problem is one :class:`InputError` naming it."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise InputError(f"{what} {path}: {err.strerror or err}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise InputError(f"{what} {path}: not a regular file")
        if st.st_size > MAX_READ_BYTES:
            raise InputError(f"{what} {path}: {st.st_size:,} bytes, more than the "
                             f"{MAX_READ_BYTES // 2**20} MiB a settings file may have")
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(MAX_READ_BYTES + 1)
    except OSError as err:
        raise InputError(f"{what} {path}: {err.strerror or err}") from None
    finally:
        os.close(fd)
    if len(data) > MAX_READ_BYTES:
        raise InputError(f"{what} {path}: more than {MAX_READ_BYTES // 2**20} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{what} {path}: not UTF-8 text (byte {err.start})") from None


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


_IDENTIFIER = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")


def identifier(text: str, what: str) -> str:
    """``text`` if it is a plain name (letters, digits, ``_.+-``, no path separator, not
    ``..``), else an :class:`InputError` naming ``what``: names that become parts of a
    default output path."""
    if not _IDENTIFIER.fullmatch(text) or ".." in text:
        raise InputError(f"{what} must be a plain name (letters, digits, _ . + -), got "
                         f"{text!r}")
    return text
