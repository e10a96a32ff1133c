"""Named things, loaded when used: one ``load("module:attr")`` and one typed
:class:`Registry` for the experiments, the methods and the command line's commands.

An entry names its object by a ``"module:attribute"`` string, as Gymnasium's ``EnvSpec``
names an environment's ``entry_point``: listing a registry imports nothing, and
:meth:`Registry.get` imports one entry's module when it is asked for (with SIGINT and
SIGTERM held back, so that a signal never leaves numpy, MuJoCo or matplotlib half-imported).
A registry with an entry-point ``group`` also lists what other installed distributions
register there; they can add names, never replace one of this package's.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from hybridpg_mj.errors import InputError

T = TypeVar("T")


def load(target: str) -> Any:
    """The object ``"module:attribute"`` names (``"module"``: the module itself), imported
    with signals held back."""
    from hybridpg_mj.interrupts import deferred

    module, _, attr = target.partition(":")
    with deferred():
        mod = importlib.import_module(module)
    return getattr(mod, attr) if attr else mod


@dataclass(frozen=True)
class Entry:
    """One registered name: what it loads and where it comes from."""

    name: str
    target: str
    """``"module:attribute"`` of the object."""
    source: str = "built-in"
    """``"built-in"`` or the distribution that registered it."""


E = TypeVar("E", bound=Entry)


class Registry(Generic[T]):
    """Names → entries → objects of type ``T`` (``kind`` names them in messages;
    ``of_type``, a type or its ``"module:attribute"``, is checked on load; ``group`` is an
    entry-point group to merge)."""

    def __init__(self, kind: str, of_type: type | str | None = None,
                 group: str | None = None):
        self.kind = kind
        self.of_type = of_type
        self.group = group
        self._entries: dict[str, Entry] = {}

    def register(self, entry: E) -> E:
        """Add ``entry``; a name registered twice is an error (returns the entry)."""
        if entry.name in self._entries:
            raise ValueError(f"{self.kind} {entry.name!r} is registered twice")
        self._entries[entry.name] = entry
        return entry

    def entries(self) -> dict[str, Entry]:
        """Every entry, this package's first, then those of the entry-point group (a plug-in
        that names a registered one is left out: it cannot replace it)."""
        out = dict(self._entries)
        if self.group is not None:
            from importlib.metadata import entry_points

            for ep in entry_points(group=self.group):
                if ep.name not in out:
                    out[ep.name] = Entry(ep.name, ep.value,
                                         ep.dist.name if ep.dist is not None else "unknown")
        return out

    def names(self) -> list[str]:
        return list(self.entries())

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __contains__(self, name: object) -> bool:
        return name in self._entries or (self.group is not None and name in self.entries())

    def entry(self, name: str) -> Entry:
        """The entry of ``name`` (an :class:`InputError` naming the choices if unknown)."""
        entries = self._entries if name in self._entries else self.entries()
        if name not in entries:
            raise InputError(f"unknown {self.kind} {name!r}; choose one of "
                             f"{', '.join(self.entries())}")
        return entries[name]

    def get(self, name: str) -> T:
        """The object ``name`` registers, imported now; an entry that does not import, or
        gives an object of the wrong type, is one :class:`InputError` naming it."""
        e = self.entry(name)
        try:
            obj = load(e.target)
        except Exception as err:  # a plug-in that does not import is named, not a traceback
            raise InputError(f"{self.kind} {name} ({e.source}): {e.target} does not load: "
                             f"{type(err).__name__}: {err}") from None
        of_type = load(self.of_type) if isinstance(self.of_type, str) else self.of_type
        if of_type is not None and not isinstance(obj, of_type):
            raise InputError(f"{self.kind} {name} ({e.source}): {e.target} is a "
                             f"{type(obj).__name__}, not a {of_type.__name__}")
        return obj
