"""Warm starts from wrong or identified models (``hybridpg mismatch``).

The paper's premise is a linear model that is *wrong*.  This experiment sweeps how wrong:
for each point of the sweep the hybrid's ``K_lin`` is the LQR gain of

* a *nominal* model whose parameters are off by a factor (``pole_mass``,
  ``pole_length``, ``friction``, ... of :mod:`hybridpg_mj.plants.model_error`), or
* a least-squares fit to ``N`` noisy one-step transitions near the equilibrium (the
  ``N`` samples are counted in each of those hybrid runs),

and ``runs`` hybrid runs start from it on the *true* plant.  One set of ``runs``
model-free runs (the same box gains and generators as ``hybridpg pendulum``) is the
baseline.  Run ``j`` of every point draws from the pendulum experiment's hybrid generator
``j``, so the point "factor 1" *is* the ``fd`` warm start, run for run.

Reported per point: whether ``K_lin`` stabilises (the verdict from x0), the stabilised
rate, the median gap to ``K*`` ``(C(K_M) − C*) / C*`` and the median total samples; and,
from a fine scan of the factor (the verdict on ``K_lin`` only), the errors at which
``K_lin`` stops stabilising.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridpg_mj.control import identify_least_squares, linearize, lqr
from hybridpg_mj.control.lqr import LQRError
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import (
    ROW_BYTES,
    check_footprint,
    estimated_steps,
    history_bytes,
    optimum_key,
    quantile,
    remembered_optimum,
    search_rows,
)
from hybridpg_mj.experiments.pendulum import run_generator
from hybridpg_mj.experiments.protocol import SEARCH_SHORTCUTS, Experiment, identifier
from hybridpg_mj.experiments.task import (
    PLANT_SHORTCUTS,
    PRESETS,
    PlantRunConfig,
    SysIdConfig,
    build_plant,
    pin_model,
    plant_name,
    plant_notices,
    plant_preflight,
    plant_settings,
    resolve_task,
    sample_box_gains,
    search_for,
)
from hybridpg_mj.plants import ModelError
from hybridpg_mj.plants.model_error import FACTORS
from hybridpg_mj.search import Iteration, Problem, SearchResult, policy_search
from hybridpg_mj.search.reference import Optimum, multistart
from hybridpg_mj.verdict import LocalModel, plant_local_model


@dataclass(frozen=True)
class MismatchConfig(PlantRunConfig):
    """Every setting of one mismatch sweep (saved whole in ``config.json``); the settings
    every plant experiment shares are :class:`PlantRunConfig`'s."""

    runs: int = 10
    """Hybrid runs per point, and model-free runs."""
    sysid: SysIdConfig = SysIdConfig(noise=1e-5)
    """Excitation and measurement noise of the ``lstsq`` points (``samples`` unused)."""
    parameters: tuple[str, ...] = ("pole_mass", "pole_length", "friction")
    """Model parameters swept (fields of ``model_error``)."""
    factors: tuple[float, ...] = (0.5, 0.8, 1.25, 2.0)
    """Factors of each parameter run with the search (1.0 is always run, once)."""
    sysid_samples: tuple[int, ...] = (10, 30, 100, 1000)
    """Identification sample counts run with the search (``lstsq`` points)."""
    scan: tuple[float, ...] = tuple(float(f) for f in np.round(np.geomspace(0.05, 20, 49), 4))
    """Factors at which only the verdict on ``K_lin`` is taken (the stabilisation limits)."""

    def validate(self) -> None:
        self.validate_plant_run()
        if not self.task.condition.is_paper:
            raise InputError("task.condition: mismatch builds its own models from the card's "
                             "x0; conditions apply to hybridpg pendulum and benchmark")
        for name in self.parameters:
            if name not in FACTORS:
                raise InputError(f"parameters: {name!r} is not one of {', '.join(FACTORS)}")
        for f in (*self.factors, *self.scan):
            if not (np.isfinite(f) and f > 0):
                raise InputError(f"factors and scan must be finite and > 0, got {f}")
        for k in self.sysid_samples:
            if not 1 <= k <= 10_000_000:
                raise InputError(f"sysid_samples must be in [1, 1e7], got {k}")
        if not self.factors or not self.scan:
            raise InputError(f"factors and scan must not be empty, got {list(self.factors)} "
                             f"and {list(self.scan)}")
        points = 1 + len(self.parameters) * len(self.factors) + len(self.sysid_samples) + 1
        runs = points * self.runs
        memory = (history_bytes(runs, self.search.M, 6)
                  + ROW_BYTES * (search_rows(runs, self.search, self.verdict)
                                 + self.init_batch + len(self.scan) * len(self.parameters)))
        check_footprint("mismatch", estimated_steps(runs, self.search, self.verdict), memory,
                        self.max_env_steps)


def preset_config(name: str) -> MismatchConfig:
    return MismatchConfig(preset=name, search=PRESETS[name]())


CONFIG_PRESETS: dict[str, Callable[[], MismatchConfig]] = {
    name: functools.partial(preset_config, name) for name in PRESETS}


def iterations(config: MismatchConfig) -> int:
    return config.search.M


@dataclass(frozen=True)
class Point:
    """One linear model of the sweep."""

    kind: str
    """"nominal" (a factor on ``parameter``) or "lstsq" (``samples`` transitions)."""
    parameter: str | None
    value: float
    """The factor, or the number of identification samples."""
    k_lin: np.ndarray | None
    """``None``: the model is not stabilisable (no LQR gain)."""
    c_lin: float
    """``C(K_lin)`` on the true plant (``inf``: it does not stabilise)."""
    outcome: str
    id_samples: int = 0


@dataclass(frozen=True)
class MismatchResult:
    config: MismatchConfig
    plant: dict
    k_fd: np.ndarray
    c_fd: float
    optimum: Optimum
    points: list[Point]
    scan: dict
    """parameter -> (factors, outcomes of K_lin)."""
    run_point: np.ndarray
    """``(runs searched,)`` the point index of each run; -1 for the model-free runs."""
    search: SearchResult
    init_draws: int
    wall_time: dict


def _gain(A, B, Q, R) -> np.ndarray | None:
    try:
        return lqr(A, B, Q, R).K
    except LQRError:
        return None


def run_mismatch(config: MismatchConfig,
                 progress: Callable[[Iteration], None] | None = None) -> MismatchResult:
    """The sweep (pure: progress through the callback).

    (One function: one batch of searches over every wrong and identified model needs the
    models, their gains and the runs' indexing in one scope.)"""
    config.validate()
    config = pin_model(config)
    t0 = time.perf_counter()
    plant = build_plant(config)
    A_true, B_true = linearize(plant)
    tk, k_fd = resolve_task(config, plant, A_true, B_true)
    Q, R = tk.Q, tk.R
    model = plant_local_model(plant, A_true, B_true,
                              safety=config.verdict.safety)
    judge_problem = Problem.shared(plant, Q, R, tk.x0, 1, model, threads=config.threads,
                                   verdict=config.verdict)

    def verdict(K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        j = judge_problem.judge(np.zeros(len(K), dtype=int), K)
        return j.cost, j.outcome

    c_fd = float(verdict(k_fd[None])[0][0])
    if not np.isfinite(c_fd):
        raise InputError(f"K_lin does not stabilise the plant from x0 = {tk.x0.tolist()}")
    optimum, _ = remembered_optimum(
        optimum_key(plant, judge_problem, k_fd, config.k_star_scales, config.k_star_always),
        lambda: multistart(lambda K: verdict(K)[0], k_fd, config.k_star_scales,
                           always=config.k_star_always))

    def nominal_gain(parameter: str, factor: float) -> np.ndarray | None:
        err = ModelError(**{parameter: factor})
        return _gain(*linearize(build_plant(config, err)), Q, R)

    # the linear models of the sweep
    specs: list[tuple[str, str | None, float, np.ndarray | None, int]] = [
        ("nominal", None, 1.0, k_fd, 0)]
    for parameter in config.parameters:
        for f in config.factors:
            if f != 1.0:
                specs.append(("nominal", parameter, f, nominal_gain(parameter, f), 0))
    for i, k in enumerate(config.sysid_samples):
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2, i)))
        A, B = identify_least_squares(plant, rng, samples=k, scale=config.sysid.scale,
                                      noise=config.sysid.noise)
        specs.append(("lstsq", None, float(k), _gain(A, B, Q, R), k))
    gains = [s[3] for s in specs]
    ok = [g is not None for g in gains]
    costs = np.full(len(specs), np.inf)
    outcomes = np.array(["unstabilisable"] * len(specs), dtype=object)
    if any(ok):
        c, o = verdict(np.stack([g for g in gains if g is not None]))
        costs[ok], outcomes[ok] = c, o
    points = [Point(kind, par, val, g, float(c), str(o), ids)
              for (kind, par, val, g, ids), c, o in zip(specs, costs, outcomes, strict=True)]
    # the scan: the verdict on K_lin only
    scan = {}
    for parameter in config.parameters:
        ks = [nominal_gain(parameter, f) for f in config.scan]
        out = np.array(["unstabilisable"] * len(ks), dtype=object)
        good = [k is not None for k in ks]
        if any(good):
            out[good] = verdict(np.stack([k for k in ks if k is not None]))[1]
        scan[parameter] = (np.array(config.scan), out.astype(str))
    t_ref = time.perf_counter()
    # model-free baseline: the pendulum experiment's box gains and generators
    searched = [i for i, pt in enumerate(points) if np.isfinite(pt.c_lin)]
    runs = config.runs
    S = len(searched) + 1
    init_rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(0,)))
    K_mf, draws, _ = sample_box_gains(judge_problem, tk.box, runs, init_rng, config.init_batch,
                                      config.max_init_draws)
    K0 = np.concatenate([np.repeat(points[i].k_lin[None], runs, axis=0) for i in searched]
                        + [K_mf])
    run_point = np.concatenate([np.repeat(searched, runs), np.full(runs, -1)]).astype(int)
    systems = np.repeat(np.arange(S), runs)
    lin_A, lin_B = [], []
    for i in searched:  # the model each hybrid point's K_lin came from (model_cv uses it)
        pt = points[i]
        if pt.kind == "nominal" and pt.parameter is not None:
            A, B = linearize(build_plant(config, ModelError(**{pt.parameter: pt.value})))
        else:
            A, B = A_true, B_true
        lin_A.append(A)
        lin_B.append(B)
    lin_A.append(A_true)
    lin_B.append(B_true)
    shared = LocalModel(A=np.repeat(model.A, S, axis=0), B=np.repeat(model.B, S, axis=0),
                        radii=model.radii, gamma=np.repeat(model.gamma, S, axis=0))
    problem = Problem(lambda ids: plant, Q, R, np.repeat(tk.x0[None, None], S, axis=0),
                      systems, shared, threads=config.threads, verdict=config.verdict,
                      linear_model=(np.stack(lin_A), np.stack(lin_B)))
    rngs = [run_generator(config.seed, "hybrid", j) for _ in searched for j in range(runs)]
    rngs += [run_generator(config.seed, "model_free", j) for j in range(runs)]
    result = policy_search(problem, K0, search_for(config.search, plant), rngs, progress)
    offset = np.array([points[p].id_samples if p >= 0 else 0 for p in run_point])
    if offset.any():
        result = dataclasses.replace(result, samples=result.samples + offset[:, None])
    t_end = time.perf_counter()
    return MismatchResult(config=config, plant=plant.describe(), k_fd=k_fd, c_fd=c_fd,
                          optimum=optimum, points=points, scan=scan, run_point=run_point,
                          search=result, init_draws=draws,
                          wall_time={"reference_s": t_ref - t0, "search_s": t_end - t_ref,
                                     "total_s": t_end - t0})


def _stats(res: MismatchResult, sel: np.ndarray) -> dict:
    sr, c_star = res.search, res.optimum.cost
    gap = (sr.cost[sel, -1] - c_star) / c_star
    gap = np.where(sr.stabilised[sel], gap, np.inf)
    return {"runs": int(sel.sum()), "stabilised_rate": float(sr.stabilised[sel].mean()),
            "gap_to_k_star_median": quantile(gap, 0.5),
            "samples_median": quantile(sr.samples[sel, -1].astype(float), 0.5)}


def limits(factors: np.ndarray, outcomes: np.ndarray) -> dict:
    """The factors nearest 1 on either side at which ``K_lin`` stops stabilising
    (``None``: it stabilises over the whole scanned side)."""
    bad = ~np.isin(outcomes, ["converged", "slow"])
    below = factors[(factors < 1) & bad]
    above = factors[(factors > 1) & bad]
    return {"below": float(below.max()) if below.size else None,
            "above": float(above.min()) if above.size else None}


def summary(res: MismatchResult) -> dict:
    """The ``summary.json`` object."""
    cfg = res.config
    points = []
    for i, pt in enumerate(res.points):
        entry = {"kind": pt.kind, "parameter": pt.parameter, "value": pt.value,
                 "k_lin": pt.k_lin, "c_lin": pt.c_lin, "k_lin_outcome": pt.outcome,
                 "identification_samples": pt.id_samples}
        sel = res.run_point == i
        entry["hybrid"] = _stats(res, sel) if sel.any() else {
            "runs": 0, "stabilised_rate": 0.0, "gap_to_k_star_median": None,
            "samples_median": None}
        points.append(entry)
    return {
        "experiment": "mismatch", "plant": Path(cfg.model).name if cfg.model else cfg.plant,
        "preset": cfg.preset,
        "runs": cfg.runs, "seed": cfg.seed, "c_lin_fd": res.c_fd, "c_star": res.optimum.cost,
        "k_fd": res.k_fd, "k_star": res.optimum.K, "points": points,
        "model_free": _stats(res, res.run_point == -1),
        "model_free_init_draws": res.init_draws,
        "k_lin_limits": {p: {**limits(*res.scan[p]), "scan": res.scan[p][0],
                             "outcomes": list(res.scan[p][1])} for p in res.scan},
    }


SPEC = Experiment(
    name="mismatch",
    smoke={"plant": "cartpole-analytic", "runs": 1, "search": {"M": 1}, "init_batch": 512,
           "parameters": ["pole_mass"], "factors": [0.8], "sysid_samples": [30],
           "scan": [0.5, 1.0, 2.0]},
    config_type=MismatchConfig, presets=CONFIG_PRESETS, run=run_mismatch, summarise=summary,
    out_name=lambda c: f"mismatch-{plant_name(c)}-{identifier(c.preset, 'preset')}",
    iterations=iterations, shortcuts=(*PLANT_SHORTCUTS, *SEARCH_SHORTCUTS),
    plant_settings=plant_settings, notices=plant_notices, preflight=plant_preflight)
