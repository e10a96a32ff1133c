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

from hybridpg_mj.registry import Entry, Registry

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


def _registry() -> Registry:
    reg: Registry = Registry("method", of_type="hybridpg_mj.methods.protocol:MethodSpec",
                             group=GROUP)
    for name, target in BUILT_IN.items():
        reg.register(Entry(name, target))
    return reg


METHODS = _registry()
"""Every method, built in and registered by other distributions (``hybridpg methods``)."""


def registry() -> dict[str, tuple[str, str]]:
    """Every method: name -> (``"module:attribute"``, where it comes from: ``"built-in"``
    or the distribution that registered it)."""
    return {name: (e.target, e.source) for name, e in METHODS.entries().items()}


def load(name: str):
    """The :class:`~hybridpg_mj.methods.protocol.MethodSpec` registered as ``name`` (an
    :class:`~hybridpg_mj.errors.InputError` for an unknown name or one that does not load)."""
    return METHODS.get(name)
