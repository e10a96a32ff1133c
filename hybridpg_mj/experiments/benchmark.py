"""The open benchmark: tasks × methods × starts × seeds, one evaluation for every method.

Every method (:mod:`hybridpg_mj.methods`: the built-in policy search, the baselines, any
plug-in) gets, on each task card, the same start gains, the same sample budget per run and
the same oracle (the sampled cost over the task's search horizon; every transition counts).
The starts are the paper's two: ``k_lin`` (the LQR gain of the plant's finite-difference
linearisation, the hybrid) and ``box`` (a certified gain drawn from the task's model-free
box, the same draws as ``hybridpg pendulum`` makes for the same seed).

Evaluation, uncounted and the same for all: each gain a method reports is judged by the
verdict (``C(K)`` over ``verdict.horizon_s``), at most one report per ``eval_every``
samples (the last in each window; the policy search reports every iteration, which is one
window of its default preset, and is judged by its own search loop exactly as in
``hybridpg pendulum``).  A run *stabilised* when the verdict on its final gain is
``converged`` or ``slow``; its samples to 98 % are the samples at its first report whose
``C(K_lin) − C(K)`` reaches 98 % of ``C(K_lin) − C*``; its final gap is ``(C(K_final) −
C*) / C*``.  ``C*`` is the best known optimum: BFGS from ``K_lin``, then from the best
final gain of any run if that is lower.

A method that raises, reports a wrong shape or a non-finite gain fails its own run with the
error recorded (``error``); the other runs go on.

(About 430 lines: the config, the run over tasks and the leaderboard's metrics share the
indexing of runs by task, method, start and seed; how one method's runs are run and judged
is :mod:`hybridpg_mj.methods.runs`.)
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybridpg_mj.config import to_dict
from hybridpg_mj.control import linearize
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments import pendulum
from hybridpg_mj.experiments.common import (
    ROW_BYTES,
    check_footprint,
    optimum_key,
    remembered_optimum,
)
from hybridpg_mj.experiments.outcomes import (
    bootstrap_median,
    median,
    on_grid,
    rate_intervals,
    samples_to_fraction,
)
from hybridpg_mj.experiments.protocol import (
    MAX_THREADS,
    Experiment,
    Shortcut,
    Stage,
    Sweepable,
    build_config,
)
from hybridpg_mj.experiments.task import (
    build_plant,
    check_search,
    check_verdict,
    lqr_gain,
    resolve_task,
    sample_box_gains,
)
from hybridpg_mj.methods import load as load_method
from hybridpg_mj.methods.protocol import MethodSpec
from hybridpg_mj.methods.runs import ERROR, Runs, batched_runs, protocol_runs
from hybridpg_mj.plants import TASKS
from hybridpg_mj.plants.tasks import card_overrides, task_dims
from hybridpg_mj.search import Problem
from hybridpg_mj.search.reference import best_known, multistart
from hybridpg_mj.verdict import OUTCOMES, VerdictConfig, plant_local_model

STARTS = ("k_lin", "box")
"""Where runs start: the hybrid's LQR gain, or a certified gain from the model-free box."""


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
                   MethodChoice("cma-es"), MethodChoice("nelder-mead"), MethodChoice("powell"),
                   MethodChoice("random-search"))
"""The three built-in searches and four external baselines (``sb3-ars``, which pulls torch
and steps one environment at a time, is opt-in)."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """Every setting of one leaderboard (saved whole in ``config.json``)."""

    preset: str = "default"
    """Name of the preset the settings came from."""
    tasks: tuple[str, ...] = ("cartpole", "double-cartpole", "gym-inverted-pendulum",
                              "dmc-cartpole")
    """Task cards (``hybridpg plants``)."""
    methods: tuple[MethodChoice, ...] = DEFAULT_METHODS
    """The methods compared, each with its settings."""
    starts: tuple[str, ...] = STARTS
    """Start gains: "k_lin" (the hybrid) and/or "box" (model-free)."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Root seeds; each gives ``runs`` runs per task, method and start."""
    runs: int = 4
    """Runs per seed, task, method and start."""
    budget: int | None = None
    """Samples (transitions) per run; null: the budget of the default search preset on each
    task (M · rollouts per iteration · T: 576 000 on the cart-pole)."""
    eval_every: int | None = None
    """Judge at most one report per this many samples; null: one iteration of the default
    preset on each task (4 800 on the cart-pole)."""
    profile_tolerance: float = 0.01
    """The performance profile counts runs within this fraction of C*."""
    threads: int | None = None
    """Rollout threads (None: the cores the process may run on)."""
    verdict: VerdictConfig = VerdictConfig()
    """How a gain is judged (``horizon_s``: each task card's unless set here)."""
    init_batch: int = 4096
    """Candidate model-free gains drawn per batch."""
    max_env_steps: float = 2e10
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
            spec = load_method(m.name)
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
        for name in ("budget", "eval_every"):
            v = getattr(self, name)
            if v is not None and not 1 <= v <= 10**10:
                raise InputError(f"{name} must be in [1, 1e10] samples (or null), got {v}")
        if not 0 < self.profile_tolerance < 1:
            raise InputError(f"profile_tolerance must be in (0, 1), got {self.profile_tolerance}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"threads must be in [1, {MAX_THREADS}], got {self.threads}")
        if not 1 <= self.init_batch <= 1_000_000:
            raise InputError(f"init_batch must be in [1, 1e6], got {self.init_batch}")
        self.verdict.validate()
        check_footprint("benchmark", *self.footprint(), self.max_env_steps)

    def footprint(self) -> tuple[float, float]:
        """``(env-steps, peak memory in bytes)`` estimated from the settings: the search's
        samples and about as many again for judging the reports; the largest batch of one
        method's runs (they run together) and every run's reports."""
        runs = run_count(self)
        per_method = len(self.starts) * len(self.seeds) * self.runs
        budget = self.budget or 1_152_000
        rows = 0
        for task in self.tasks:
            d = task_dims(task)[0] * task_dims(task)[1]
            for m in self.methods:
                spec = load_method(m.name)
                rows = max(rows, per_method * spec.rows(spec.settings(m.preset, m.settings), d))
        reports = min(budget, budget // (self.eval_every or 4800) + 2) * (8 * 36 + 16)
        memory = ROW_BYTES * (rows + self.init_batch) + runs * reports
        return 2.0 * runs * budget, memory


def quick_config() -> BenchmarkConfig:
    """A minute-sized check: the cart-pole, one seed, two runs, a tenth of the budget."""
    return BenchmarkConfig(preset="quick", tasks=("cartpole",), seeds=(0,), runs=2,
                           budget=57_600)


CONFIG_PRESETS: dict[str, Callable[[], BenchmarkConfig]] = {
    "default": BenchmarkConfig, "quick": quick_config}


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class TaskResult:
    """One task: its references and the runs of every method."""

    task: str
    c_lin: float
    c_star: float
    k_lin: np.ndarray
    k_star: np.ndarray
    k_star_start: str
    budget: int
    eval_every: int
    T: int
    runs: list[Runs]


@dataclass(frozen=True)
class BenchmarkResult:
    config: BenchmarkConfig
    tasks: list[TaskResult]
    wall_time: dict


# ----------------------------------------------------------------------------- the run


def task_config(config: BenchmarkConfig, task: str) -> pendulum.PendulumConfig:
    """The pendulum config of ``task`` these runs share (its card's settings applied)."""
    layer: dict = {"plant": task, "runs": config.runs, "seeds": list(config.seeds),
                   "threads": config.threads, "init_batch": config.init_batch}
    verdict = {k: v for k, v in to_dict(config.verdict).items()
               if v != to_dict(VerdictConfig())[k]}
    if verdict:
        layer["verdict"] = verdict
    return build_config(pendulum.SPEC, "default", [layer])


def method_settings(spec: MethodSpec, choice: MethodChoice, task: str, T: int) -> Any:
    """The settings of ``choice`` on ``task``: a built-in's card settings under the user's,
    and the task's search horizon ``T``."""
    overrides = dict(choice.settings)
    if spec.card_preset is not None:
        card = card_overrides(TASKS[task], spec.card_preset).get("search", {})
        overrides = {**card, **overrides}
        overrides.pop("horizon_s", None)
        overrides["T"] = T
    return spec.settings(choice.preset, overrides)


def preflight(config: BenchmarkConfig) -> None:
    """The checks that need each task's plant (its sizes and step): the verdict's horizons
    and every built-in search's settings on it (a full frame has at most ``d`` directions)."""
    for task in config.tasks:
        n, p, dt = task_dims(task)
        tc = task_config(config, task)
        check_verdict(tc.verdict, dt)
        T = tc.search.for_step(dt).T
        for i, choice in enumerate(config.methods):
            spec = load_method(choice.name)
            if spec.card_preset is not None:
                check_search(method_settings(spec, choice, task, T), n, p, dt,
                             f"methods[{i}].settings", f"method {choice.title} on {task}: ")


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
        tc = task_config(config, task)
        plant = build_plant(tc)
        A, B = linearize(plant)
        tk, _ = resolve_task(tc, plant, A, B)
        k_lin = lqr_gain(A, B, tk.Q, tk.R, f"plant {task}")
        search = pendulum.search_for(tc.search, plant)
        per_iteration = search.rollouts_per_iteration * search.T
        budget = config.budget or search.M * per_iteration
        every = config.eval_every or per_iteration
        model = plant_local_model(plant, A, B, safety=tc.verdict.safety)
        runs = len(config.starts) * len(config.seeds) * config.runs
        problem = Problem.shared(plant, tk.Q, tk.R, tk.x0, runs, model, threads=tc.threads,
                                 verdict=tc.verdict, linear_model=(A[None], B[None]))

        def exact(K: np.ndarray, problem=problem) -> np.ndarray:
            return problem.exact_cost(np.zeros(len(K), dtype=int), K)

        c_lin = float(exact(k_lin[None])[0])
        if not np.isfinite(c_lin):
            raise InputError(f"K_lin does not stabilise {task} from its x0")
        optimum, _ = remembered_optimum(optimum_key(plant, problem, k_lin, tc.k_star_scales,
                                                    False),
                                        functools.partial(multistart, exact, k_lin,
                                                          tc.k_star_scales))
        starts = start_gains(config, tc, problem, tk, k_lin)
        labels = np.array([s for s in config.starts for _ in config.seeds
                           for _ in range(config.runs)])
        seeds = np.array([seed for _ in config.starts for seed in config.seeds
                          for _ in range(config.runs)])
        index = np.array([j for _ in config.starts for _ in config.seeds
                          for j in range(config.runs)])
        results = []
        for choice in config.methods:
            spec = load_method(choice.name)
            settings = method_settings(spec, choice, task, search.T)
            if spec.batched is not None:
                res = batched_runs(spec, problem, starts, budget, settings,
                                   generators(labels, seeds, index))
            else:
                res = protocol_runs(spec, problem, starts, budget, every, settings,
                                    generators(labels, seeds, index), search.T, task)
            results.append(dataclasses.replace(res, method=choice.title, start=labels,
                                               seed=seeds, run=index))
            stage += 1
            if progress is not None:
                progress(Stage(stage, f"{task} {choice.title}"))
        finals = np.concatenate([r.K_final for r in results])
        costs = np.concatenate([r.final_cost for r in results])
        optimum = best_known(exact, optimum, finals, costs, "the final gain of run")
        tasks.append(TaskResult(task=task, c_lin=c_lin, c_star=optimum.cost, k_lin=k_lin,
                                k_star=optimum.K, k_star_start=optimum.start, budget=budget,
                                eval_every=every, T=search.T, runs=results))
    return BenchmarkResult(config=config, tasks=tasks,
                           wall_time={"total_s": time.perf_counter() - t0})


_METHOD_OF = {"k_lin": "hybrid", "box": "model_free"}
"""A start's generators are those of the pendulum experiment's method of that start."""


def generators(starts: np.ndarray, seeds: np.ndarray, index: np.ndarray
               ) -> list[np.random.Generator]:
    """Fresh generators of the runs (every method gets the same ones): run ``j`` of a seed
    and start has ``hybridpg pendulum``'s generator of that seed, method and run."""
    return [pendulum.run_generator(int(seed), _METHOD_OF[s], int(j))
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
                                       tc.max_init_draws)
            out.append(K)
    return np.concatenate(out)


# ----------------------------------------------------------------------------- metrics


def records(res: BenchmarkResult) -> list[dict]:
    """One record per run (``runs.parquet``)."""
    out = []
    for t in res.tasks:
        for r in t.runs:
            final = r.final_cost
            for i in range(len(r.start)):
                out.append({
                    "task": t.task, "method": r.method, "start": str(r.start[i]),
                    "seed": int(r.seed[i]), "run": int(r.run[i]),
                    "outcome": str(r.outcome[i]), "stabilised": bool(r.stabilised[i]),
                    "final_cost": float(final[i]),
                    "final_gap": float((final[i] - t.c_star) / t.c_star),
                    "samples": int(r.used[i]),
                    "samples_to_98pct": samples_to_fraction(r.samples[i], r.cost[i],
                                                            t.c_lin, t.c_star),
                    "error": r.error[i] or None,
                    "K_final": np.ravel(r.K_final[i]).tolist()})
    return out


def profile(res: BenchmarkResult, points: int = 60) -> list[dict]:
    """The performance profile: per start, method and sample count (a log grid), the
    fraction of runs over every task whose ``C(K) ≤ (1 + tol) C*``."""
    tol = res.config.profile_tolerance
    top = max(t.budget for t in res.tasks)
    low = min(t.eval_every for t in res.tasks)
    grid = np.unique(np.geomspace(low, top, points).round().astype(np.int64))
    rows = []
    methods = [m.title for m in res.config.methods]
    for start in res.config.starts:
        for method in methods:
            hits, total = np.zeros(len(grid)), 0
            for t in res.tasks:
                r = next(x for x in t.runs if x.method == method)
                for i in np.flatnonzero(r.start == start):
                    c = on_grid(r.samples[i], r.cost[i], grid)
                    hits += c <= (1 + tol) * t.c_star
                    total += 1
            rows += [{"start": start, "method": method, "samples": int(g),
                      "fraction": float(h / total)} for g, h in zip(grid, hits, strict=True)]
    return rows


def leaderboard(res: BenchmarkResult) -> list[dict]:
    """Per task, method and start: rates with Wilson intervals, medians with bootstrap ones.

    A median of runs of which half or more never reached 98 % (or failed) is infinite:
    ``null`` in JSON, beside ``reached_98pct_rate`` (or ``stabilised_rate``) below 1/2."""
    rows = []
    for t in res.tasks:
        boot = np.random.default_rng(np.random.SeedSequence(res.config.seeds[0],
                                                            spawn_key=(4,)))
        for r in t.runs:
            final = r.final_cost
            gap = (final - t.c_star) / t.c_star
            s98 = np.array([samples_to_fraction(r.samples[i], r.cost[i], t.c_lin, t.c_star)
                            for i in range(len(r.start))])
            for start in res.config.starts:
                sel = r.start == start
                iv = rate_intervals(r.stabilised[sel], r.outcome[sel].astype(str))
                rows.append({
                    "task": t.task, "method": r.method, "start": start,
                    "runs": int(sel.sum()),
                    "stabilised_rate": float(r.stabilised[sel].mean()),
                    "stabilised_lo": iv["stabilised_rate"][0],
                    "stabilised_hi": iv["stabilised_rate"][1],
                    "certified_rate": float((r.outcome[sel] == "converged").mean()),
                    "certified_lo": iv["certified_rate"][0],
                    "certified_hi": iv["certified_rate"][1],
                    "reached_98pct_rate": float(np.isfinite(s98[sel]).mean()),
                    "samples_to_98pct": median(s98[sel]),
                    **_interval("samples_to_98pct", bootstrap_median(s98[sel], boot)),
                    "final_gap": median(gap[sel]),
                    **_interval("final_gap", bootstrap_median(gap[sel], boot)),
                    "errors": int(sum(1 for i in np.flatnonzero(sel) if r.error[i])),
                })
    return rows


def _interval(name: str, iv: list[float]) -> dict:
    return {f"{name}_lo": iv[0], f"{name}_hi": iv[1]}


def summary(res: BenchmarkResult) -> dict:
    """The ``summary.json`` object: each task's references and the leaderboard."""
    return {
        "tasks": {t.task: {"c_lin": t.c_lin, "c_star": t.c_star, "k_lin": t.k_lin,
                           "k_star": t.k_star, "k_star_start": t.k_star_start,
                           "budget": t.budget, "eval_every": t.eval_every, "T": t.T}
                  for t in res.tasks},
        "methods": [m.title for m in res.config.methods],
        "starts": list(res.config.starts),
        "seeds": list(res.config.seeds),
        "runs": res.config.runs,
        "outcomes": [*OUTCOMES, ERROR],
        "profile_tolerance": res.config.profile_tolerance,
        "leaderboard": leaderboard(res),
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
    search = pendulum.search_for(tc.search, build_plant(tc))
    return search.M * search.rollouts_per_iteration * search.T


def sweep_budget(config: BenchmarkConfig) -> int:
    per_task = len(config.methods) * len(config.starts) * len(config.seeds) * config.runs
    return sum(per_task * task_budget(config, t) for t in config.tasks)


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
    name="benchmark", help="the leaderboard: tasks x methods x starts x seeds",
    config_type=BenchmarkConfig, presets=CONFIG_PRESETS, run=run_benchmark,
    summarise=summary, out_name=lambda c: f"benchmark-{c.preset}", preflight=preflight,
    iterations=lambda c: len(c.tasks) * len(c.methods),
    shortcuts=(Shortcut("--runs", "runs", "runs per seed, task, method and start",
                        bounds=(1, 10_000)),
               Shortcut("--seeds", "seeds", "root seeds, e.g. 0-4 or 0,3,7",
                        bounds=(0, 2**63 - 1)),
               Shortcut("--threads", "threads", "rollout threads (default: all cores)",
                        bounds=(1, MAX_THREADS))),
    sweep=Sweepable(runs=run_count, per=lambda c: "per task, method, start and seed",
                    budget=sweep_budget, samples=sweep_samples, rows=sweep_rows))
