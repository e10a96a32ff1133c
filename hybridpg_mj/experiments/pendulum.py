"""The cart-pole experiment of the paper's Section 4.2 (Figure 4): hybrid vs model-free,
on any plant with a task card (``--plant``) or any MJCF file (``--model``).

(One module: the config, the run and the metrics of one figure share the indexing of
runs by method and root seed; what other experiments share is in ``task.py``.)

Both methods run Algorithm 1 with the same search settings on the same plant:

* hybrid: ``K_0 = K_lin``, the LQR gain of a linear model: the true plant's
  finite-difference linearisation (``fd``), a least-squares fit to excitation samples
  (``lstsq``, whose samples the hybrid pays for) or the linearisation of a *wrong* model
  (``nominal``, parameters off by ``model_error``);
* model-free: ``K_0`` drawn from the task's box and redrawn until the verdict on it is
  ``converged`` (certified) on the nonlinear plant from ``x0``.  For the cart-pole, with
  ``u = -K x`` and ``x = [y, φ, ẏ, φ̇]`` the only reading of the paper's box consistent
  with the sign pattern of ``K_lin`` is: the gains on ``y`` and ``ẏ`` from ``[−15, 0]``,
  those on ``φ`` and ``φ̇`` from ``[0, 15]``; other plants use the same *sign rule* with
  their card's scale (:mod:`hybridpg_mj.plants.tasks`).

The state is the deviation from the plant's equilibrium and the verdict always uses the
true plant's linearisation there.

``run_pendulum`` is pure (it reports progress through a callback); its report
(:mod:`hybridpg_mj.report.pendulum`) writes the results directory; what it shares with the
other plant experiments (presets, task, plant, model-free box) is
:mod:`hybridpg_mj.experiments.task`.  ``K*`` is the best known optimum of the exact cost: BFGS
from ``K_lin`` (and, where it stops short, from ``s · K_lin`` for ``config.k_star_scales``),
then from the best final gain of the runs
if that is lower (:mod:`hybridpg_mj.search.reference`).
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridpg_mj.conditions import rollout_stream
from hybridpg_mj.control import linearize
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import (
    METHODS,
    ROW_BYTES,
    check_footprint,
    estimated_steps,
    history_bytes,
    improvement,
    optimum_key,
    quantile,
    remembered_optimum,
    search_rows,
    timing_record,
    versions,
)
from hybridpg_mj.experiments.outcomes import (
    WINDOWS_S,
    along_run_sensitivity,
    bootstrap_median,
    fixed_window_sensitivity,
    hybrid_better_fraction,
    outcome_counts,
    rate_intervals,
)
from hybridpg_mj.experiments.protocol import (
    SEARCH_SHORTCUTS,
    Experiment,
    Shortcut,
    identifier,
    little_to_gain,
    search_sweep,
)
from hybridpg_mj.experiments.task import (  # noqa: F401  (PendulumConfig's sub-configs)
    LINEAR_MODEL,
    LINEAR_MODELS,
    PLANT_SHORTCUTS,
    PRESETS,
    PlantRunConfig,
    SysIdConfig,
    Task,
    TaskConfig,
    build_plant,
    condition_task,
    default_search,
    linear_model,
    lqr_gain,
    pin_model,
    plant_card,
    plant_name,
    plant_notices,
    plant_preflight,
    plant_settings,
    resolve_task,
    sample_box_gains,
    search_for,
)
from hybridpg_mj.plants import ModelError, Plant
from hybridpg_mj.search import Iteration, Problem, SearchResult, policy_search
from hybridpg_mj.search.reference import Optimum, best_known, multistart
from hybridpg_mj.verdict import (
    FixedWindows,
    LocalModel,
    fixed_windows,
    plant_local_model,
)


@dataclass(frozen=True)
class PendulumConfig(PlantRunConfig):
    """Every setting of one pendulum experiment (saved whole in ``config.json``); the
    settings every plant experiment shares are :class:`PlantRunConfig`'s."""

    seeds: tuple[int, ...] | None = None
    """Several roots run into one result, ``runs`` runs per method each (the pooled rates
    and per-seed ones in the summary); null: ``seed`` alone."""
    linear_model: str = "fd"
    """Where (A, B) for K_lin come from: "fd" (finite differences of the true plant:
    mjd_transitionFD for MuJoCo), "lstsq" (least squares on ``sysid.samples`` one-step
    transitions near the equilibrium, the paper's "estimated from data"; the samples are
    counted in each hybrid run's budget) or "nominal" (finite differences of a model whose
    parameters are off by ``model_error``)."""
    model_error: ModelError = ModelError()
    """Factors on the nominal model's parameters (``linear_model = "nominal"`` only)."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        self.validate_plant_run()
        if self.seeds is not None:
            if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
                raise InputError(f"seeds must be distinct integers >= 0 (and not empty), got "
                                 f"{list(self.seeds)}")
        if self.linear_model not in LINEAR_MODELS:
            raise InputError(f"linear_model must be one of {', '.join(LINEAR_MODELS)}, got "
                             f"{self.linear_model!r}")
        self.model_error.validate()
        if self.task.condition.model.kind != "exact" and self.linear_model != "fd":
            raise InputError(f"task.condition.model ({self.task.condition.model.kind}) and "
                             f"linear_model ({self.linear_model}) both choose K_lin's model: "
                             f"set one")
        if not self.model_error.exact and self.linear_model != "nominal":
            raise InputError("model_error applies to linear_model = 'nominal' only (the "
                             "simulated plant is never changed)")
        check_footprint("pendulum", *self.footprint(), self.max_env_steps)

    def footprint(self) -> tuple[float, float]:
        """``(env-steps, peak memory in bytes)`` estimated from the settings alone."""
        runs = 2 * self.runs * len(self.root_seeds)
        n = len(self.task.x0) if self.task.x0 is not None else 6
        d = n * len(self.task.r or (1,))
        memory = (history_bytes(runs, self.search.M, d)
                  + ROW_BYTES * (search_rows(runs, self.search, self.verdict)
                                 + self.init_batch + 2 * d))
        return estimated_steps(runs, self.search, self.verdict), memory

    @property
    def root_seeds(self) -> tuple[int, ...]:
        """The root seeds this config runs: ``seeds``, or ``(seed,)``."""
        return tuple(self.seeds) if self.seeds is not None else (self.seed,)


def preset_config(name: str) -> PendulumConfig:
    """The full config of preset ``name`` (its search settings, every other default)."""
    return PendulumConfig(preset=name, search=PRESETS[name]())


CONFIG_PRESETS: dict[str, Callable[[], PendulumConfig]] = {
    name: functools.partial(preset_config, name) for name in PRESETS}


@dataclass(frozen=True)
class PendulumResult:
    """Everything the experiment measured; runs are ordered hybrid first, then model-free."""

    config: PendulumConfig
    plant: dict
    task: Task
    """x0, Q, R and the model-free box the runs used (the card with the overrides)."""
    A: np.ndarray
    B: np.ndarray
    k_lin: np.ndarray
    c_lin: float
    model: LocalModel
    """The true plant's linearisation and remainder bound (the verdict's)."""
    optimum: Optimum
    init_accepted: int
    init_draws: int
    methods: list[str]
    search: SearchResult
    windows: FixedWindows
    """The fixed-window rule on every run's final gain (the sensitivity table)."""
    run_seed: np.ndarray
    """``(runs,)`` the root seed of each run."""
    wall_time: dict
    k_fd: np.ndarray | None = None
    """The LQR gain of the true plant's linearisation (= ``k_lin`` for ``fd``)."""
    id_samples: int = 0
    """Identification samples counted in each hybrid run (``lstsq``)."""


def spawn_key(method: str, run: int) -> tuple[int, int, int]:
    """Run ``run`` of ``method``'s generator key ``(1, method index, run)``: a run's
    randomness does not depend on how many runs the experiment has."""
    return (1, METHODS.index(method), run)


def run_generator(seed: int, method: str, run: int) -> np.random.Generator:
    """The generator of run ``run`` of ``method``: ``SeedSequence(seed, spawn_key)``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=spawn_key(method, run)))


START_OF = {"hybrid": "k_lin", "model_free": "box"}
"""Each method's start, as the benchmark names it (its rollout streams are the same)."""


def run_streams(seeds, runs: int) -> list[np.random.Generator]:
    """The runs' streams of ``x0`` and noise draws, ordered as the runs (method, seed, run):
    the benchmark's for the same start, seed and run (common random numbers)."""
    return [rollout_stream(seed, START_OF[method], j)
            for method in METHODS for seed in seeds for j in range(runs)]


def run_pendulum(
    config: PendulumConfig, progress: Callable[[Iteration], None] | None = None
) -> PendulumResult:
    """Run both methods (``2 · runs`` runs advanced together) and measure everything."""
    config.validate()
    config = pin_model(config)
    t_start = time.perf_counter()
    plant: Plant = build_plant(config)
    name = config.model or config.plant
    A_true, B_true = linearize(plant)  # the verdict always uses the true plant's
    tk, k_fd = resolve_task(config, plant, A_true, B_true)
    Q, R = tk.Q, tk.R
    s = search_for(config.search, plant)
    condition = config.task.condition
    cond = condition_task(condition, plant_card(config), plant, tk.x0, A_true, B_true,
                          config.integrator)
    if condition.model.kind == "exact":
        A, B, id_samples = linear_model(config, plant, A_true, B_true)
        what = f"the {config.linear_model} linear model of {name}"
    else:  # validate() refused a linear_model beside it
        A, B, id_samples = cond.A, cond.B, cond.samples
        what = f"the {condition.model.kind} model of {name}"
    k_lin = lqr_gain(A, B, Q, R, what)
    runs, seeds = config.runs, config.root_seeds
    block = runs * len(seeds)  # runs per method, seed-major within a method
    model = plant_local_model(plant, A_true, B_true, safety=config.verdict.safety)
    noise = condition.noise.scaled(plant_card(config).noise_scale)
    problem = Problem.shared(
        plant, Q, R, cond.states, 2 * block, model, threads=config.threads,
        verdict=config.verdict, linear_model=(A[None], B[None]), initial=cond.initial,
        sensor=noise.sensor, process=noise.process,
        streams=None if condition.is_paper else run_streams(seeds, runs))

    def exact(K: np.ndarray) -> np.ndarray:
        return problem.exact_cost(np.zeros(len(K), dtype=int), K)

    c_lin = float(exact(k_lin[None])[0])
    if not np.isfinite(c_lin):
        where = (f"x0 = {tk.x0.tolist()}" if len(cond.states) == 1 else
                 f"every state of the evaluation set of condition {condition.name}")
        raise InputError(f"K_lin does not stabilise {name} from {where} (set task.x0 closer "
                         f"to the equilibrium, or a smaller spread)")
    start = k_lin if config.linear_model == "fd" else k_fd
    optimum, _ = remembered_optimum(
        optimum_key(plant, problem, start, config.k_star_scales, config.k_star_always),
        lambda: multistart(exact, start, config.k_star_scales, always=config.k_star_always))
    t_ref = time.perf_counter()

    K_mf, draws, accepted = [], 0, 0
    for seed in seeds:  # each root's model-free starts: one sequential draw of its own
        init_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
        K, d, a = sample_box_gains(problem, tk.box, runs, init_rng, config.init_batch,
                                   config.max_init_draws)
        K_mf.append(K)
        draws, accepted = draws + d, accepted + a
    t_init = time.perf_counter()

    K0 = np.concatenate([np.repeat(k_lin[None], block, axis=0), *K_mf])
    run_seed = np.array([seed for _ in METHODS for seed in seeds for _ in range(runs)])
    rngs = [run_generator(seed, method, j)
            for method in METHODS for seed in seeds for j in range(runs)]
    result = policy_search(problem, K0, s, rngs, progress)
    # K* is the best known optimum: BFGS again from a final gain that beats it
    optimum = best_known(exact, optimum, result.K[:, -1], result.cost[:, -1], "the final gain "
                         "of run")
    if id_samples:
        offset = np.where(np.arange(2 * block) < block, id_samples, 0)
        result = dataclasses.replace(result, samples=result.samples + offset[:, None])
    t_end = time.perf_counter()
    windows = final_windows(plant, config, tk, result.K[:, -1])
    return PendulumResult(
        config=config, plant=plant.describe(), task=tk, A=A, B=B, k_lin=k_lin, c_lin=c_lin,
        model=model, optimum=optimum, init_accepted=accepted, init_draws=draws,
        methods=[METHODS[0]] * block + [METHODS[1]] * block, search=result, windows=windows,
        run_seed=run_seed,
        wall_time={"reference_s": t_ref - t_start, "init_s": t_init - t_ref,
                   "search_s": t_end - t_init, "total_s": t_end - t_start},
        k_fd=k_fd, id_samples=id_samples,
    )


# ----------------------------------------------------------------------------- metrics


def samples_to_fraction(res: PendulumResult, fraction: float = 0.98) -> np.ndarray:
    """``(runs,)`` samples until ``C(K_m)`` first reaches ``fraction`` of ``C_lin − C*``.

    ``inf`` for a run that never does."""
    gap = res.c_lin - res.optimum.cost
    reached = (res.c_lin - res.search.cost) >= fraction * gap
    out = np.full(len(reached), np.inf)
    for i in np.flatnonzero(reached.any(axis=1)):
        out[i] = res.search.samples[i, np.argmax(reached[i])]
    return out


def run_records(res: PendulumResult) -> list[dict]:
    """One JSON-ready record per run (``runs.jsonl``)."""
    sr, cfg = res.search, res.config
    imp = improvement(res.c_lin, sr.cost[:, -1])
    s98 = samples_to_fraction(res)
    records = []
    for i, method in enumerate(res.methods):
        K_final = sr.K[i, -1]
        records.append({
            "method": method,
            "run": i,
            "seed": int(res.run_seed[i]),
            "spawn_key": list(spawn_key(method, i % cfg.runs)),
            "K_initial": sr.K[i, 0],
            "K_final": K_final,
            "final_cost": sr.cost[i, -1],
            "improvement": imp[i],
            "stabilised": bool(sr.stabilised[i]),
            "outcome": str(sr.outcome[i, -1]),
            "failed_at": int(sr.failed_at[i]),
            "failure": sr.failure[i],
            "samples": int(sr.samples[i, -1]),
            "eval_samples": int(sr.eval_samples[i]),
            "samples_to_98pct": s98[i],
            "spectral_radius_lin": float(sr.rho[i, -1]),
            "cost_curve": sr.cost[i],
            "outcome_curve": [str(o) for o in sr.outcome[i]],
            "rho_curve": sr.rho[i],
            "K_curve": sr.K[i].reshape(sr.K.shape[1], -1),
            "grad_norm_curve": sr.grad_norm[i],
        })
    return records


def summary(res: PendulumResult) -> dict:
    """The ``summary.json`` object (keys are a contract; see the README)."""
    sr, cfg = res.search, res.config
    imp = improvement(res.c_lin, sr.cost[:, -1])
    s98 = samples_to_fraction(res)
    methods = {}
    labels = np.array(res.methods)
    fw = res.windows
    seeds = cfg.root_seeds
    # the bootstrap's resamples: a constant of the result (its first root, spawn_key (4,))
    boot = np.random.default_rng(np.random.SeedSequence(seeds[0], spawn_key=(4,)))
    for method in METHODS:
        sel = labels == method
        methods[method] = {
            "stabilised_rate": float(sr.stabilised[sel].mean()),
            "certified_rate": float((sr.outcome[sel, -1] == "converged").mean()),
            "outcomes": outcome_counts(sr.outcome[sel, -1]),
            "fixed_window": fixed_window_sensitivity(fw, res.c_lin, sel),
            "fixed_window_along_run": along_run_sensitivity(
                sr.ratio, sr.failed_at, sr.cost[:, -1], res.c_lin, sel,
                cfg.verdict.horizon_s),
            "improvement_median": quantile(imp[sel], 0.5),
            "improvement_p10": quantile(imp[sel], 0.1),
            "improvement_p90": quantile(imp[sel], 0.9),
            "samples_median": quantile(sr.samples[sel, -1], 0.5),
            "samples_to_98pct_median": quantile(s98[sel], 0.5),
            "runs": int(sel.sum()),
            "intervals": {
                **rate_intervals(sr.stabilised[sel], sr.outcome[sel, -1]),
                "improvement_median": bootstrap_median(imp[sel], boot),
                "samples_median": bootstrap_median(sr.samples[sel, -1], boot),
                "samples_to_98pct_median": bootstrap_median(s98[sel], boot)},
            "per_seed": {str(seed): per_seed(sr, imp, s98, sel & (res.run_seed == seed))
                         for seed in seeds},
        }
    return {
        "plant": Path(cfg.model).name if cfg.model else cfg.plant,
        "preset": cfg.preset,
        "condition": cfg.task.condition.name,
        "task": res.task.record(),
        "linear_model": cfg.linear_model,
        "identification_samples": res.id_samples,
        "runs": cfg.runs,
        "seed": cfg.seed,
        "seeds": list(seeds),
        "c_lin": res.c_lin,
        "c_star": res.optimum.cost,
        "k_lin": res.k_lin,
        "k_star": res.optimum.K,
        "k_star_start": res.optimum.start,
        "available_improvement": (res.c_lin - res.optimum.cost) / res.c_lin,
        "model_free_init_acceptance": res.init_accepted / res.init_draws,
        "model_free_init_draws": res.init_draws,
        "methods": methods,
        "hybrid_better_fraction": hybrid_better_fraction(imp[labels == METHODS[0]],
                                                         imp[labels == METHODS[1]]),
        "verdict": dataclasses.asdict(cfg.verdict),
    }


def per_seed(sr: SearchResult, imp: np.ndarray, s98: np.ndarray, sel: np.ndarray) -> dict:
    """The headline numbers of the runs ``sel`` (one root seed of one method)."""
    return {"runs": int(sel.sum()), "stabilised_rate": float(sr.stabilised[sel].mean()),
            "certified_rate": float((sr.outcome[sel, -1] == "converged").mean()),
            "improvement_median": quantile(imp[sel], 0.5),
            "samples_to_98pct_median": quantile(s98[sel], 0.5)}


def final_windows(plant: Plant, config: PendulumConfig, tk: Task,
                  K_final: np.ndarray) -> FixedWindows:
    """The fixed-window rule's numbers for every run's final gain ``(runs, p, n)``."""
    K = np.where(np.isfinite(K_final), K_final, 0.0)  # a non-finite gain is a failed run anyway
    fw = fixed_windows(plant, K, tk.x0, tk.Q, tk.R, WINDOWS_S, bound=config.verdict.bound,
                       threads=config.threads)
    bad = ~np.all(np.isfinite(K_final), axis=(1, 2))
    return FixedWindows(fw.horizons_s, np.where(bad, np.inf, fw.cost),
                        np.where(bad[:, None], np.inf, fw.ratio))


def median_run(cost: np.ndarray, sel: np.ndarray) -> int:
    """Index of the run whose final cost is the median of the selected runs (inf last)."""
    idx = np.flatnonzero(sel)
    order = idx[np.argsort(cost[idx], kind="stable")]
    return int(order[(len(order) - 1) // 2])


def showcase(res: PendulumResult, steps: int) -> tuple[Plant, list[str], np.ndarray,
                                                        np.ndarray]:
    """What a recording animates: ``K_lin`` and the final gain of each method's median
    run, each rolled out from the task's ``x0`` for ``steps`` steps (noise-free).  Returns
    ``(plant, labels, X (k, steps + 1, n), U (k, steps + 1, p))``."""
    from hybridpg_mj.rollout import evaluate

    sr, labels = res.search, np.array(res.methods)
    gains = {"lqr": res.k_lin}
    for method in dict.fromkeys(res.methods):
        gains[method] = sr.K[median_run(sr.cost[:, -1], labels == method), -1]
    plant = build_plant(res.config)
    roll = evaluate(plant, np.stack(list(gains.values())), res.task.x0, steps, res.task.Q,
                    res.task.R, trajectories=True)
    return plant, list(gains), roll.X, roll.U


def provenance_record(res: PendulumResult) -> dict:
    """``provenance.json``: what the run derived (plant, linear model, optimiser) and the
    versions."""
    return {
        "experiment": "pendulum",
        "plant_description": res.plant,
        "A": res.A,
        "B": res.B,
        "k_star_optimizer": {"iterations": res.optimum.iterations,
                             "grad_norm": res.optimum.grad_norm,
                             "message": res.optimum.message,
                             "converged": res.optimum.converged,
                             "start": res.optimum.start},
        "versions": versions(),
    }


def timing(res: PendulumResult) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent)."""
    return timing_record(res.wall_time, res.search.samples[:, -1], res.search.eval_samples)


# ----------------------------------------------------------------------------- the spec


SPEC = Experiment(
    name="pendulum",
    smoke={"plant": "cartpole-analytic", "runs": 1, "search": {"M": 1}, "init_batch": 512},
    config_type=PendulumConfig, presets=CONFIG_PRESETS, run=run_pendulum, summarise=summary,
    out_name=lambda c: f"pendulum-{plant_name(c)}-{identifier(c.preset, 'preset')}",
    iterations=lambda c: c.search.M,
    shortcuts=(*PLANT_SHORTCUTS, LINEAR_MODEL, *SEARCH_SHORTCUTS,
               Shortcut("--seeds", "seeds", "several root seeds into one result, e.g. 0-4 or "
                        "0,3,7 (replaces --seed)", bounds=(0, 2**63 - 1))),
    plant_settings=plant_settings, notices=plant_notices, preflight=plant_preflight,
    result_notices=lambda s: little_to_gain(s["plant"], s["available_improvement"],
                                            s["condition"], key="task.condition"),
    sweep=search_sweep(lambda c: 2 * c.runs * len(c.root_seeds),
                       lambda c: "per method" + ("" if len(c.root_seeds) == 1
                                                 else f" x {len(c.root_seeds)} seeds")))
