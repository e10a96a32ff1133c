"""One shape for every experiment: a config, a pure ``run``, a pure ``summarise``.

An :class:`Experiment` is what one experiment module declares at its end as ``SPEC``: its
frozen ``Config`` dataclass with presets, ``run(config, progress) -> Result`` (compute only:
no print, no files) and ``summarise(result) -> dict`` (the ``summary.json`` object; pure
formatting of what ``run`` measured).  The files, figures and tables of a result are the
report's (:mod:`hybridpg_mj.report`), the flags the command line's (:mod:`hybridpg_mj.cli`).

:func:`resolve_config` turns the layers a user gives (a preset, a config file, shortcut
flags, ``--set KEY=VALUE``) into a validated config.  An experiment on a plant may adapt its
preset to the plant (``plant_settings``: the task card's settings for that preset): the
layers are applied once to find the plant, then again on the adapted preset, so the user's
file and ``--set`` always win.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridpg_mj.config import (  # noqa: F401  (identifier: the experiments' name rule)
    from_dict,
    identifier,
    load_file,
    nest,
    overrides_to_dict,
    to_dict,
)
from hybridpg_mj.errors import InputError


@dataclass(frozen=True)
class Shortcut:
    """A classic flag (``--runs 10``) that sets one config key (``runs``).

    The command line derives the flag's type, metavar, choices and default from the config
    field ``key`` names; ``choices`` lists the values of a string key where the field's type
    does not."""

    flag: str
    key: str
    help: str
    switch: bool = False
    """A flag without a value that sets the key to ``True``."""
    choices: Callable[[], Sequence[Any]] | None = None
    """The accepted values, looked up when the flag is built (plants, integrators)."""
    file: bool = False
    """The value names a file that must exist (stored as an absolute path)."""
    bounds: tuple[int, int] | None = None
    """Inclusive range of an integer value, checked when the flag is parsed."""


MIN_AVAILABLE = 0.02
"""Below this available improvement ``(C(K_lin) − C*) / C(K_lin)`` a task ranks nothing:
the results say so (:func:`little_to_gain`)."""


def little_to_gain(task: str, available: float, condition: str, key: str = "condition"
                   ) -> list[str]:
    """One notice if ``task`` leaves less than :data:`MIN_AVAILABLE` of ``C(K_lin)`` to
    gain under ``condition``, else none (``key``: the setting that names the condition)."""
    if not available < MIN_AVAILABLE:
        return []
    hint = (f"a distribution of initial states (--set {key}=spread)" if condition == "paper"
            else f"a wider spread (--set {key}.initial.spread=[...])")
    return [f"{task} under condition {condition} leaves {100 * available:.3g} % of C(K_lin) "
            f"to gain (below {100 * MIN_AVAILABLE:g} %): its runs rank little; {hint} or "
            f"another x0 may give more (docs/benchmark.md#conditions)"]


FAILED_RUNS = 3
"""The exit status of a command whose results are written but some of whose runs failed
(a method that raised, hung, died or broke the protocol), as ``hybridpg sweep``'s for
failed units."""


@dataclass(frozen=True)
class Experiment:
    """Everything the jobs and the command line need to know about one experiment."""

    name: str
    config_type: type
    presets: Mapping[str, Callable[[], Any]]
    """Preset name -> a full config."""
    run: Callable[[Any, Callable | None], Any]
    """Pure: ``run(config, progress)``; ``progress`` is the search callback."""
    summarise: Callable[[Any], dict]
    """``summarise(result)`` is the ``summary.json`` object; it formats, never simulates."""
    out_name: Callable[[Any], str]
    """The default results directory's name (under ``results/``), built from validated
    identifiers only."""
    iterations: Callable[[Any], int]
    """Length of the progress bar (the search's M; 0: no iterations)."""
    shortcuts: Sequence[Shortcut] = field(default_factory=tuple)
    plant_settings: Callable[[Any], Mapping] | None = None
    """``plant_settings(config)``: overrides the config's plant needs under its preset
    (:func:`hybridpg_mj.plants.tasks.card_overrides`); ``None``: no plants."""
    notices: Callable[[Any], Sequence[str]] | None = None
    """``notices(config)``: lines the user should read before the run (e.g. an integrator
    switched); printed by the job, never by ``run``."""
    result_notices: Callable[[Mapping], list[str]] | None = None
    """``result_notices(summary)``: lines the user should read about the results (e.g. a
    task that leaves nothing to gain); printed by the job after the files are written."""
    companion: Companion | None = None
    sweep: Sweepable | None = None
    """How ``hybridpg sweep`` counts and tabulates one unit of this experiment; ``None``:
    not a sweep kind."""
    failed_runs: Callable[[Mapping], int] | None = None
    """``failed_runs(summary)``: runs whose method broke the protocol (the command then
    exits with :data:`FAILED_RUNS`, its results written); ``None``: none can."""
    preflight: Callable[[Any], None] | None = None
    """``preflight(config)``: the checks that need more than the config (its plant's sizes
    and step), made before any work, in a run and in ``--print-config`` alike."""
    smoke: Mapping[str, Any] = field(default_factory=dict)
    """A config layer over the ``default`` preset that runs in seconds: the tests run every
    registered experiment with it (tests/test_registry.py), so a new one needs no test."""


@dataclass(frozen=True)
class Sweepable:
    """What a sweep needs to know of an experiment beyond its ``run`` and ``summarise``."""

    runs: Callable[[Any], int]
    """``runs(config)``: the runs one unit of ``config`` advances (every method's)."""
    per: Callable[[Any], str]
    """``per(config)``: what ``config.runs`` counts, as ``--print-plan`` words it
    (``"per method"``)."""
    budget: Callable[[Any], int]
    """``budget(config)``: search samples of one unit if no run stops early."""
    samples: Callable[[Any], tuple[int, int | None]]
    """``samples(result)``: (search samples spent, evaluation samples; ``None``: not
    counted by this experiment)."""
    rows: Callable[[Mapping], list[dict]]
    """``rows(summary)``: the ``summary.parquet`` rows of one point's ``summary.json``
    object, each ``{"method", "ell", "task", "start", **metrics}`` (a key left out is
    null; the metric names are :data:`hybridpg_mj.files.sweepdir.METRICS`)."""
    work: Callable[[Any], float] | None = None
    """``work(config)``: an estimate of one unit's cost in any unit (physics steps), used
    only to start the longest units first; ``None``: its ``budget``."""


def method_rows(summary: Mapping) -> list[dict]:
    """``Sweepable.rows`` of a search experiment: one row per method (per ℓ where its entry
    is a list of ℓ entries) with the metrics its summary has."""
    return [{"method": method, **e}
            for method, entry in summary["methods"].items()
            for e in (entry if isinstance(entry, list) else [entry])]


def search_sweep(runs: Callable[[Any], int], per: Callable[[Any], str]) -> Sweepable:
    """The :class:`Sweepable` of an experiment whose unit is ``runs(config)`` searches of
    ``M`` iterations (``result.search`` holds their samples)."""

    def budget(config: Any) -> int:
        s = config.search
        return runs(config) * s.M * s.rollouts_per_iteration * s.T

    def samples(result: Any) -> tuple[int, int | None]:
        return (int(result.search.samples[:, -1].sum()),
                int(result.search.eval_samples.sum()))

    return Sweepable(runs=runs, per=per, budget=budget, samples=samples, rows=method_rows)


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
    """The preset (adapted to the plant), then the file, then the shortcut flags (dotted
    key -> value; ``None``: not given), then ``--set``; validated."""
    data: dict = {}
    if config_file is not None:
        data = dict(load_file(config_file))
        model = data.get("model")
        if isinstance(model, str) and not Path(model).is_absolute():
            # a config.json names its model relative to itself
            data["model"] = str((Path(config_file).parent / model).resolve())
        kind = data.pop("experiment", exp.name)
        if isinstance(kind, list):  # a sweep file's [[experiment]] tables
            raise InputError(f"--config {config_file} is a sweep file (its [[experiment]] "
                             f"tables): run it with hybridpg sweep {config_file}")
        if kind != exp.name:
            raise InputError(f"--config {config_file} is a {kind!r} config, not {exp.name!r}")
    short = nest({k: v for k, v in shortcuts.items() if v is not None})
    # each --set its own layer: a name (condition=spread+noisy) is expanded before a later
    # --set changes one of its fields (condition.noise.sensor=0.02)
    config = build_config(exp, preset, [data, short, *(overrides_to_dict([o])
                                                        for o in overrides)])
    check_config(exp, config)
    return config


def check_config(exp: Experiment, config: Any) -> None:
    """Every check a config passes before any work (a run and ``--print-config`` alike):
    its ``validate()``, a preset that exists, and plain names for its default output path."""
    config.validate()
    name = getattr(config, "preset", None)
    if name is not None and name not in exp.presets:
        raise InputError(f"preset {name!r} is not a preset of {exp.name} (presets: "
                         f"{', '.join(exp.presets)})")
    default_out(exp, config)
    if exp.preflight is not None:
        exp.preflight(config)


def default_out(exp: Experiment, config: Any) -> Path:
    """The default results directory of ``config``: ``results/<out_name>``, built from plain
    names only (:func:`identifier`), for every experiment alike."""
    return Path("results") / identifier(exp.out_name(config), "the default output name")


def config_document(exp: Experiment | str, config: Any) -> dict:
    """The ``config.json`` object of ``config`` of experiment ``exp`` (or its name): ``{
    "experiment": name, **config}``, which ``--config`` takes back."""
    return {"experiment": exp if isinstance(exp, str) else exp.name, **to_dict(config)}


@dataclass(frozen=True)
class Stage:
    """What an experiment without search iterations reports to its progress callback:
    stage ``m`` of its ``iterations(config)`` is done (``m = 0``: the work starts)."""

    m: int
    label: str


@dataclass(frozen=True)
class Companion:
    """A second experiment a flag adds to a run (``synthetic --theory``), written into the
    subdirectory ``subdir`` of the run's results."""

    flag: str
    help: str
    experiment: str
    """``"module:SPEC"`` of the companion's :class:`Experiment`."""
    config: str
    """``"module:function"`` of ``config(run_config, shortcuts)``: the companion's config
    from the run's config and the shortcut flags the user gave (dotted key -> value,
    ``None``: not given)."""
    subdir: str
    report: str
    """The companion's report module."""


MAX_THREADS = 256
"""Most rollout threads any setting may ask for."""
RUNS = Shortcut("--runs", "runs", "runs per method", bounds=(1, 100_000))
SEED = Shortcut("--seed", "seed", "root of every generator (numpy SeedSequence)",
                bounds=(0, 2**63 - 1))
ITERATIONS = Shortcut("--iterations", "search.M", "search iterations M",
                      bounds=(1, 1_000_000))
THREADS = Shortcut("--threads", "threads", "rollout threads (default: all cores)",
                   bounds=(1, MAX_THREADS))
SEARCH_SHORTCUTS = (RUNS, SEED, ITERATIONS, THREADS)
"""The flags every search experiment takes."""
