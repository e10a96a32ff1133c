"""The vocabulary of flags every subcommand shares, and the flags of a config's shortcuts.

A shortcut flag (``--runs``) takes its type, metavar, choices, default and help from the
config field it sets (:class:`~hybridpg_mj.experiments.protocol.Shortcut`), so ``--help``
cannot disagree with the config.  Numbers are parsed strictly here; their ranges are the
config's ``validate()``.
"""

from __future__ import annotations

import argparse
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hybridpg_mj.record.addresses import (
    DEFAULT_CONNECT,
    DEFAULT_SERVE_GRPC_PORT,
    DEFAULT_SERVE_WEB_PORT,
    LOOPBACK,
    Recording,
)


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit status 2 (an ``InputError``)."""

    def error(self, message: str):  # type: ignore[override]
        from hybridpg_mj.errors import InputError

        raise InputError(message)


class HelpFormatter(argparse.HelpFormatter):
    """Each flag's default after its help text (where it has one that is not off/none)."""

    def __init__(self, prog: str):
        super().__init__(prog, max_help_position=32, width=100)
        self._action_max_length = 14  # room for the subcommand names, which argparse omits

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" not in text and action.option_strings
                and default not in (None, False, [], argparse.SUPPRESS)):
            text += " (default: %(default)s)"
        return text


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """Parser of an integer in ``[lo, hi]``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def int_list(lo: int, hi: int) -> Callable[[str], tuple[int, ...]]:
    """Parser of integers in ``[lo, hi]`` written ``0-4`` (a range, both ends included),
    ``0,3,7`` or a mix (``0-2,9``)."""
    one = int_in(lo, hi)

    def parse(text: str) -> tuple[int, ...]:
        out: list[int] = []
        for part in text.split(","):
            first, sep, last = part.strip().partition("-")
            if sep and first:
                a, b = one(first), one(last)
                if b < a:
                    raise argparse.ArgumentTypeError(f"empty range {part!r}")
                if b - a >= 10_000:
                    raise argparse.ArgumentTypeError(f"range {part!r} has more than 10000 "
                                                     f"values")
                out.extend(range(a, b + 1))
            else:
                out.append(one(part.strip()))
        return tuple(out)

    return parse


def number(text: str) -> float:
    """Parser of a finite real number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def seconds(text: str) -> float:
    """Parser of a duration in seconds: finite and > 0."""
    value = number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be finite and > 0 seconds, got {text}")
    return value


def fraction(text: str) -> float:
    """Parser of a number in (0, 1)."""
    value = number(text)
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
    return value


def existing_file(text: str) -> str:
    """Parser of a file that exists (as an absolute path)."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"file not found: {text}")
    return str(path.resolve())


def choice(options: Sequence[Any]) -> Callable[[str], Any]:
    """Parser of one of ``options`` (given as text; integers compared as integers)."""

    def parse(text: str) -> Any:
        for option in options:
            if text == str(option):
                return option
        raise argparse.ArgumentTypeError(f"choose one of {', '.join(map(str, options))}; got "
                                         f"{text!r}")

    return parse


def add_rerun_flags(parser: argparse.ArgumentParser) -> None:
    """``--rerun``, ``--rerun-connect [ADDR]``, ``--rerun-serve``."""
    g = parser.add_argument_group("recording (Rerun)")
    g.add_argument("--rerun", action="store_true",
                   help="write OUT/recording.rrd (incrementally: a killed run leaves the "
                        "iterations done)")
    g.add_argument("--rerun-connect", nargs="?", const=DEFAULT_CONNECT, default=None,
                   metavar="ADDR",
                   help=f"also stream live to a running Rerun viewer at ADDR (HOST:PORT or "
                        f"URL; without ADDR: {DEFAULT_CONNECT}); implies --rerun")
    g.add_argument("--rerun-serve", action="store_true",
                   help=f"also serve the recording live: gRPC on {LOOPBACK}:"
                        f"{DEFAULT_SERVE_GRPC_PORT} and a web viewer on http://{LOOPBACK}:"
                        f"{DEFAULT_SERVE_WEB_PORT}; implies --rerun")


def recording(args: argparse.Namespace) -> Recording:
    """What :func:`add_rerun_flags`'s flags ask to record."""
    return Recording(file=bool(getattr(args, "rerun", False)),
                     connect=getattr(args, "rerun_connect", None),
                     serve=bool(getattr(args, "rerun_serve", False)))


def add_config_flags(p: argparse.ArgumentParser, presets: Sequence[str]) -> None:
    """``--preset``, ``--config``, ``--set``, ``--print-config``: one vocabulary for every
    command that takes a config."""
    g = p.add_argument_group("config (preset, then file, then flags, then --set)")
    g.add_argument("--preset", default="default", choices=list(presets),
                   help="starting config")
    g.add_argument("--config", type=Path, default=None, metavar="FILE",
                   help="a TOML or JSON config (the shape of a run's config.json)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one config key, e.g. --set search.eta=0.002 (repeatable)")
    g.add_argument("--print-config", action="store_true",
                   help="print the resolved config as JSON and exit")


JSON_HELP = "machine-readable: one line of JSON on stdout"
"""What ``--json`` means on every subcommand that has it."""


def add_json_flag(p: argparse.ArgumentParser, human: str) -> None:
    """``--json``: one line of JSON on stdout; without it the human form ``human``."""
    p.add_argument("--json", action="store_true", help=f"{JSON_HELP} (default: {human})")


# ----------------------------------------------------------------------------- task keys

TASK_EXAMPLE = "task.q=[1,1,1,1]"


def add_task_flags(p: argparse.ArgumentParser, keys: Mapping[str, tuple[str, str, str]]
                   ) -> None:
    """The task keys of a tool (``linearize``, ``cost``): ``--set KEY=VALUE`` with the
    experiments' dotted keys, and one shortcut flag per key.  ``keys``: dotted key ->
    (shortcut flag, help, what the default is).  Resolved by :func:`task_values`."""
    g = p.add_argument_group("task (flags, then --set; the experiments' config keys)")
    g.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help=f"override one task key, e.g. --set {TASK_EXAMPLE} "
                        f"(repeatable; keys: {', '.join(keys)}; the value is JSON, null: "
                        f"the default)")
    for key, (flag, text, default) in keys.items():
        g.add_argument(flag, dest=dest(flag), default=None, metavar="JSON",
                       help=f"{text} (= --set {key}=...; default: {default})")


def task_values(args: argparse.Namespace, keys: Mapping[str, tuple[str, str, str]]
                ) -> dict[str, tuple[str, str] | None]:
    """Dotted task key -> ``(name, JSON text)`` of the value given (the shortcut flag, then
    ``--set``: later wins; name is the flag or the key, for error messages), or None (not
    given, or ``null``: the default).  A malformed or unknown ``--set`` is an
    :class:`~hybridpg_mj.errors.InputError` naming the key and the known ones."""
    from hybridpg_mj.errors import InputError

    values: dict[str, tuple[str, str] | None] = {}
    for key, (flag, *_) in keys.items():
        text = getattr(args, dest(flag))
        values[key] = (flag, text) if text is not None else None
    for item in args.set:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise InputError(f"--set {item!r}: expected KEY=VALUE, e.g. {TASK_EXAMPLE}")
        if key not in keys:
            raise InputError(f"unknown config key {key} (known: {', '.join(keys)})")
        values[key] = None if raw.strip() == "null" else (key, raw)
    return values


# ----------------------------------------------------------------------------- shortcuts


def dest(flag: str) -> str:
    """The attribute of a shortcut flag's value on the parsed namespace."""
    return flag.lstrip("-").replace("-", "_")


def _base(tp: Any) -> Any:
    """``int | None`` -> ``int``; other types unchanged."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def add_shortcut(p: argparse.ArgumentParser, s, config_type: type, default_config: Any) -> None:
    """The flag of shortcut ``s`` (a :class:`Shortcut`), typed by its config field: its
    help is the shortcut's (or the field's docstring), then the key it sets and the default
    config's value."""
    from hybridpg_mj.config import field_docs, field_of, value_at

    tp, owner, name = field_of(config_type, s.key)
    base = _base(tp)
    text = s.help or field_docs(owner).get(name, "")
    if s.switch:
        p.add_argument(s.flag, dest=dest(s.flag), action="store_const", const=True,
                       default=None, help=f"{text} (= --set {s.key}=true)")
        return
    metavar = s.key.rsplit(".", 1)[-1].upper()
    if s.choices is not None:
        options = list(s.choices())
        parse = choice(options)
        text += f"; one of: {', '.join(map(str, options))}"
    elif s.file:
        parse, metavar = existing_file, "FILE"
    elif base is int:
        lo, hi = s.bounds or (-(2**63), 2**63 - 1)
        parse, metavar = int_in(lo, hi), "N"
    elif base is float:
        parse, metavar = number, "X"
    elif typing.get_origin(base) is tuple and typing.get_args(base)[0] is int:
        lo, hi = s.bounds or (-(2**63), 2**63 - 1)
        parse, metavar = int_list(lo, hi), "LIST"
    else:
        parse = str
    default = value_at(default_config, s.key)
    shown = "none" if default is None else default
    p.add_argument(s.flag, dest=dest(s.flag), type=parse, default=None, metavar=metavar,
                   help=f"{text} (= --set {s.key}=...; default: {shown})")
