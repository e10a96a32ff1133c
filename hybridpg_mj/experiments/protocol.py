"""One shape for every experiment: config -> run -> report.

An :class:`Experiment` is a frozen ``Config`` dataclass with presets, a pure
``run(config, progress) -> Result`` and a ``report(result, results_dir) -> summary`` that
writes the files.  :func:`resolve_config` turns the command line (``--preset``,
``--config FILE``, shortcut flags, ``--set KEY=VALUE``) into a validated config; the CLI
(``experiments/commands.py``) does the rest the same way for every experiment.

An experiment on a plant may adapt its preset to the plant (``plant_settings``: the task
card's settings for that preset): the layers are applied once to find the plant, then
again on the adapted preset, so the user's file and ``--set`` always win.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridpg_mj.config import from_dict, load_file, overrides_to_dict, to_dict
from hybridpg_mj.errors import InputError


@dataclass(frozen=True)
class Shortcut:
    """A classic flag (``--runs 10``) that sets one config key (``runs``)."""

    flag: str
    key: str
    type: Callable[[str], Any] | None
    """Parser of the flag's value; ``None``: a switch that sets the key to ``True``."""
    help: str


@dataclass(frozen=True)
class Experiment:
    """Everything the generic command path needs to know about one experiment."""

    name: str
    help: str
    config_type: type
    presets: Mapping[str, Callable[[], Any]]
    """Preset name -> a full config."""
    run: Callable[[Any, Callable | None], Any]
    """Pure: ``run(config, progress)``; ``progress`` is the search callback."""
    report: Callable[[Any, Any], dict]
    """``report(result, results_dir)`` writes the files and returns the summary."""
    summarise: Callable[[Any], dict]
    """``summarise(result)`` is the ``summary.json`` object, without writing anything."""
    table: Callable[[dict, Path], str]
    """The text printed at the end."""
    default_out: Callable[[Any], Path]
    iterations: Callable[[Any], int]
    """Length of the progress bar (the search's M)."""
    shortcuts: Sequence[Shortcut] = field(default_factory=tuple)
    plant_settings: Callable[[Any], Mapping] | None = None
    """``plant_settings(config)``: overrides the config's plant needs under its preset
    (:func:`hybridpg_mj.plants.tasks.card_overrides`); ``None``: no plants."""


def build_config(exp: Experiment, preset: str, layers: Sequence[Mapping]) -> Any:
    """The preset adapted to the plant, then ``layers`` (nested override dicts) in order;
    not validated."""
    if preset not in exp.presets:
        raise InputError(f"unknown preset {preset!r} for {exp.name}; choose one of "
                         f"{', '.join(exp.presets)}")

    def layered(base: Any) -> Any:
        for layer in layers:
            if layer:
                base = from_dict(exp.config_type, layer, base=base)
        return base

    config = layered(exp.presets[preset]())
    if exp.plant_settings is None:
        return config
    adapted = exp.plant_settings(config)
    if not adapted:
        return config
    return layered(from_dict(exp.config_type, adapted, base=exp.presets[preset]()))


def resolve_config(exp: Experiment, preset: str, config_file: Path | None,
                   shortcuts: Mapping[str, Any], overrides: Sequence[str]) -> Any:
    """The preset (adapted to the plant), then the file, then the shortcut flags, then
    ``--set``; validated."""
    data: dict = {}
    if config_file is not None:
        data = dict(load_file(config_file))
        kind = data.pop("experiment", exp.name)
        if kind != exp.name:
            raise InputError(f"--config {config_file} is a {kind!r} config, not {exp.name!r}")
    short: dict = {}
    for key, value in shortcuts.items():
        if value is None:
            continue
        node = short
        *head, last = key.split(".")
        for part in head:
            node = node.setdefault(part, {})
        node[last] = value
    config = build_config(exp, preset, [data, short, overrides_to_dict(overrides)])
    config.validate()
    return config


def config_document(exp: Experiment, config: Any) -> dict:
    """The ``config.json`` object: ``{"experiment": name, **config}``."""
    return {"experiment": exp.name, **to_dict(config)}
