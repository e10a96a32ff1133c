"""The cart-pole experiment of the paper's Section 4.2 (Figure 4): hybrid vs model-free,
on any plant with a task card (``--plant``) or any MJCF file (``--model``).

(About 600 lines: the presets, the task/model-error/identification sub-configs, the run
and the metrics of Figure 4 are one experiment; its report is ``pendulum_report.py``.
Splitting the config from the metrics is the next clean-up.)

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

``run_pendulum`` is pure (it reports progress through a callback); ``write_pendulum``
writes the results directory.  ``K*`` is the best known optimum of the exact cost: BFGS
from ``K_lin`` (and, where it stops short, from ``s · K_lin`` for ``config.k_star_scales``),
then from the best final gain of the runs
if that is lower (:mod:`hybridpg_mj.search.reference`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridpg_mj.config import to_dict
from hybridpg_mj.control import LQRError, identify_least_squares, linearize, lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import (
    METHODS,
    check_memory,
    check_run_settings,
    improvement,
    quantile,
    timing_record,
    versions,
)
from hybridpg_mj.experiments.outcomes import (
    WINDOWS_S,
    along_run_sensitivity,
    fixed_window_sensitivity,
    hybrid_better_fraction,
    outcome_counts,
)
from hybridpg_mj.experiments.protocol import (
    MAX_THREADS,
    SEARCH_SHORTCUTS,
    Experiment,
    Shortcut,
    identifier,
)
from hybridpg_mj.plants import ModelError, Plant, TaskCard, task, user_card
from hybridpg_mj.plants.tasks import default_x0, relative_box, sign_box
from hybridpg_mj.search import Iteration, Problem, SearchConfig, SearchResult, policy_search
from hybridpg_mj.search.reference import Optimum, best_known, multistart
from hybridpg_mj.verdict import (
    FixedWindows,
    LocalModel,
    VerdictConfig,
    fixed_windows,
    plant_local_model,
)


def paper_search() -> SearchConfig:
    """The paper's settings: one-point estimator, η = 0.01, r = 0.001, T = 2000, J = 3, M = 500."""
    return SearchConfig(estimator="one_point", step="fixed", eta=0.01, r=0.001, J=3, T=2000,
                        M=500)


def default_search() -> SearchConfig:
    """Our measured choice (README, "Presets"): two-point estimator on a random orthogonal
    frame (J = d = 4), heavy-ball momentum, a 0.1 trust region on each step, T = 600."""
    return SearchConfig(estimator="two_point", step="momentum", eta=1e-3, beta=0.9, r=0.01,
                        J=4, orthogonal=True, T=600, M=120, max_step=0.1)


def plain_search() -> SearchConfig:
    """Algorithm 1's plain fixed step with the default's estimator: the baseline step rule."""
    return SearchConfig(estimator="two_point", step="fixed", eta=2e-3, r=0.01, J=4,
                        orthogonal=True, T=600, M=300, max_step=0.05)


def budget_search() -> SearchConfig:
    """The default's search at the paper's horizon T = 2000 and budget (M = 187 iterations
    of 8 rollouts: 2.99 M samples per run, the paper's 500 x 3 x 2000 = 3 M)."""
    return dataclasses.replace(default_search(), T=2000, M=187)


def natural_search() -> SearchConfig:
    """Model-informed (issue 12): the default's two-point frame (J = d = 4, T = 600) with the
    linear model as control variate and the model's Gauss–Newton step (size 1/2)."""
    return SearchConfig(estimator="model_cv", step="natural", eta=1e-3, r=0.01, J=4,
                        orthogonal=True, T=600, M=30)


def natural_finite_search() -> SearchConfig:
    """``natural`` with the Gauss–Newton metric summed over the rollout horizon (t ≤ T)."""
    return dataclasses.replace(natural_search(), gn_finite=True)


PRESETS: dict[str, Callable[[], SearchConfig]] = {
    "paper": paper_search, "default": default_search, "plain": plain_search,
    "budget": budget_search, "natural": natural_search,
    "natural-finite": natural_finite_search}


LINEAR_MODELS = ("fd", "lstsq", "nominal")


@dataclass(frozen=True)
class TaskConfig:
    """Overrides of the plant's task card (``null``: the card's value; ``hybridpg plants``)."""

    x0: tuple[float, ...] | None = None
    """The Dirac initial distribution's state, the deviation from the equilibrium, in the
    order of the plant's state names (cartpole: [y, φ, ẏ, φ̇] in m, rad, m/s, rad/s)."""
    q: tuple[float, ...] | None = None
    """Diagonal of Q (card: ones)."""
    r: tuple[float, ...] | None = None
    """Diagonal of R (card: ones)."""
    box: tuple[tuple[float, float], ...] | None = None
    """Model-free initial gains: uniform per gain entry (p·n intervals)."""
    box_scale: float | None = None
    """Scale s of the sign rule: entry i from [0, s] if K_lin,i ≥ 0 else [−s, 0] (used when
    ``box`` is null and the card has no explicit box, or when this is set)."""
    box_relative: float | None = None
    """Factor f of the relative rule: entry i between 0 and f · K_lin,i (when set and
    ``box``, ``box_scale`` are null)."""

    def validate(self) -> None:
        for name in ("x0", "q", "r"):
            v = getattr(self, name)
            if v is not None and not all(math.isfinite(e) for e in v):
                raise InputError(f"task.{name} has non-finite entries: {list(v)}")
        if self.x0 is not None and not any(self.x0):
            raise InputError("task.x0 is the equilibrium (all zeros): there is nothing to "
                             "control")
        if (self.q is not None and min(self.q, default=0) < 0) or (
                self.r is not None and min(self.r, default=1) <= 0):
            raise InputError("task.q must be >= 0 and task.r > 0 (diagonals of Q and R)")
        for lo, hi in self.box or ():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InputError(f"task.box interval [{lo}, {hi}] is empty or not finite")
        for name in ("box_scale", "box_relative"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputError(f"task.{name} must be finite and > 0, got {v}")


@dataclass(frozen=True)
class SysIdConfig:
    """Least-squares identification (``linear_model = "lstsq"``)."""

    samples: int = 200
    """One-step transitions near the equilibrium (counted in each hybrid run's samples)."""
    scale: float = 1e-3
    """Standard deviation of the excitation: states and inputs ``N(0, scale²)``."""
    noise: float = 0.0
    """Standard deviation of Gaussian noise added to each measured next state."""

    def validate(self) -> None:
        if not 1 <= self.samples <= 10_000_000:
            raise InputError(f"sysid.samples must be in [1, 1e7], got {self.samples}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"sysid.scale must be finite and > 0, got {self.scale}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise InputError(f"sysid.noise must be finite and >= 0, got {self.noise}")


@dataclass(frozen=True)
class PendulumConfig:
    """Every setting of one pendulum experiment (saved whole in ``config.json``)."""

    plant: str = "cartpole"
    """Registered plant (a task card, ``hybridpg plants``); ignored when ``model`` is set."""
    model: str | None = None
    """A user MJCF file (every hinge/slide joint is state): overrides ``plant``."""
    integrator: str | None = None
    """Integrator used instead of RK4 (Euler, implicit, implicitfast; null: Euler)."""
    preset: str = "default"
    """Name of the search preset the settings came from."""
    search: SearchConfig = field(default_factory=default_search)
    """Search hyperparameters, the same for both methods."""
    runs: int = 50
    """Runs per method."""
    seed: int = 0
    """Root of every generator (``numpy.random.SeedSequence``)."""
    task: TaskConfig = TaskConfig()
    """x0, Q, R and the model-free box (null fields: the plant's task card)."""
    linear_model: str = "fd"
    """Where (A, B) for K_lin come from: "fd" (finite differences of the true plant:
    mjd_transitionFD for MuJoCo), "lstsq" (least squares on ``sysid.samples`` one-step
    transitions near the equilibrium, the paper's "estimated from data"; the samples are
    counted in each hybrid run's budget) or "nominal" (finite differences of a model whose
    parameters are off by ``model_error``)."""
    model_error: ModelError = ModelError()
    """Factors on the nominal model's parameters (``linear_model = "nominal"`` only)."""
    sysid: SysIdConfig = SysIdConfig()
    """The identification of ``linear_model = "lstsq"``."""
    init_batch: int = 4096
    """Candidate model-free gains drawn per batch."""
    max_init_draws: int = 4_000_000
    """Give up when this many candidates gave too few stabilising gains."""
    threads: int | None = None
    """Rollout threads (None: all cores)."""
    verdict: VerdictConfig = VerdictConfig()
    """How a gain is judged; ``C(K)`` is the sum over ``verdict.horizon_s``."""
    k_star_scales: tuple[float, ...] = (1.0, 0.5, 0.7, 1.4, 2.0)
    """K* is the lowest BFGS minimum from ``s · K_lin`` over these ``s`` (the true
    plant's K_lin; starts with an infinite cost are skipped; the starts after the first
    only if BFGS from it stopped short, or ``k_star_always``), then from the best final
    gain of the runs if that is lower (``summary.k_star_start`` says which)."""
    k_star_always: bool = False
    """Try every start of ``k_star_scales`` even when BFGS from the first converged."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        from hybridpg_mj.plants import PLANTS
        from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

        check_run_settings(self.runs, self.seed, self.search)
        self.verdict.validate()
        if self.model is None and self.plant not in PLANTS:
            raise InputError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                             f"{self.integrator!r}")
        if self.linear_model not in LINEAR_MODELS:
            raise InputError(f"linear_model must be one of {', '.join(LINEAR_MODELS)}, got "
                             f"{self.linear_model!r}")
        self.task.validate()
        self.sysid.validate()
        self.model_error.validate()
        if not self.model_error.exact and self.linear_model != "nominal":
            raise InputError("model_error applies to linear_model = 'nominal' only (the "
                             "simulated plant is never changed)")
        if not 1 <= self.init_batch <= 1_000_000:
            raise InputError(f"init_batch must be in [1, 1e6], got {self.init_batch}")
        if not 1 <= self.max_init_draws <= 1_000_000_000:
            raise InputError(f"max_init_draws must be in [1, 1e9], got {self.max_init_draws}")
        if not self.k_star_scales or not all(
                math.isfinite(s) and s > 0 for s in self.k_star_scales):
            raise InputError(f"k_star_scales must be finite and > 0 (and not empty), got "
                             f"{list(self.k_star_scales)}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"threads must be in [1, {MAX_THREADS}], got {self.threads}")
        n = len(self.task.x0) if self.task.x0 is not None else 6
        check_memory("pendulum", 2 * self.runs, self.search.M, n * len(self.task.r or (1,)))


def plant_card(config) -> TaskCard:
    """The task card of a config's plant (a user MJCF's generic card for ``model``)."""
    return user_card(config.model) if config.model else task(config.plant)


def plant_settings(config) -> dict:
    """The config overrides the config's plant needs under its preset (its task card's
    :func:`~hybridpg_mj.plants.tasks.card_overrides`; none for an unknown plant, which
    ``validate`` reports)."""
    from hybridpg_mj.plants import TASKS
    from hybridpg_mj.plants.tasks import card_overrides

    if config.model is None and config.plant not in TASKS:
        return {}
    return card_overrides(plant_card(config), config.preset)


def build_plant(config, model_error: ModelError | None = None) -> Plant:
    """The true plant of a config (with ``model_error``: the nominal model of it)."""
    return plant_card(config).build(integrator=config.integrator, model_error=model_error)


@dataclass(frozen=True)
class Task:
    """The task a run solved: the card with the config's overrides, resolved."""

    x0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    box: tuple[tuple[float, float], ...]
    state: list[str]
    label: str

    def record(self) -> dict:
        return {"label": self.label, "state": self.state, "x0": self.x0,
                "q": np.diag(self.Q), "r": np.diag(self.R), "box": [list(b) for b in self.box]}


def resolve_task(config, plant: Plant, A: np.ndarray, B: np.ndarray
                 ) -> tuple[Task, np.ndarray]:
    """x0, Q, R, box of ``config`` on ``plant`` and ``K_fd``, the LQR gain of the true
    plant's linearisation ``(A, B)`` (the box rule uses its signs, so that the model-free
    starts do not depend on the linear model of the hybrid)."""
    card, t = plant_card(config), config.task
    x0 = t.x0 if t.x0 is not None else (card.x0 if card.x0 is not None
                                        else default_x0(plant))
    q = t.q if t.q is not None else (card.q or (1.0,) * plant.n)
    r = t.r if t.r is not None else (card.r or (1.0,) * plant.p)
    name = config.model or config.plant
    for key, v, k in (("x0", x0, plant.n), ("q", q, plant.n), ("r", r, plant.p)):
        if len(v) != k:
            raise InputError(f"task.{key} has {len(v)} entries; plant {name} has n = "
                             f"{plant.n}, p = {plant.p} (state: {', '.join(plant.state_names())})")
    k_fd = lqr_gain(A, B, np.diag(q), np.diag(r), f"plant {name}")
    if t.box is not None:
        box = tuple(tuple(b) for b in t.box)
    elif t.box_scale is not None:
        box = sign_box(k_fd, t.box_scale)
    elif t.box_relative is not None:
        box = relative_box(k_fd, t.box_relative)
    elif card.box is not None:
        box = card.box
    elif card.box_relative is not None:
        box = relative_box(k_fd, card.box_relative)
    else:
        box = sign_box(k_fd, card.box_scale or float(np.abs(k_fd).max()))
    if len(box) != plant.n * plant.p:
        raise InputError(f"task.box has {len(box)} intervals; K has p·n = {plant.n * plant.p}"
                         f" entries")
    return Task(x0=np.array(x0, float), Q=np.diag(q), R=np.diag(r), box=box,
                state=plant.state_names(), label=card.label), k_fd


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
    wall_time: dict
    k_fd: np.ndarray | None = None
    """The LQR gain of the true plant's linearisation (= ``k_lin`` for ``fd``)."""
    id_samples: int = 0
    """Identification samples counted in each hybrid run (``lstsq``)."""


def spawn_key(method: str, run: int) -> tuple[int, int, int]:
    """Run ``run`` of ``method``'s generator key ``(1, method index, run)``: a run's
    randomness does not depend on how many runs the experiment has."""
    return (1, METHODS.index(method), run)


def remainder_generator(seed: int) -> np.random.Generator:
    """The generator of the remainder measurement's directions, ``spawn_key (3,)``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(3,)))


def run_generator(seed: int, method: str, run: int) -> np.random.Generator:
    """The generator of run ``run`` of ``method``: ``SeedSequence(seed, spawn_key)``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=spawn_key(method, run)))


def sample_box_gains(
    problem: Problem, box, count: int, rng: np.random.Generator, batch: int, max_draws: int
) -> tuple[np.ndarray, int, int]:
    """``count`` gains ``(count, p, n)`` from ``box`` judged ``converged`` from the problem's x0.

    Candidates are drawn ``batch`` at a time; returns the first ``count`` accepted, the
    number drawn and the number accepted (acceptance rate = accepted / drawn).
    """
    lo, hi = np.array(box, dtype=float).T
    p, n = problem.R.shape[0], problem.Q.shape[0]
    found: list[np.ndarray] = []
    draws = accepted = 0
    while accepted < count:
        if draws >= max_draws:
            raise InputError(f"only {accepted} of {count} box gains stabilised in {draws} draws"
                             f" (set task.box or task.box_scale)")
        K = rng.uniform(lo, hi, (batch, len(lo))).reshape(batch, p, n)
        draws += batch
        # ρ(A − B K) ≥ 1 is "unstable" whatever the rollout shows: judge only the others
        # (the same verdicts; a saturating plant keeps unstable loops bounded for the
        # whole horizon, which would cost 100 s of simulation each)
        A, B = problem.model.A[0], problem.model.B[0]
        stable = np.abs(np.linalg.eigvals(A[None] - B[None] @ K)).max(axis=1) < 1
        ok = np.zeros(batch, dtype=bool)
        idx = np.flatnonzero(stable)
        if idx.size:
            ok[idx] = problem.judge(np.zeros(idx.size, dtype=int), K[idx]).outcome == "converged"
        found.append(K[ok])
        accepted += int(ok.sum())
    return np.concatenate(found)[:count], draws, accepted


def linear_model(config: PendulumConfig, plant: Plant, A_true: np.ndarray,
                 B_true: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``(A, B, samples)``: the linear model K_lin comes from, and the plant samples it cost."""
    from hybridpg_mj.control import linearize as lin

    if config.linear_model == "fd":
        return A_true, B_true, 0
    if config.linear_model == "lstsq":
        s = config.sysid
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2,)))
        A, B = identify_least_squares(plant, rng, samples=s.samples, scale=s.scale,
                                      noise=s.noise)
        return A, B, s.samples
    A, B = lin(build_plant(config, config.model_error))
    return A, B, 0


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, what: str):
    """The LQR gain, or an :class:`InputError` saying which model is not stabilisable."""
    try:
        return lqr(A, B, Q, R).K
    except LQRError as err:
        raise InputError(f"{what}: {err}") from None


def run_pendulum(
    config: PendulumConfig, progress: Callable[[Iteration], None] | None = None
) -> PendulumResult:
    """Run both methods (``2 · runs`` runs advanced together) and measure everything."""
    config.validate()
    t_start = time.perf_counter()
    plant: Plant = build_plant(config)
    name = config.model or config.plant
    A_true, B_true = linearize(plant)  # the verdict always uses the true plant's
    tk, k_fd = resolve_task(config, plant, A_true, B_true)
    Q, R = tk.Q, tk.R
    s = config.search
    A, B, id_samples = linear_model(config, plant, A_true, B_true)
    k_lin = lqr_gain(A, B, Q, R, f"the {config.linear_model} linear model of {name}")
    runs = config.runs
    model = plant_local_model(plant, A_true, B_true, remainder_generator(config.seed),
                              safety=config.verdict.safety)
    problem = Problem.shared(plant, Q, R, tk.x0, 2 * runs, model,
                             threads=config.threads, verdict=config.verdict,
                             linear_model=(A[None], B[None]))

    def exact(K: np.ndarray) -> np.ndarray:
        return problem.exact_cost(np.zeros(len(K), dtype=int), K)

    c_lin = float(exact(k_lin[None])[0])
    if not np.isfinite(c_lin):
        raise InputError(f"K_lin does not stabilise {name} from x0 = {list(tk.x0)} "
                         f"(set task.x0 closer to the equilibrium)")
    optimum = multistart(exact, k_lin if config.linear_model == "fd" else k_fd,
                         config.k_star_scales, always=config.k_star_always)
    t_ref = time.perf_counter()

    init_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(0,)))
    K_mf, draws, accepted = sample_box_gains(problem, tk.box, runs, init_rng,
                                             config.init_batch, config.max_init_draws)
    t_init = time.perf_counter()

    K0 = np.concatenate([np.repeat(k_lin[None], runs, axis=0), K_mf])
    rngs = [run_generator(config.seed, method, j) for method in METHODS for j in range(runs)]
    result = policy_search(problem, K0, s, rngs, progress)
    # K* is the best known optimum: BFGS again from a final gain that beats it
    optimum = best_known(exact, optimum, result.K[:, -1], result.cost[:, -1], "the final gain "
                         "of run")
    if id_samples:
        offset = np.where(np.arange(2 * runs) < runs, id_samples, 0)
        result = dataclasses.replace(result, samples=result.samples + offset[:, None])
    t_end = time.perf_counter()
    windows = final_windows(plant, config, tk, result.K[:, -1])
    return PendulumResult(
        config=config, plant=plant.describe(), task=tk, A=A, B=B, k_lin=k_lin, c_lin=c_lin,
        model=model, optimum=optimum, init_accepted=accepted, init_draws=draws,
        methods=[METHODS[0]] * runs + [METHODS[1]] * runs, search=result, windows=windows,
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
            "seed": cfg.seed,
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
        }
    return {
        "plant": cfg.model or cfg.plant,
        "preset": cfg.preset,
        "task": res.task.record(),
        "linear_model": cfg.linear_model,
        "identification_samples": res.id_samples,
        "runs": cfg.runs,
        "seed": cfg.seed,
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


def final_windows(plant: Plant, config: PendulumConfig, tk: Task,
                  K_final: np.ndarray) -> FixedWindows:
    """The fixed-window rule's numbers for every run's final gain ``(runs, p, n)``."""
    K = np.where(np.isfinite(K_final), K_final, 0.0)  # a non-finite gain is a failed run anyway
    fw = fixed_windows(plant, K, tk.x0, tk.Q, tk.R, WINDOWS_S, bound=config.verdict.bound,
                       threads=config.threads)
    bad = ~np.all(np.isfinite(K_final), axis=(1, 2))
    return FixedWindows(fw.horizons_s, np.where(bad, np.inf, fw.cost),
                        np.where(bad[:, None], np.inf, fw.ratio))


def config_record(res: PendulumResult) -> dict:
    """``config.json``: exactly the config (``--config`` takes it back)."""
    return {"experiment": "pendulum", **to_dict(res.config)}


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


def _plants() -> list[str]:
    from hybridpg_mj.plants import PLANTS

    return list(PLANTS)


def _integrators() -> list[str]:
    from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

    return list(INTEGRATORS)


PLANT_SHORTCUTS = (
    Shortcut("--plant", "plant", "registered plant (hybridpg plants)", choices=_plants),
    Shortcut("--model", "model", "a user MJCF file (overrides --plant)", file=True),
    Shortcut("--integrator", "integrator", "integrator used instead of RK4 (default: Euler)",
             choices=_integrators),
)
"""The plant flags of every experiment on a plant."""
LINEAR_MODEL = Shortcut("--linear-model", "linear_model",
                        "(A, B) for K_lin: finite differences, least squares, or a wrong "
                        "(nominal) model", choices=lambda: list(LINEAR_MODELS))


def plant_name(config) -> str:
    """The plant part of a default output name: the registered plant, or the user MJCF
    file's stem made a plain name."""
    if config.model:
        return re.sub(r"[^A-Za-z0-9_.+-]", "_", Path(config.model).stem).lstrip(".") or "model"
    return identifier(config.plant, "plant")


def plant_notices(config) -> list[str]:
    """What the user should know about the plant before the run (integrator switched)."""
    return list(build_plant(config).notices)


SPEC = Experiment(
    name="pendulum", help="Figure 4: hybrid vs model-free on a pendulum plant",
    config_type=PendulumConfig, presets=CONFIG_PRESETS, run=run_pendulum, summarise=summary,
    out_name=lambda c: f"pendulum-{plant_name(c)}-{identifier(c.preset, 'preset')}",
    iterations=lambda c: c.search.M,
    shortcuts=(*PLANT_SHORTCUTS, LINEAR_MODEL, *SEARCH_SHORTCUTS),
    plant_settings=plant_settings, notices=plant_notices, recordable=True)
