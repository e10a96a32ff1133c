"""The synthetic experiments of the paper's Section 4.1 (Figure 3): hybrid vs model-free.

(The generator, the search presets and the per-system problem, which the Theorem 1
measurement shares, are :mod:`hybridpg_mj.experiments.family`; the batched plant, the
Newton reference and the report live in ``plants/synthetic.py``, ``search/newton.py`` and
``report/synthetic.py``.)

The generator (Section 4.1): ``n = p = 2``; ``A`` and ``B`` have i.i.d. ``N(0, 1)`` entries
and ``A`` is rescaled to spectral radius 0.5; the initial distribution is uniform over two
fixed states drawn from ``N(0, I)`` and rescaled to norm 2; ``Q = 2 I``, ``R = I``;
``f(x) = ℓ x / (1 − 0.9 sin x)`` elementwise.  Every ``(ℓ, repeat)`` pair is its own
system (``A``, ``B`` and the support regenerated), drawn from its own generator
``SeedSequence(seed, spawn_key=(0, ℓ index, repeat))``.

Both methods run Algorithm 1 with the same search settings on every system:

* hybrid: ``K_0 = K_lin``, the LQR gain of ``(A, B, Q, R)``;
* model-free: ``K_0 = 0`` (``A`` is open-loop stable).

All systems of all ``ℓ`` and both methods are advanced in ONE :func:`policy_search` call:
:class:`SyntheticFamily` is a plant whose rows are different systems, so every rollout of
every run is one batch for the rollout engine.

Metrics (per run, then median and 25–75 % band per ``ℓ`` and method):

* improvement over LQR ``(C(K_lin) − C(K_M)) / C(K_lin)`` of the final iterate, ``−inf``
  for a failed run (``experiments.common.improvement``);
* samples to converge: the search samples used when ``C(K_m)`` first reaches
  ``converge_fraction`` (98 %) of ``C(K_lin) − C_ref``; ``inf`` for a failed run or one
  that never does, ``nan`` where ``K_lin`` does not stabilise the system.  ``C_ref`` is
  the smallest cost known for the system: the damped-Newton optimum
  (:mod:`hybridpg_mj.search.newton`) from ``K_lin`` and from 0, or any cost either method
  reached, whichever is lower.

Horizons: the search rollouts use the preset's ``T = 50``; ``C(K_m)`` and the verdict
use ``verdict.horizon_s = 100`` (the family's step is 1, so seconds are steps), extended
up to 400 for undecided gains.  The verdict's linear model is the true linearisation
``(A + ℓ I, B)`` (``f'(0) = ℓ I``), its remainder bound measured per system.

Presets (why these values, and what they measure: the README, "Figure 3"):

* ``paper``: one-point, η = 0.01, r = 0.001, J = 10, T = 50, M = 200 (fails at ``K_1``:
  the first step has Frobenius norm ≈ d Ĉ / (r √J), tens to hundreds);
* ``default``: two-point over a full orthogonal frame (J = d = 4), heavy-ball momentum
  η = 1e-3, β = 0.9, updates clipped to 0.05, M = 200.
* ``natural`` / ``natural-plain`` (issue 12): the Gauss–Newton step of the paper's linear
  part ``(A, B)`` (``Problem.linear_model``, the model ``K_lin`` came from), damped to 0.2,
  on the model control-variate / the plain two-point estimate (see :func:`natural_search`).

``run_synthetic`` is pure; the CLI (``hybridpg synthetic``) writes the results directory.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import (
    MAX_ENV_STEPS,
    METHODS,
    ROW_BYTES,
    check_footprint,
    check_run_settings,
    estimated_steps,
    history_bytes,
    improvement,
    quantile,
    search_rows,
    timing_record,
    versions,
)
from hybridpg_mj.experiments.family import (
    N_INPUT,
    N_STATE,
    N_X0,
    PRESETS,
    Q_DIAG,
    R_DIAG,
    SPECTRAL_RADIUS,
    X0_NORM,
    Systems,
    default_search,
    local_model,
    lqr_gains,
    make_systems,
    paper_ells,
    run_generator,
    system_problem,
    weights,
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
    Companion,
    Experiment,
    identifier,
    search_sweep,
)
from hybridpg_mj.experiments.task import check_search, check_verdict
from hybridpg_mj.search import Iteration, SearchConfig, SearchResult, policy_search
from hybridpg_mj.search.newton import Optima, reference_optima
from hybridpg_mj.verdict import (
    FixedWindows,
    VerdictConfig,
    fixed_windows,
    remainder_directions,
)

# ----------------------------------------------------------------------------- generator


# ----------------------------------------------------------------------------- reference


# ----------------------------------------------------------------------------- config


@dataclass(frozen=True)
class SyntheticConfig:
    """Every setting of one synthetic experiment (saved whole in ``config.json``)."""

    preset: str = "default"
    """Name of the search preset the settings came from."""
    search: SearchConfig = field(default_factory=default_search)
    """Search hyperparameters, the same for both methods."""
    runs: int = 50
    """Repeats (systems) per ℓ; each system is solved by both methods."""
    seed: int = 0
    """Root of every generator (``numpy.random.SeedSequence``)."""
    ells: tuple[float, ...] = field(default_factory=paper_ells)
    """The swept nonlinearity scales ℓ."""
    common_systems: bool = False
    """Reuse the same ``runs`` systems at every ℓ (the paper regenerates them per ℓ)."""
    converge_fraction: float = 0.98
    """A run has converged when ``C(K_m)`` first reaches this fraction of the available
    improvement ``C(K_lin) − C_ref`` of its system."""
    threads: int | None = None
    """Rollout threads (the numpy plant is single-threaded; kept for the CLI)."""
    verdict: VerdictConfig = VerdictConfig(horizon_s=100.0, max_horizon_s=400.0, chunk_s=100.0)
    """How a gain is judged (``dt = 1``: seconds are steps); C(K) sums over ``horizon_s``."""
    max_env_steps: float = MAX_ENV_STEPS
    """Refuse, before any work, a config whose estimated env-steps exceed this (about 9 h at
    600 k steps/s); raise it to run a larger one."""

    def validate(self) -> None:
        """Raise :class:`InputError` naming the first bad setting."""
        check_run_settings(self.runs, self.seed, self.search)
        if len(self.ells) < 1 or not all(np.isfinite(e) and e >= 0 for e in self.ells):
            raise InputError(f"ells must be finite and >= 0, got {list(self.ells)}")
        if not 0 < self.converge_fraction <= 1:
            raise InputError(f"converge_fraction must be in (0, 1], got "
                             f"{self.converge_fraction}")
        self.verdict.validate()
        check_verdict(self.verdict, 1.0)  # the family's step is 1 (seconds are steps)
        check_search(self.search, N_STATE, N_INPUT, 1.0)
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"threads must be in [1, {MAX_THREADS}], got {self.threads}")
        runs = 2 * self.runs * len(self.ells)
        memory = (history_bytes(runs, self.search.M, N_STATE * N_INPUT)
                  + ROW_BYTES * search_rows(runs, self.search, self.verdict, support=2))
        check_footprint("synthetic", estimated_steps(2 * runs, self.search, self.verdict),
                        memory, self.max_env_steps)


def preset_config(name: str) -> SyntheticConfig:
    """The full config of preset ``name`` (its search settings, every other default)."""
    return SyntheticConfig(preset=name, search=PRESETS[name]())


CONFIG_PRESETS: dict[str, Callable[[], SyntheticConfig]] = {
    name: functools.partial(preset_config, name) for name in PRESETS}


@dataclass(frozen=True)
class SyntheticResult:
    """Everything the experiment measured.

    Systems are ℓ-major (see :func:`make_systems`); runs are the hybrid runs of systems
    ``0 … S−1``, then the model-free runs of the same systems.
    """

    config: SyntheticConfig
    systems: Systems
    k_lin: np.ndarray
    """``(S, p, n)`` LQR gains."""
    c_lin: np.ndarray
    """``(S,)`` C(K_lin) on the nonlinear system at eval_T (inf: K_lin does not stabilise)."""
    optima: Optima
    """Damped-Newton optima started at K_lin."""
    optima_zero: Optima
    """Damped-Newton optima started at K = 0."""
    c_ref: np.ndarray
    """``(S,)`` smallest known cost: both optima and every C(K_m) of both runs."""
    methods: list[str]
    run_system: np.ndarray
    """``(runs,)`` the system of each run."""
    search: SearchResult
    windows: FixedWindows
    """The fixed-window rule on every run's final gain (the sensitivity table)."""
    wall_time: dict


def run_synthetic(
    config: SyntheticConfig, progress: Callable[[Iteration], None] | None = None
) -> SyntheticResult:
    """Run both methods on every system (``2 · runs · len(ells)`` runs advanced together)."""
    config.validate()
    t0 = time.perf_counter()
    s = config.search
    systems = make_systems(np.array(config.ells), config.runs, config.seed,
                           config.common_systems)
    family = systems.family()
    S = systems.size
    ids = np.arange(S)
    k_lin = lqr_gains(systems)
    model = local_model(family, remainder_directions(), config.verdict.safety)
    per_system = system_problem(systems, model, config.verdict)
    c_lin = per_system.exact_cost(ids, k_lin)
    opt = reference_optima(per_system, k_lin)
    opt0 = reference_optima(per_system, np.zeros_like(k_lin))
    t_ref = time.perf_counter()

    run_system = np.concatenate([ids, ids])
    problem = system_problem(systems, model, config.verdict, run_system)
    K0 = np.concatenate([k_lin, np.zeros_like(k_lin)])
    rngs = [run_generator(config.seed, mi, int(systems.ell_index[i]), int(systems.repeat[i]))
            for mi in range(len(METHODS)) for i in range(S)]
    result = policy_search(problem, K0, s, rngs, progress)
    t_end = time.perf_counter()
    windows = final_windows(systems, run_system, result.K[:, -1], config.verdict)

    best_run = np.min(result.cost.reshape(2, S, -1), axis=(0, 2))
    c_ref = np.minimum(np.minimum(opt.cost, opt0.cost), best_run)
    return SyntheticResult(
        config=config, systems=systems, k_lin=k_lin, c_lin=c_lin, optima=opt,
        optima_zero=opt0, c_ref=c_ref, methods=[METHODS[0]] * S + [METHODS[1]] * S,
        run_system=run_system, search=result, windows=windows,
        wall_time={"reference_s": t_ref - t0, "search_s": t_end - t_ref,
                   "total_s": t_end - t0},
    )


# ----------------------------------------------------------------------------- metrics


def run_improvement(res: SyntheticResult) -> np.ndarray:
    """``(runs,)`` final improvement over LQR of every run."""
    return improvement(res.c_lin[res.run_system], res.search.cost[:, -1])


def samples_to_converge(res: SyntheticResult, fraction: float | None = None) -> np.ndarray:
    """``(runs,)`` samples used when ``C(K_m)`` first reaches ``fraction`` of the available
    improvement ``C(K_lin) − C_ref`` of the run's system.

    ``inf`` for a failed run and for one that never does; ``nan`` where ``C(K_lin)`` is
    infinite (LQR does not stabilise the system: no target is defined)."""
    fraction = res.config.converge_fraction if fraction is None else fraction
    sr = res.search
    c_lin, c_ref = res.c_lin[res.run_system], res.c_ref[res.run_system]
    with np.errstate(invalid="ignore"):
        target = c_lin - fraction * (c_lin - c_ref)
    reached = sr.cost <= target[:, None]  # (runs, M+1)
    out = np.full(len(reached), np.inf)
    ok = reached.any(axis=1) & sr.stabilised
    out[ok] = sr.samples[ok, np.argmax(reached[ok], axis=1)]
    out[~np.isfinite(c_lin)] = np.nan
    return out


def _band(values: np.ndarray) -> tuple[float, float, float]:
    values = np.asarray(values, dtype=float)
    values = values[~np.isnan(values)]  # nan: undefined for this system (not a failure)
    return quantile(values, 0.5), quantile(values, 0.25), quantile(values, 0.75)


def _distinct_optima(res: SyntheticResult, rtol: float = 1e-6) -> np.ndarray:
    """``(S,)`` systems where Newton from K_lin and from 0 stop at different finite costs."""
    a, b = res.optima.cost, res.optima_zero.cost
    both = np.isfinite(a) & np.isfinite(b)
    with np.errstate(invalid="ignore"):
        return both & (np.abs(a - b) > rtol * np.minimum(a, b))


def summary(res: SyntheticResult) -> dict:
    """The ``summary.json`` object: per ℓ and method, improvement and samples (median,
    25–75 %) and the stabilised rate; per ℓ, facts about the systems themselves."""
    cfg, sr = res.config, res.search
    imp = run_improvement(res)
    sc = samples_to_converge(res)
    labels = np.array(res.methods)
    run_ell = res.systems.ell_index[res.run_system]
    methods: dict[str, list[dict]] = {}
    for method in METHODS:
        rows = []
        for i, ell in enumerate(cfg.ells):
            sel = (labels == method) & (run_ell == i)
            im, ilo, ihi = _band(imp[sel])
            sm, slo, shi = _band(sc[sel])
            rows.append({
                "ell": ell,
                "improvement_median": im, "improvement_p25": ilo, "improvement_p75": ihi,
                "samples_median": sm, "samples_p25": slo, "samples_p75": shi,
                "stabilised_rate": float(sr.stabilised[sel].mean()),
                "certified_rate": float((sr.outcome[sel, -1] == "converged").mean()),
                "converged_rate": float(np.isfinite(sc[sel]).mean()),
                "not_converged_rate": float(np.isinf(sc[sel]).mean()),
                "outcomes": outcome_counts(sr.outcome[sel, -1]),
                "runs": int(sel.sum()),
            })
        methods[method] = rows
    distinct = _distinct_optima(res)
    fw = res.windows
    c_zero = res.search.cost[labels == "model_free", 0]  # C(0) in system order
    with np.errstate(invalid="ignore"):
        avail = improvement(res.c_lin, res.c_ref)
    systems = []
    for i, ell in enumerate(cfg.ells):
        sel = res.systems.ell_index == i
        am, alo, ahi = _band(avail[sel])
        systems.append({
            "ell": ell,
            "lqr_stabilising_rate": float(np.isfinite(res.c_lin[sel]).mean()),
            "zero_stabilising_rate": float(np.isfinite(c_zero[sel]).mean()),
            "available_improvement_median": am, "available_improvement_p25": alo,
            "available_improvement_p75": ahi,
            "distinct_local_optima": int(distinct[sel].sum()),
        })
    return {
        "preset": cfg.preset,
        "seed": cfg.seed,
        "runs": cfg.runs,
        "converge_rtol": None,
        "converge_fraction": cfg.converge_fraction,
        "sample_budget": int(cfg.search.M * cfg.search.rollouts_per_iteration * cfg.search.T),
        "ells": list(cfg.ells),
        "methods": methods,
        "systems": systems,
        "fixed_window": {m: fixed_window_sensitivity(fw, res.c_lin[res.run_system],
                                                     labels == m) for m in METHODS},
        "fixed_window_along_run": {m: along_run_sensitivity(
            sr.ratio, sr.failed_at, sr.cost[:, -1], res.c_lin[res.run_system], labels == m,
            cfg.verdict.horizon_s) for m in METHODS},
        "hybrid_better_fraction": [
            hybrid_better_fraction(imp[(labels == METHODS[0]) & (run_ell == i)],
                                   imp[(labels == METHODS[1]) & (run_ell == i)])
            for i in range(len(cfg.ells))],
        "hybrid_not_below_model_free_same_system": float(np.mean(
            imp[labels == METHODS[0]] >= imp[labels == METHODS[1]])),
        "verdict": dataclasses.asdict(cfg.verdict),
    }


def final_windows(sy: Systems, run_system: np.ndarray, K_final: np.ndarray,
                  verdict: VerdictConfig) -> FixedWindows:
    """The fixed-window rule's numbers for every run's final gain ``(runs, p, n)`` over its
    system's whole support (the worst ratio of the support's states, the mean cost)."""
    m, n = sy.x0s.shape[1], sy.x0s.shape[2]
    rows = np.repeat(run_system, m)
    K = np.where(np.isfinite(K_final), K_final, 0.0)
    Q, R = weights()
    fw = fixed_windows(sy.family().select(rows), np.repeat(K, m, axis=0),
                       sy.x0s[run_system].reshape(-1, n), Q, R, WINDOWS_S,
                       bound=verdict.bound)
    bad = ~np.all(np.isfinite(K_final), axis=(1, 2))
    cost = np.where(bad, np.inf, fw.cost.reshape(-1, m).mean(axis=1))
    ratio = fw.ratio.reshape(-1, m, len(WINDOWS_S)).max(axis=1)
    return FixedWindows(fw.horizons_s, cost, np.where(bad[:, None], np.inf, ratio))


def run_records(res: SyntheticResult) -> list[dict]:
    """One JSON-ready record per run (``runs.jsonl``)."""
    sr, cfg, sy = res.search, res.config, res.systems
    imp = run_improvement(res)
    sc = samples_to_converge(res)
    records = []
    for r, method in enumerate(res.methods):
        s = int(res.run_system[r])
        mi, i, k = METHODS.index(method), int(sy.ell_index[s]), int(sy.repeat[s])
        records.append({
            "method": method,
            "run": r,
            "system": s,
            "ell": float(sy.ell[s]),
            "ell_index": i,
            "repeat": k,
            "seed": cfg.seed,
            "spawn_key": [1, mi, i, k],
            "system_spawn_key": [0, 0 if cfg.common_systems else i, k],
            "A": sy.A[s], "B": sy.B[s], "x0s": sy.x0s[s],
            "K_lin": res.k_lin[s],
            "K_initial": sr.K[r, 0],
            "K_final": sr.K[r, -1],
            "K_ref": res.optima.K[s],
            "c_lin": res.c_lin[s],
            "c_ref": res.c_ref[s],
            "final_cost": sr.cost[r, -1],
            "improvement": imp[r],
            "stabilised": bool(sr.stabilised[r]),
            "outcome": str(sr.outcome[r, -1]),
            "failed_at": int(sr.failed_at[r]),
            "failure": sr.failure[r],
            "samples": int(sr.samples[r, -1]),
            "samples_to_converge": sc[r],
            "spectral_radius_lin": float(sr.rho[r, -1]),
            "cost_curve": sr.cost[r],
            "outcome_curve": [str(o) for o in sr.outcome[r]],
        })
    return records


def provenance_record(res: SyntheticResult) -> dict:
    """``provenance.json``: the generator, the reference optimiser, the versions."""
    return {
        "experiment": "synthetic",
        "generator": {"n": N_STATE, "p": N_INPUT, "A": "N(0,1) entries, scaled to spectral "
                      f"radius {SPECTRAL_RADIUS}", "B": "N(0,1) entries",
                      "x0s": f"{N_X0} states, N(0, I) scaled to norm {X0_NORM}",
                      "Q": f"{Q_DIAG} I", "R": f"{R_DIAG} I",
                      "f": "ell * x / (1 - 0.9 sin x), elementwise",
                      "draw_order": "A, B, x0s from SeedSequence(seed, (0, ell_index, repeat))"},
        "plant_description": res.systems.family().describe(),
        "reference": "damped Newton on the exact cost over verdict.horizon_s, from K_lin "
                     "and from 0; c_ref = min(both, every C(K_m) of both runs)",
        "versions": versions(),
    }


def timing(res: SyntheticResult) -> dict:
    """``timing.json``: wall-clock times and env-steps/s of the search (machine dependent)."""
    return timing_record(res.wall_time, res.search.samples[:, -1], res.search.eval_samples)


SPEC = Experiment(
    name="synthetic",
    smoke={"runs": 1, "ells": [0.02, 0.05], "search": {"M": 1}},
    config_type=SyntheticConfig, presets=CONFIG_PRESETS, run=run_synthetic,
    summarise=summary, out_name=lambda c: f"synthetic-{identifier(c.preset, 'preset')}",
    iterations=lambda c: c.search.M, shortcuts=SEARCH_SHORTCUTS,
    sweep=search_sweep(lambda c: 2 * c.runs * len(c.ells),
                       lambda c: f"per method x {len(c.ells)} ell"
                                 + ("s" if len(c.ells) != 1 else "")),
    companion=Companion(
        "--theory", "also measure the ℓ threshold against Theorem 1 on 20 fixed systems (5 "
        "when --runs < 20): theory/threshold.json", "hybridpg_mj.experiments.theory:SPEC",
        "hybridpg_mj.experiments.theory:companion_config", "theory",
        "hybridpg_mj.report.theory"))
