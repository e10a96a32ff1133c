"""Search methods as plug-ins: the built-in policy search, the baselines, and any method a
third-party package registers.

The registry names each method by a ``"module:SPEC"`` string (a
:class:`~hybridpg_mj.methods.protocol.MethodSpec`), as Gymnasium's ``entry_point``: listing
them imports nothing.  A package outside this one adds methods through the entry-point
group ``hybridpg.methods`` (as pytest plugins do)::

    [project.entry-points."hybridpg.methods"]
    my-method = "my_package.module:SPEC"

Its ``SPEC`` is a ``MethodSpec`` whose ``solve`` follows
:mod:`hybridpg_mj.methods.protocol`; ``hybridpg methods`` lists it, and a benchmark config
names it in ``methods``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from hybridpg_mj.errors import InputError

GROUP = "hybridpg.methods"
"""The entry-point group third-party methods register in."""

BUILT_IN: dict[str, str] = {
    "zo": "hybridpg_mj.methods.zo:ZO",
    "zo-plain": "hybridpg_mj.methods.zo:ZO_PLAIN",
    "zo-natural": "hybridpg_mj.methods.zo:ZO_NATURAL",
    "cma-es": "hybridpg_mj.methods.baselines:CMA_ES",
    "nelder-mead": "hybridpg_mj.methods.baselines:NELDER_MEAD",
    "nelder-mead-adaptive": "hybridpg_mj.methods.baselines:NELDER_MEAD_ADAPTIVE",
    "powell": "hybridpg_mj.methods.baselines:POWELL",
    "random-search": "hybridpg_mj.methods.baselines:RANDOM_SEARCH",
    "ngopt": "hybridpg_mj.methods.nevergrad:NGOPT",
    "tbpsa": "hybridpg_mj.methods.nevergrad:TBPSA",
    "sb3-ars": "hybridpg_mj.methods.sb3:SB3_ARS",
    "sb3-ppo": "hybridpg_mj.methods.sb3:SB3_PPO",
}
"""The methods this package ships: name -> ``"module:attribute"`` of its MethodSpec."""


def registry() -> dict[str, tuple[str, str]]:
    """Every method: name -> (``"module:attribute"``, where it comes from: ``"built-in"``
    or the distribution that registered it)."""
    out = {name: (target, "built-in") for name, target in BUILT_IN.items()}
    for ep in entry_points(group=GROUP):
        if ep.name in out:
            continue  # a plug-in cannot replace a built-in method
        out[ep.name] = (ep.value, ep.dist.name if ep.dist is not None else "unknown")
    return out


def load(name: str):
    """The :class:`~hybridpg_mj.methods.protocol.MethodSpec` registered as ``name``."""
    from hybridpg_mj.interrupts import deferred
    from hybridpg_mj.methods.protocol import MethodSpec

    known = registry()
    if name not in known:
        raise InputError(f"unknown method {name!r}; choose one of {', '.join(known)} "
                         f"(hybridpg methods)")
    target, source = known[name]
    module, _, attr = target.partition(":")
    try:
        with deferred():
            spec = getattr(importlib.import_module(module), attr)
    except Exception as err:  # a plug-in that does not import is named, not a traceback
        raise InputError(f"method {name} ({source}): {target} does not load: "
                         f"{type(err).__name__}: {err}") from None
    if not isinstance(spec, MethodSpec):
        raise InputError(f"method {name} ({source}): {target} is a {type(spec).__name__}, "
                         f"not a MethodSpec")
    return spec
