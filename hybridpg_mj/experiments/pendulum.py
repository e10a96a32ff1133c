"""The cart-pole experiment of the paper's Section 4.2 (Figure 4): hybrid vs model-free.

Both methods run Algorithm 1 with the same search settings on the same plant:

* hybrid: ``K_0 = K_lin``, the LQR gain of the plant's finite-difference linearisation;
* model-free: ``K_0`` drawn from the paper's box and redrawn until the verdict on it is
  ``converged`` (certified) on the nonlinear plant from ``x0``.  With ``u = -K x`` and
  ``x = [y, φ, ẏ, φ̇]`` the only reading of the paper's box consistent with the sign
  pattern of ``K_lin`` is: the gains on ``y`` and ``ẏ`` from ``[−15, 0]``, those on ``φ``
  and ``φ̇`` from ``[0, 15]``.

``run_pendulum`` is pure (it reports progress through a callback); ``write_pendulum``
writes the results directory.  ``K*`` is :func:`reference_optimum` on the exact cost.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hybridpg_mj.config import to_dict
from hybridpg_mj.control import identify_least_squares, linearize, lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import (
    METHODS,
    check_memory,
    improvement,
    timing_record,
    versions,
)
from hybridpg_mj.experiments.outcomes import (
    WINDOWS_S,
    fixed_window_sensitivity,
    hybrid_better_fraction,
    outcome_counts,
)
from hybridpg_mj.experiments.results import check_run_settings, quantile
from hybridpg_mj.plants import Plant, make_plant
from hybridpg_mj.search import Iteration, Problem, SearchConfig, SearchResult, policy_search
from hybridpg_mj.search.reference import Optimum, reference_optimum
from hybridpg_mj.verdict import (
    FixedWindows,
    LocalModel,
    VerdictConfig,
    fixed_windows,
    plant_local_model,
)

PAPER_BOX = ((-15.0, 0.0), (0.0, 15.0), (-15.0, 0.0), (0.0, 15.0))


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


@dataclass(frozen=True)
class PendulumConfig:
    """Every setting of one pendulum experiment (saved whole in ``config.json``)."""

    plant: str = "cartpole"
    """Registered plant: "cartpole" (MuJoCo) or "cartpole-analytic" (the paper's ODE)."""
    preset: str = "default"
    """Name of the search preset the settings came from."""
    search: SearchConfig = field(default_factory=default_search)
    """Search hyperparameters, the same for both methods."""
    runs: int = 50
    """Runs per method."""
    seed: int = 0
    """Root of every generator (``numpy.random.SeedSequence``)."""
    x0: tuple[float, ...] = (0.8, 0.8, 0.2, 0.2)
    """The Dirac initial distribution's state [y, φ, ẏ, φ̇] (m, rad, m/s, rad/s)."""
    q: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    """Diagonal of Q."""
    r: tuple[float, ...] = (1.0,)
    """Diagonal of R."""
    linear_model: str = "fd"
    """Where (A, B) for K_lin come from: "fd" (finite differences: mjd_transitionFD for
    MuJoCo) or "lstsq" (least squares on 200 random one-step transitions near the origin,
    the paper's "estimated from data")."""
    box: tuple[tuple[float, float], ...] = PAPER_BOX
    """Model-free initial gains: uniform per state coordinate [y, φ, ẏ, φ̇]."""
    init_batch: int = 4096
    """Candidate model-free gains drawn per batch."""
    max_init_draws: int = 4_000_000
    """Give up when this many candidates gave too few stabilising gains."""
    threads: int | None = None
    """Rollout threads (None: all cores)."""
    verdict: VerdictConfig = VerdictConfig()
    """How a gain is judged; ``C(K)`` is the sum over ``verdict.horizon_s``."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        from hybridpg_mj.plants import PLANTS

        check_run_settings(self.runs, self.seed, self.search)
        self.verdict.validate()
        if self.plant not in PLANTS:
            raise InputError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        if self.linear_model not in ("fd", "lstsq"):
            raise InputError(f"linear_model must be 'fd' or 'lstsq', got {self.linear_model!r}")
        for name in ("x0", "q", "r"):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                raise InputError(f"{name} has non-finite entries: {list(getattr(self, name))}")
        if not any(self.x0):
            raise InputError("x0 is the equilibrium (all zeros): there is nothing to control")
        if min(self.q) < 0 or min(self.r) <= 0:
            raise InputError("q must be >= 0 and r > 0 (diagonals of Q and R)")
        for lo, hi in self.box:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InputError(f"box interval [{lo}, {hi}] is empty or not finite")
        if not 1 <= self.init_batch <= 1_000_000:
            raise InputError(f"init_batch must be in [1, 1e6], got {self.init_batch}")
        if not 1 <= self.max_init_draws <= 1_000_000_000:
            raise InputError(f"max_init_draws must be in [1, 1e9], got {self.max_init_draws}")
        if self.threads is not None and not 1 <= self.threads <= 256:
            raise InputError(f"threads must be in [1, 256], got {self.threads}")
        check_memory("pendulum", 2 * self.runs, self.search.M, len(self.x0) * len(self.r))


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
    wall_time: dict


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
    """``count`` gains ``(count, 1, n)`` from ``box`` judged ``converged`` from the problem's x0.

    Candidates are drawn ``batch`` at a time; returns the first ``count`` accepted, the
    number drawn and the number accepted (acceptance rate = accepted / drawn).
    """
    lo, hi = np.array(box, dtype=float).T
    found: list[np.ndarray] = []
    draws = accepted = 0
    while accepted < count:
        if draws >= max_draws:
            raise InputError(f"only {accepted} of {count} box gains stabilised in {draws} draws")
        K = rng.uniform(lo, hi, (batch, len(lo)))[:, None, :]
        draws += batch
        ok = problem.judge(np.zeros(batch, dtype=int), K).outcome == "converged"
        found.append(K[ok])
        accepted += int(ok.sum())
    return np.concatenate(found)[:count], draws, accepted


def run_pendulum(
    config: PendulumConfig, progress: Callable[[Iteration], None] | None = None
) -> PendulumResult:
    """Run both methods (``2 · runs`` runs advanced together) and measure everything."""
    config.validate()
    t_start = time.perf_counter()
    plant: Plant = make_plant(config.plant)
    if plant.n != len(config.x0) or plant.n != len(config.q) or plant.p != len(config.r):
        raise InputError(f"plant {config.plant} has n={plant.n}, p={plant.p}")
    Q, R = np.diag(config.q), np.diag(config.r)
    s = config.search
    A_true, B_true = linearize(plant)  # the verdict always uses the true plant's
    if config.linear_model == "fd":
        A, B = A_true, B_true
    else:
        sysid_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2,)))
        A, B = identify_least_squares(plant, sysid_rng)
    k_lin = lqr(A, B, Q, R).K
    runs = config.runs
    model = plant_local_model(plant, A_true, B_true, remainder_generator(config.seed),
                              safety=config.verdict.safety)
    problem = Problem.shared(plant, Q, R, np.array(config.x0), 2 * runs, model,
                             threads=config.threads, verdict=config.verdict,
                             linear_model=(A[None], B[None]))

    def exact(K: np.ndarray) -> np.ndarray:
        return problem.exact_cost(np.zeros(len(K), dtype=int), K)

    c_lin = float(exact(k_lin[None])[0])
    if not np.isfinite(c_lin):
        raise InputError(f"K_lin does not stabilise {config.plant} from x0 = {list(config.x0)}")
    optimum = reference_optimum(exact, k_lin)
    t_ref = time.perf_counter()

    init_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(0,)))
    K_mf, draws, accepted = sample_box_gains(problem, config.box, runs, init_rng,
                                             config.init_batch, config.max_init_draws)
    t_init = time.perf_counter()

    K0 = np.concatenate([np.repeat(k_lin[None], runs, axis=0), K_mf])
    rngs = [run_generator(config.seed, method, j) for method in METHODS for j in range(runs)]
    result = policy_search(problem, K0, s, rngs, progress)
    t_end = time.perf_counter()
    return PendulumResult(
        config=config, plant=plant.describe(), A=A, B=B, k_lin=k_lin, c_lin=c_lin,
        model=model, optimum=optimum, init_accepted=accepted, init_draws=draws,
        methods=[METHODS[0]] * runs + [METHODS[1]] * runs, search=result,
        wall_time={"reference_s": t_ref - t_start, "init_s": t_init - t_ref,
                   "search_s": t_end - t_init, "total_s": t_end - t_start},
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
    fw = final_windows(res)
    for method in METHODS:
        sel = labels == method
        methods[method] = {
            "stabilised_rate": float(sr.stabilised[sel].mean()),
            "certified_rate": float((sr.outcome[sel, -1] == "converged").mean()),
            "outcomes": outcome_counts(sr.outcome[sel, -1]),
            "fixed_window": fixed_window_sensitivity(fw, res.c_lin, sel),
            "improvement_median": quantile(imp[sel], 0.5),
            "improvement_p10": quantile(imp[sel], 0.1),
            "improvement_p90": quantile(imp[sel], 0.9),
            "samples_median": quantile(sr.samples[sel, -1], 0.5),
            "samples_to_98pct_median": quantile(s98[sel], 0.5),
            "runs": int(sel.sum()),
        }
    return {
        "plant": cfg.plant,
        "preset": cfg.preset,
        "runs": cfg.runs,
        "seed": cfg.seed,
        "c_lin": res.c_lin,
        "c_star": res.optimum.cost,
        "k_lin": res.k_lin,
        "k_star": res.optimum.K,
        "available_improvement": (res.c_lin - res.optimum.cost) / res.c_lin,
        "model_free_init_acceptance": res.init_accepted / res.init_draws,
        "model_free_init_draws": res.init_draws,
        "methods": methods,
        "hybrid_better_fraction": hybrid_better_fraction(imp[labels == METHODS[0]],
                                                         imp[labels == METHODS[1]]),
        "verdict": dataclasses.asdict(cfg.verdict),
    }


def final_windows(res: PendulumResult) -> FixedWindows:
    """The fixed-window rule's numbers for every run's final gain (sensitivity table)."""
    cfg = res.config
    plant = make_plant(cfg.plant)
    K = res.search.K[:, -1]
    K = np.where(np.isfinite(K), K, 0.0)  # a non-finite gain is a failed run anyway
    fw = fixed_windows(plant, K, np.array(cfg.x0), np.diag(cfg.q), np.diag(cfg.r), WINDOWS_S,
                       bound=cfg.verdict.bound, threads=cfg.threads)
    bad = ~np.all(np.isfinite(res.search.K[:, -1]), axis=(1, 2))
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
                             "message": res.optimum.message},
        "versions": versions(),
    }


def timing(res: PendulumResult) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent)."""
    return timing_record(res.wall_time, res.search.samples[:, -1], res.search.eval_samples)
