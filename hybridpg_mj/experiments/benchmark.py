"""The open benchmark: tasks × methods × starts × seeds under one condition, one evaluation
for every method.

Every method (:mod:`hybridpg_mj.methods`: the built-in policy search, the baselines, any
plug-in) gets, on each task card, the same start gains, the same sample budget per run, its
library's or preset's default settings (the same rule for every method: nothing tuned per
card), and the same oracle: the sampled cost over the task's search horizon from ``x0``
drawn from the condition's distribution, with the condition's noise
(:mod:`hybridpg_mj.conditions`; common random numbers across methods).  The
starts are the paper's two: ``k_lin`` (the LQR gain of the condition's model, the hybrid)
and ``box`` (a gain from the task's model-free box certified ``converged`` from every state
of the evaluation set, the same draws as ``hybridpg pendulum`` makes for the same seed).

Evaluation, uncounted and the same for all: every gain a method reports is judged by the
verdict (``C(K)``: the mean cost over the evaluation set, noise-free; the worst class over
its states); the policy search reports every iteration and is judged by its own search loop,
exactly as in ``hybridpg pendulum``.  A run *stabilised* when the verdict on its final gain
is ``converged`` or ``slow``; its *progress* at a report is the fraction of the available
improvement ``C(K_lin) − C*`` it has reached; its samples to a target are the samples at its
first report whose progress reaches it (:mod:`~hybridpg_mj.experiments.statistics`).
``C*`` is the best known optimum of the mean cost: BFGS from the true plant's LQR gain, then
from the best final gain of any run if that is lower.

A method that raises, reports a wrong shape or a non-finite gain fails its own run with the
error recorded (``error``); a plug-in's runs run in worker processes with a time and a
memory limit (:mod:`~hybridpg_mj.methods.isolate`); the other runs go on.

(One module: the config, the run over tasks and the leaderboard's metrics share the
indexing of runs by task, method, start and seed; how one method's runs are run and judged
is :mod:`hybridpg_mj.methods.runs`, the statistics are
:mod:`~hybridpg_mj.experiments.statistics`.)
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybridpg_mj.conditions import ConditionConfig, rollout_stream
from hybridpg_mj.config import to_dict
from hybridpg_mj.control import linearize
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments import pendulum
from hybridpg_mj.experiments import statistics as st
from hybridpg_mj.experiments.common import (
    MAX_ENV_STEPS,
    ROW_BYTES,
    check_footprint,
    optimum_key,
    remembered_optimum,
)
from hybridpg_mj.experiments.outcomes import median, rate_intervals
from hybridpg_mj.experiments.protocol import (
    MAX_THREADS,
    Experiment,
    Shortcut,
    Stage,
    Sweepable,
    build_config,
    little_to_gain,
)
from hybridpg_mj.experiments.task import (
    build_plant,
    check_search,
    check_verdict,
    condition_task,
    lqr_gain,
    resolve_task,
    sample_box_gains,
)
from hybridpg_mj.methods import load as load_method
from hybridpg_mj.methods import registry as method_registry
from hybridpg_mj.methods.isolate import Limits, is_plug_in
from hybridpg_mj.methods.protocol import MethodSpec
from hybridpg_mj.methods.runs import ERROR, Runs, batched_runs, protocol_runs
from hybridpg_mj.plants import TASKS
from hybridpg_mj.plants import task as task_card
from hybridpg_mj.plants.tasks import card_overrides, task_dims
from hybridpg_mj.search import Problem
from hybridpg_mj.search.reference import best_known, multistart
from hybridpg_mj.verdict import OUTCOMES, VerdictConfig, plant_local_model

STARTS = ("k_lin", "box")
"""Where runs start: the hybrid's LQR gain, or a certified gain from the model-free box."""
LEADERBOARD_TASKS = ("cartpole", "cartpole-analytic", "double-cartpole",
                     "gym-inverted-double-pendulum")
"""The cards that discriminate: each leaves at least 2 % of ``C(K_lin)`` to gain under its
default distribution (``spread``), and K_lin stabilises from all of it (docs/benchmark.md)."""


@dataclass(frozen=True)
class MethodChoice:
    """One method of the comparison with its settings."""

    name: str
    """A registered method (``hybridpg methods``)."""
    preset: str = "default"
    """One of the method's presets."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Overrides of the preset's settings (the fields ``hybridpg methods`` lists)."""
    label: str | None = None
    """Its name in the leaderboard (null: ``name``, or ``name:preset``)."""

    @property
    def title(self) -> str:
        if self.label:
            return self.label
        return self.name if self.preset == "default" else f"{self.name}:{self.preset}"


DEFAULT_METHODS = (MethodChoice("zo"), MethodChoice("zo-plain"), MethodChoice("zo-natural"),
                   MethodChoice("cma-es"), MethodChoice("nelder-mead"),
                   MethodChoice("nelder-mead-adaptive"), MethodChoice("powell"),
                   MethodChoice("random-search"))
"""The three built-in searches and five baselines of this package's own dependencies
(nevergrad's ``ngopt`` and ``tbpsa`` need the ``ng`` extra, ``sb3-ars`` and ``sb3-ppo``
the ``sb3`` extra: the leaderboard's sweep file names them)."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """Every setting of one leaderboard (saved whole in ``config.json``)."""

    preset: str = "default"
    """Name of the preset the settings came from."""
    tasks: tuple[str, ...] = LEADERBOARD_TASKS
    """Task cards (``hybridpg plants``)."""
    methods: tuple[MethodChoice, ...] = DEFAULT_METHODS
    """The methods compared, each with its settings."""
    starts: tuple[str, ...] = STARTS
    """Start gains: "k_lin" (the hybrid) and/or "box" (model-free)."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Root seeds; each gives ``runs`` runs per task, method and start."""
    runs: int = 1
    """Runs per seed, task, method and start."""
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    """Initial distribution, model and noise (a name: ``paper``, ``spread``,
    ``spread+wrong``, ``spread+noisy``, ...; :mod:`hybridpg_mj.conditions`)."""
    budget: int | None = None
    """Samples (transitions) per run; null: the budget of the default search preset on each
    task (M · rollouts per iteration · T: 576 000 on the cart-pole)."""
    threads: int | None = None
    """Rollout threads (None: the cores the process may run on)."""
    verdict: VerdictConfig = VerdictConfig()
    """How a gain is judged (``horizon_s``: each task card's unless set here)."""
    init_batch: int = 4096
    """Candidate model-free gains drawn per batch."""
    time_limit_s: float = 60.0
    """Seconds a plug-in's run may think in all (the engine's time not counted)."""
    memory_limit_gib: float = 4.0
    """Address space of a plug-in's worker process."""
    max_env_steps: float = MAX_ENV_STEPS
    """Refuse, before any work, a config whose estimated env-steps exceed this (about 9 h at
    600 k steps/s); raise it to run a larger one."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting (also unknown methods)."""
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise InputError(f"tasks must be distinct task cards (and not empty), got "
                             f"{list(self.tasks)}")
        for t in self.tasks:
            if t not in TASKS:
                raise InputError(f"unknown task {t!r}; choose from {', '.join(TASKS)}")
        if not self.methods:
            raise InputError("methods is empty")
        titles = [m.title for m in self.methods]
        if len(set(titles)) != len(titles):
            raise InputError(f"two methods share a label: {titles} (set label)")
        for m in self.methods:
            spec = method_spec(m.name)
            if spec is None:
                continue  # a plug-in that does not load: its runs fail with the reason
            if not spec.available():
                raise InputError(f"method {m.name} needs pip install "
                                 f"'hybridpg_mj[{spec.requires}]'")
            spec.settings(m.preset, m.settings)
        if not self.starts or not set(self.starts) <= set(STARTS) or \
                len(set(self.starts)) != len(self.starts):
            raise InputError(f"starts must be distinct values of {list(STARTS)}, got "
                             f"{list(self.starts)}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise InputError(f"seeds must be distinct integers >= 0, got {list(self.seeds)}")
        if not 1 <= self.runs <= 10_000:
            raise InputError(f"runs must be in [1, 10000], got {self.runs}")
        if self.budget is not None and not 1 <= self.budget <= 10**10:
            raise InputError(f"budget must be in [1, 1e10] samples (or null), got "
                             f"{self.budget}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"threads must be in [1, {MAX_THREADS}], got {self.threads}")
        if not 1 <= self.init_batch <= 1_000_000:
            raise InputError(f"init_batch must be in [1, 1e6], got {self.init_batch}")
        if not 0 < self.time_limit_s <= 86_400:
            raise InputError(f"time_limit_s must be in (0, 86400], got {self.time_limit_s}")
        if not 0.25 <= self.memory_limit_gib <= 1024:
            raise InputError(f"memory_limit_gib must be in [0.25, 1024], got "
                             f"{self.memory_limit_gib}")
        self.verdict.validate()
        self.condition.validate()
        check_footprint("benchmark", *self.footprint(), self.max_env_steps)

    def footprint(self) -> tuple[float, float]:
        """``(env-steps, peak memory in bytes)`` estimated from the settings: the search's
        samples, and judging every reported gain from every state of the evaluation set
        (about as many again per state); the largest batch of one method's runs (they run
        together) and every run's reports."""
        runs = run_count(self)
        per_method = len(self.starts) * len(self.seeds) * self.runs
        budget = self.budget or 1_152_000
        rows = 0
        for task in self.tasks:
            d = task_dims(task)[0] * task_dims(task)[1]
            for m in self.methods:
                spec = method_spec(m.name)
                if spec is None:
                    continue
                rows = max(rows, per_method * spec.rows(spec.settings(m.preset, m.settings), d))
        states = 1 if self.condition.initial.kind == "dirac" else self.condition.initial.states
        reports = min(budget, budget // 600 + 2) * (8 * 36 + 16)
        memory = ROW_BYTES * (rows + self.init_batch + 2 * states * 36) + runs * reports
        return (1.0 + states) * runs * budget, memory


def quick_config() -> BenchmarkConfig:
    """A minute-sized check: the cart-pole, one seed, two runs, a tenth of the budget."""
    return BenchmarkConfig(preset="quick", tasks=("cartpole",), seeds=(0,), runs=2,
                           budget=57_600)


CONFIG_PRESETS: dict[str, Callable[[], BenchmarkConfig]] = {
    "default": BenchmarkConfig, "quick": quick_config}


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TaskResult:
    """One task under the condition: its references and the runs of every method."""

    task: str
    c_lin: float
    c_star: float
    k_lin: np.ndarray
    k_star: np.ndarray
    k_star_start: str
    budget: int
    T: int
    states: np.ndarray
    """``(m, n)`` the evaluation set."""
    model: dict
    """The condition's model (what ``K_lin`` and the model-informed methods got)."""
    settings: dict
    """Method title -> the settings it ran with on this task."""
    runs: list[Runs]


@dataclass(frozen=True)
class BenchmarkResult:
    config: BenchmarkConfig
    tasks: list[TaskResult]
    wall_time: dict


# ----------------------------------------------------------------------------- the run


def task_config(config: BenchmarkConfig, task: str) -> pendulum.PendulumConfig:
    """The pendulum config of ``task`` these runs share (its x0, Q, R, box, verdict horizon
    and budget: the default preset's on the card)."""
    layer: dict = {"plant": task, "runs": config.runs, "seeds": list(config.seeds),
                   "threads": config.threads, "init_batch": config.init_batch}
    verdict = {k: v for k, v in to_dict(config.verdict).items()
               if v != to_dict(VerdictConfig())[k]}
    if verdict:
        layer["verdict"] = verdict
    return build_config(pendulum.SPEC, "default", [layer])


def method_settings(spec: MethodSpec, choice: MethodChoice, T: int, task: str) -> Any:
    """The settings of ``choice`` on ``task``: its preset with the user's overrides.  A
    built-in search also gets the task's horizon ``T`` and, in its own ``default`` preset,
    the card's documented settings for its search preset beneath the user's (as ``hybridpg
    pendulum`` does; only ``gym-inverted-double-pendulum`` has any).  Every other method
    runs the same on every card."""
    overrides = dict(choice.settings)
    if spec.batched is not None:
        if spec.card_preset is not None and choice.preset == "default" and task in TASKS:
            card = card_overrides(TASKS[task], spec.card_preset).get("search", {})
            overrides = {**card, **overrides}
        overrides.setdefault("T", T)
        overrides.pop("horizon_s", None)
    return spec.settings(choice.preset, overrides)


def preflight(config: BenchmarkConfig) -> None:
    """The checks that need each task's plant (its sizes and step): the verdict's horizons,
    the condition's sizes and every built-in search's settings on it."""
    for task in config.tasks:
        n, p, dt = task_dims(task)
        tc = task_config(config, task)
        check_verdict(tc.verdict, dt)
        spread = config.condition.initial.spread
        if spread is not None and len(spread) != n:
            raise InputError(f"condition.initial.spread has {len(spread)} entries; {task} has "
                             f"n = {n} states")
        T = tc.search.for_step(dt).T
        for i, choice in enumerate(config.methods):
            spec = method_spec(choice.name)
            if spec is not None and spec.batched is not None:
                check_search(method_settings(spec, choice, T, task), n, p, dt,
                             f"methods[{i}].settings", f"method {choice.title} on {task}: ")


@dataclass(frozen=True)
class TaskSetup:
    """What every method's runs on one task share: the problem, the starts, the budget."""

    task: str
    plant: Any
    problem: Problem
    """The runs' problem: the condition's evaluation set, model, noise and streams."""
    k_lin: np.ndarray
    k_fd: np.ndarray
    """The exact model's LQR gain (the start of the K* search)."""
    starts: np.ndarray
    """``(runs, p, n)`` every run's start, ordered by start, seed, run."""
    labels: np.ndarray
    """``(runs,)`` each run's start (``"k_lin"`` or ``"box"``), seed and index."""
    seeds: np.ndarray
    index: np.ndarray
    budget: int
    T: int
    """The rollout horizon (steps) of the task's search."""
    c_lin: float
    condition: Any
    """The task's condition (:func:`~hybridpg_mj.experiments.task.condition_task`)."""
    tc: Any
    """The task's pendulum config (:func:`task_config`)."""

    def exact(self, K: np.ndarray) -> np.ndarray:
        """``(k,)`` the noise-free C(K) over the evaluation set of gains ``K: (k, p, n)``."""
        return self.problem.exact_cost(np.zeros(len(K), dtype=int), K)


def prepare_task(config: BenchmarkConfig, task: str) -> TaskSetup:
    """The plant, its condition and problem, K_lin (refused if it does not stabilise every
    state of the evaluation set) and every run's start on ``task``."""
    tc = task_config(config, task)
    plant = build_plant(tc)
    A, B = linearize(plant)
    tk, k_fd = resolve_task(tc, plant, A, B)
    cond = condition_task(config.condition, task_card(task), plant, tk.x0, A, B)
    k_lin = lqr_gain(cond.A, cond.B, tk.Q, tk.R, f"the {cond.model['kind']} model of {task}")
    search = pendulum.search_for(tc.search, plant)
    budget = config.budget or search.M * search.rollouts_per_iteration * search.T
    model = plant_local_model(plant, A, B, safety=tc.verdict.safety)
    labels = np.array([s for s in config.starts for _ in config.seeds
                       for _ in range(config.runs)])
    seeds = np.array([seed for _ in config.starts for seed in config.seeds
                      for _ in range(config.runs)])
    index = np.array([j for _ in config.starts for _ in config.seeds
                      for j in range(config.runs)])
    noise = config.condition.noise.scaled(task_card(task).noise_scale)
    problem = Problem.shared(
        plant, tk.Q, tk.R, cond.states, len(labels), model, threads=tc.threads,
        verdict=tc.verdict, linear_model=(cond.A[None], cond.B[None]),
        initial=cond.initial, sensor=noise.sensor, process=noise.process,
        streams=None if config.condition.is_paper else streams(labels, seeds, index))
    c_lin = float(problem.exact_cost(np.zeros(1, dtype=int), k_lin[None])[0])
    if not np.isfinite(c_lin):
        raise InputError(f"K_lin does not stabilise {task} from every state of the "
                         f"condition's evaluation set")
    starts = start_gains(config, tc, problem, tk, k_lin)
    return TaskSetup(task=task, plant=plant, problem=problem, k_lin=k_lin, k_fd=k_fd, starts=starts,
                     labels=labels, seeds=seeds, index=index, budget=budget, T=search.T,
                     c_lin=c_lin, condition=cond, tc=tc)


def run_method(setup: TaskSetup, spec: MethodSpec | None, choice: MethodChoice,
               config: BenchmarkConfig) -> tuple[Runs, dict]:
    """Every run of one method (``spec``; None: a plug-in that does not load, whose runs
    fail with the reason) on a task: its runs and the settings it ran with."""
    s_ = setup
    if spec is None:
        why = load_error(choice.name)
        return failed_runs(choice.title, s_.starts, [why] * len(s_.starts), s_.labels,
                           s_.seeds, s_.index, s_.problem), {"error": why}
    s = method_settings(spec, choice, s_.T, s_.task)
    rngs = generators(s_.labels, s_.seeds, s_.index)
    # common random numbers: every method's runs read their draws from fresh streams, so
    # run j's k-th rollout sees the same x0 and noise whichever methods ran before
    fresh = streams(s_.labels, s_.seeds, s_.index)
    problem = s_.problem if s_.problem.streams is None else dataclasses.replace(
        s_.problem, streams=fresh)
    if spec.batched is not None:
        res = batched_runs(spec, problem, s_.starts, s_.budget, s, rngs)
    else:
        target = method_registry()[choice.name][0] if is_plug_in(choice.name) else None
        res = protocol_runs(spec, problem, s_.starts, s_.budget, s, rngs, s_.T, s_.task,
                            fresh, target=target,
                            limits=Limits(config.time_limit_s,
                                          int(config.memory_limit_gib * 2**30)),
                            condition=config.condition)
    return dataclasses.replace(res, method=choice.title, start=s_.labels, seed=s_.seeds,
                               run=s_.index), to_dict(s)


def run_benchmark(config: BenchmarkConfig, progress: Callable | None = None
                  ) -> BenchmarkResult:
    """Every task × method × start × seed × run; reports a :class:`Stage` per method."""
    config.validate()
    t0 = time.perf_counter()
    stage = 0
    if progress is not None:
        progress(Stage(0, "start"))
    tasks = []
    for task in config.tasks:
        setup = prepare_task(config, task)
        optimum, _ = remembered_optimum(optimum_key(setup.plant, setup.problem, setup.k_fd,
                                                    setup.tc.k_star_scales, False),
                                        functools.partial(multistart, setup.exact, setup.k_fd,
                                                          setup.tc.k_star_scales))
        results, settings = [], {}
        for choice in config.methods:
            runs, settings[choice.title] = run_method(setup, method_spec(choice.name), choice,
                                                      config)
            results.append(runs)
            stage += 1
            if progress is not None:
                progress(Stage(stage, f"{task} {choice.title}"))
        finals = np.concatenate([r.K_final for r in results])
        costs = np.concatenate([r.final_cost for r in results])
        optimum = best_known(setup.exact, optimum, finals, costs, "the final gain of run")
        tasks.append(TaskResult(task=task, c_lin=setup.c_lin, c_star=optimum.cost,
                                k_lin=setup.k_lin, k_star=optimum.K,
                                k_star_start=optimum.start, budget=setup.budget, T=setup.T,
                                states=setup.condition.states, model=setup.condition.model,
                                settings=settings, runs=results))
    return BenchmarkResult(config=config, tasks=tasks,
                           wall_time={"total_s": time.perf_counter() - t0})


def method_spec(name: str) -> MethodSpec | None:
    """The method ``name``; None for a plug-in that does not load (its runs fail with
    :func:`load_error`); an :class:`InputError` for an unknown or a built-in one that
    does not load."""
    try:
        return load_method(name)
    except InputError:
        if name in method_registry() and is_plug_in(name):
            return None
        raise


def load_error(name: str) -> str:
    """Why the plug-in ``name`` does not load (one line)."""
    try:
        load_method(name)
    except InputError as err:
        return str(err)
    return ""


def failed_runs(title: str, K0: np.ndarray, errors: list[str], labels, seeds, index,
                problem: Problem) -> Runs:
    """Runs that never started: each reports its start and fails with its error."""
    from hybridpg_mj.methods.runs import judge_reports

    reports = [[(0, np.array(K))] for K in K0]
    res = judge_reports(title, problem, reports, np.zeros(len(K0), dtype=np.int64), errors,
                        1)
    return dataclasses.replace(res, method=title, start=labels, seed=seeds, run=index)


_METHOD_OF = {"k_lin": "hybrid", "box": "model_free"}
"""A start's generators are those of the pendulum experiment's method of that start."""


def generators(starts: np.ndarray, seeds: np.ndarray, index: np.ndarray
               ) -> list[np.random.Generator]:
    """Fresh generators of the runs (every method gets the same ones): run ``j`` of a seed
    and start has ``hybridpg pendulum``'s generator of that seed, method and run."""
    return [pendulum.run_generator(int(seed), _METHOD_OF[s], int(j))
            for s, seed, j in zip(starts, seeds, index, strict=True)]


def streams(starts: np.ndarray, seeds: np.ndarray, index: np.ndarray
            ) -> list[np.random.Generator]:
    """The runs' streams of ``x0`` and noise draws, fresh for every method (common random
    numbers: :func:`~hybridpg_mj.conditions.rollout_stream`)."""
    return [rollout_stream(int(seed), str(s), int(j))
            for s, seed, j in zip(starts, seeds, index, strict=True)]


def start_gains(config: BenchmarkConfig, tc, problem: Problem, tk, k_lin: np.ndarray
                ) -> np.ndarray:
    """``(runs, p, n)``: K_lin for the ``k_lin`` runs, each seed's box draws (those of
    ``hybridpg pendulum`` for that seed) for the ``box`` runs."""
    out = []
    for start in config.starts:
        if start == "k_lin":
            out.append(np.repeat(k_lin[None], len(config.seeds) * config.runs, axis=0))
            continue
        for seed in config.seeds:
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
            K, _, _ = sample_box_gains(problem, tk.box, config.runs, rng, tc.init_batch,
                                       tc.max_init_draws, judge_all=False)
            out.append(K)
    return np.concatenate(out)


# ----------------------------------------------------------------------------- metrics


def _hits(t: TaskResult, r: Runs, i: int) -> np.ndarray:
    return st.hits(r.samples[i], r.cost[i], t.c_lin, t.c_star)


def _final_progress(t: TaskResult, r: Runs) -> np.ndarray:
    return st.progress(r.final_cost, t.c_lin, t.c_star)


def records(res: BenchmarkResult) -> list[dict]:
    """One record per run (``runs.parquet``)."""
    out = []
    name = res.config.condition.name
    for t in res.tasks:
        for r in t.runs:
            final = r.final_cost
            prog = _final_progress(t, r)
            for i in range(len(r.start)):
                h = _hits(t, r, i)
                out.append({
                    "task": t.task, "condition": name, "method": r.method,
                    "start": str(r.start[i]), "seed": int(r.seed[i]), "run": int(r.run[i]),
                    "outcome": str(r.outcome[i]), "stabilised": bool(r.stabilised[i]),
                    "final_cost": float(final[i]),
                    "final_gap": float((final[i] - t.c_star) / t.c_star),
                    "final_progress": float(prog[i]), "samples": int(r.used[i]),
                    **{target_key(q): float(v) for q, v in zip(st.TARGETS, h, strict=True)},
                    "error": r.error[i] or None,
                    "K_final": np.ravel(r.K_final[i]).tolist()})
    return out


def target_key(q: float) -> str:
    return f"samples_to_{q * 100:g}pct".replace(".", "_")


def curves(res: BenchmarkResult) -> list[dict]:
    """Every judged report of every run (``curves.parquet``): its samples, ``C(K)`` and
    progress."""
    out = []
    name = res.config.condition.name
    for t in res.tasks:
        for r in t.runs:
            for i in range(len(r.start)):
                prog = st.progress(r.cost[i], t.c_lin, t.c_star)
                for k, (s, c) in enumerate(zip(r.samples[i], r.cost[i], strict=True)):
                    out.append({"task": t.task, "condition": name, "method": r.method,
                                "start": str(r.start[i]), "seed": int(r.seed[i]),
                                "run": int(r.run[i]), "report": k, "samples": int(s),
                                "cost": float(c), "progress": float(prog[k])})
    return out


def leaderboard(res: BenchmarkResult) -> list[dict]:
    """Per task, method and start: rates with Wilson intervals; samples to 98 % as a median
    with its order-statistic interval (its exact coverage beside it) and COCO's expected
    running time; the share of runs that reached each target; the final gap's median."""
    rows = []
    for t in res.tasks:
        for r in t.runs:
            final = r.final_cost
            gap = (final - t.c_star) / t.c_star
            h = np.array([_hits(t, r, i) for i in range(len(r.start))])  # (runs, targets)
            k98 = st.TARGETS.index(0.98)
            for start in res.config.starts:
                sel = r.start == start
                iv = rate_intervals(r.stabilised[sel], r.outcome[sel].astype(str))
                lo, hi, cover = st.median_interval(h[sel, k98])
                glo, ghi, _ = st.median_interval(gap[sel])
                errs = [r.error[i] for i in np.flatnonzero(sel) if r.error[i]]
                rows.append({
                    "task": t.task, "condition": res.config.condition.name,
                    "method": r.method, "start": start, "runs": int(sel.sum()),
                    "stabilised_rate": float(r.stabilised[sel].mean()),
                    "stabilised_lo": iv["stabilised_rate"][0],
                    "stabilised_hi": iv["stabilised_rate"][1],
                    "certified_rate": float((r.outcome[sel] == "converged").mean()),
                    "certified_lo": iv["certified_rate"][0],
                    "certified_hi": iv["certified_rate"][1],
                    **{f"reached_{target_key(q)[11:]}_rate": float(np.isfinite(h[sel, k]).mean())
                       for k, q in enumerate(st.TARGETS)},
                    "samples_to_98pct": median(h[sel, k98]),
                    "samples_to_98pct_lo": lo, "samples_to_98pct_hi": hi,
                    "samples_to_98pct_coverage": cover,
                    "ert_98pct": st.ert(h[sel, k98], r.used[sel]),
                    "final_gap": median(gap[sel]), "final_gap_lo": glo, "final_gap_hi": ghi,
                    "errors": len(errs), "error": errs[0] if errs else None,
                })
    return rows


def sample_grid(res: BenchmarkResult, points: int = 60) -> np.ndarray:
    """A log grid of sample counts from the smallest rollout to the largest budget."""
    low = min(t.T for t in res.tasks)
    top = max(t.budget for t in res.tasks)
    return np.unique(np.geomspace(low, top, points).round().astype(np.int64))


def run_lengths(res: BenchmarkResult) -> list[dict]:
    """Run-length distributions (``rld.parquet``): per task (and ``"all"`` pooled), start,
    method and target (and ``"all"`` pooled over the targets), the fraction of (run,
    target) pairs reached within each sample count of :func:`sample_grid`."""
    grid = sample_grid(res)
    rows = []
    for start in res.config.starts:
        for m in res.config.methods:
            per_task = {}
            for t in res.tasks:
                r = next(x for x in t.runs if x.method == m.title)
                sel = np.flatnonzero(r.start == start)
                per_task[t.task] = np.array([_hits(t, r, i) for i in sel])
            groups = {**per_task, "all": np.concatenate(list(per_task.values()))}
            for task, h in groups.items():
                for k, q in enumerate((*st.TARGETS, "all")):
                    hk = h if q == "all" else h[:, k]
                    frac = st.ecdf(hk, grid)
                    rows += [{"task": task, "condition": res.config.condition.name,
                              "start": start, "method": m.title,
                              "target": "all" if q == "all" else f"{100 * q:g}",
                              "samples": int(g), "fraction": float(f)}
                             for g, f in zip(grid, frac, strict=True)]
    return rows


AGGREGATE_KEY = 9
"""``SeedSequence(seeds[0], spawn_key=(9,))``: the aggregates' bootstrap resamples."""


def aggregates(res: BenchmarkResult, reps: int = 2000) -> list[dict]:
    """Per start and method, across the tasks: the IQM of the runs' scores (final progress
    clipped to [−1, 1]) with a stratified-bootstrap 95 % interval, and the probability that
    it improves on each other method (``P(X > Y)``, its interval likewise)."""
    rng = np.random.default_rng(np.random.SeedSequence(res.config.seeds[0],
                                                       spawn_key=(AGGREGATE_KEY,)))
    out = []
    for start in res.config.starts:
        scores = {}
        for m in res.config.methods:
            scores[m.title] = {}
            for t in res.tasks:
                r = next(x for x in t.runs if x.method == m.title)
                scores[m.title][t.task] = st.score(_final_progress(t, r))[r.start == start]
        for m in scores:
            lo, hi = st.stratified_bootstrap(st.iqm, [scores[m]], rng, reps)
            row = {"condition": res.config.condition.name, "start": start, "method": m,
                   "iqm": st.iqm(scores[m]), "iqm_lo": lo, "iqm_hi": hi,
                   "improves_on": {}}
            for other in scores:
                if other == m:
                    continue
                p = st.probability_of_improvement(scores[m], scores[other])
                plo, phi = st.stratified_bootstrap(st.probability_of_improvement,
                                                   [scores[m], scores[other]], rng,
                                                   max(200, reps // 10))
                row["improves_on"][other] = [p, plo, phi]
            out.append(row)
    return out


def error_list(res: BenchmarkResult) -> list[dict]:
    """Every failed run's reason: task, method, start, seed, run, error."""
    return [{"task": t.task, "method": r.method, "start": str(r.start[i]),
             "seed": int(r.seed[i]), "run": int(r.run[i]), "error": r.error[i]}
            for t in res.tasks for r in t.runs for i in range(len(r.start)) if r.error[i]]


def summary(res: BenchmarkResult) -> dict:
    """The ``summary.json`` object: each task's references and settings, the leaderboard,
    the aggregates across tasks and every failed run's reason."""
    return {
        "condition": to_dict(res.config.condition),
        "tasks": {t.task: {"c_lin": t.c_lin, "c_star": t.c_star,
                           "available_improvement": (t.c_lin - t.c_star) / t.c_lin,
                           "k_lin": t.k_lin, "k_star": t.k_star,
                           "k_star_start": t.k_star_start, "budget": t.budget, "T": t.T,
                           "evaluation_states": t.states, "model": t.model,
                           "noise": to_dict(res.config.condition.noise.scaled(
                               task_card(t.task).noise_scale)),
                           "settings": t.settings}
                  for t in res.tasks},
        "methods": [m.title for m in res.config.methods],
        "starts": list(res.config.starts),
        "seeds": list(res.config.seeds),
        "runs": res.config.runs,
        "outcomes": [*OUTCOMES, ERROR],
        "targets": list(st.TARGETS),
        "leaderboard": leaderboard(res),
        "aggregates": aggregates(res),
        "errors": error_list(res),
    }


# ----------------------------------------------------------------------------- as a sweep


def run_count(config: BenchmarkConfig) -> int:
    """Runs of one leaderboard: tasks × methods × starts × seeds × runs."""
    return len(config.tasks) * len(config.methods) * len(config.starts) \
        * len(config.seeds) * config.runs


def task_budget(config: BenchmarkConfig, task: str) -> int:
    """Samples per run on ``task`` (``budget``, or the default search preset's there)."""
    if config.budget is not None:
        return config.budget
    tc = task_config(config, task)
    search = tc.search.for_step(task_dims(task)[2])
    return search.M * search.rollouts_per_iteration * search.T


def runs_per_task(config: BenchmarkConfig) -> int:
    """Runs of one task: methods × starts × seeds × runs."""
    return len(config.methods) * len(config.starts) * len(config.seeds) * config.runs


def sweep_budget(config: BenchmarkConfig) -> int:
    return sum(runs_per_task(config) * task_budget(config, t) for t in config.tasks)


def sweep_work(config: BenchmarkConfig) -> float:
    """Physics steps of one unit, estimated: every run's budget and the judging of its
    iterates from the evaluation set (about as many again per state), times the card's
    physics steps per control step (the double cart-pole and the Gymnasium cards take 5)."""
    states = 1 if config.condition.initial.kind == "dirac" else config.condition.initial.states
    return float(sum(runs_per_task(config) * task_budget(config, t) * (1 + states)
                     * task_card(t).physics_steps
                     for t in config.tasks))


def sweep_samples(res: BenchmarkResult) -> tuple[int, None]:
    """The samples every run received; the verdict's judging is not counted here."""
    return int(sum(r.used.sum() for t in res.tasks for r in t.runs)), None


def sweep_rows(summary: dict) -> list[dict]:
    """One ``summary.parquet`` row per leaderboard row (task × method × start)."""
    return [{"method": r["method"], "task": r["task"], "start": r["start"],
             "stabilised_rate": r["stabilised_rate"], "certified_rate": r["certified_rate"],
             "samples_to_98pct_median": r["samples_to_98pct"],
             "final_gap_median": r["final_gap"]} for r in summary["leaderboard"]]


SPEC = Experiment(
    name="benchmark",
    smoke={"tasks": ["cartpole-analytic"], "seeds": [0], "runs": 1, "budget": 9600,
           "methods": [{"name": "zo"}, {"name": "random-search"}], "init_batch": 512},
    config_type=BenchmarkConfig, presets=CONFIG_PRESETS, run=run_benchmark,
    summarise=summary,
    out_name=lambda c: f"benchmark-{c.preset}"
                       + ("" if c.condition.name == "paper" else f"-{c.condition.name}"),
    preflight=preflight,
    failed_runs=lambda s: len(s["errors"]),
    result_notices=lambda s: [line for task, t in s["tasks"].items() for line in
                              little_to_gain(task, t["available_improvement"],
                                             s["condition"]["name"])],
    iterations=lambda c: len(c.tasks) * len(c.methods),
    shortcuts=(Shortcut("--runs", "runs", "runs per seed, task, method and start",
                        bounds=(1, 10_000)),
               Shortcut("--seeds", "seeds", "root seeds, e.g. 0-4 or 0,3,7",
                        bounds=(0, 2**63 - 1)),
               Shortcut("--threads", "threads", "rollout threads (default: all cores)",
                        bounds=(1, MAX_THREADS))),
    sweep=Sweepable(runs=run_count, per=lambda c: "per task, method, start and seed",
                    budget=sweep_budget, samples=sweep_samples, rows=sweep_rows,
                    work=sweep_work))
