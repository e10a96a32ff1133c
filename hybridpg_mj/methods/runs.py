"""Runs of one method on one problem, evaluated the same way for every method.

:func:`protocol_runs` runs a method of the protocol (:mod:`hybridpg_mj.methods.protocol`)
on every run of a problem, their rollouts batched (:func:`~hybridpg_mj.methods.lockstep.
run_lockstep`), and judges the gains the runs reported with the verdict, uncounted:
at most one report per ``every`` samples (the last in each window), the start and the
final gain always.  :func:`batched_runs` takes a vectorised method's (the policy search's)
own per-iteration verdicts.  Either gives :class:`Runs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridpg_mj.methods.lockstep import run_lockstep
from hybridpg_mj.methods.protocol import BudgetExhausted, MethodError, MethodSpec, Oracle
from hybridpg_mj.search import Problem, SearchConfig

ERROR = "error"
"""The outcome of a run whose method broke the protocol (the message is in ``error``)."""


@dataclass(frozen=True)
class Runs:
    """The runs of one (task, method): ``r`` runs, ordered by start, seed, run."""

    method: str
    start: np.ndarray
    """``(r,)`` str start of each run."""
    seed: np.ndarray
    run: np.ndarray
    samples: list[np.ndarray]
    """Per run, ``(k,)`` samples at each judged report (the first is the start, 0)."""
    cost: list[np.ndarray]
    """Per run, ``(k,)`` C(K) of each judged report (``inf``: not a controller)."""
    K_final: np.ndarray
    """``(r, p, n)`` the final gains."""
    outcome: np.ndarray
    """``(r,)`` verdict on the final gain, or ``"error"``."""
    used: np.ndarray
    """``(r,)`` samples the run received."""
    error: list[str]
    """``(r,)`` what broke the protocol, or ''."""

    @property
    def final_cost(self) -> np.ndarray:
        return np.array([c[-1] if o != ERROR else np.inf
                         for c, o in zip(self.cost, self.outcome, strict=True)])

    @property
    def stabilised(self) -> np.ndarray:
        return np.isin(self.outcome, ("converged", "slow"))


def batched_runs(spec: MethodSpec, problem: Problem, K0: np.ndarray, budget: int,
                 settings: SearchConfig, rngs) -> Runs:
    """A vectorised method (the policy search): its own per-iteration verdicts."""
    sr = spec.batched(problem, K0, budget, settings, rngs, None)
    r = len(K0)
    return Runs(method=spec.name, start=np.array([]), seed=np.array([]), run=np.array([]),
                samples=[sr.samples[i] for i in range(r)], cost=[sr.cost[i] for i in range(r)],
                K_final=sr.K[:, -1], outcome=sr.outcome[:, -1].astype(object),
                used=sr.samples[:, -1], error=[""] * r)


def protocol_runs(spec: MethodSpec, problem: Problem, K0: np.ndarray, budget: int,
                  every: int, settings: Any, rngs, T: int, task: str) -> Runs:
    """Every run of a protocol method, their rollouts batched (:func:`run_lockstep`) or,
    for a method that steps the environment, one after another; then the verdict on the
    reports, one batch."""
    r, p, n = K0.shape
    reports: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(r)]
    oracles: list[Oracle | None] = [None] * r

    def job(i: int):
        def go(evaluate):
            oracle = Oracle(evaluate, lambda k: problem.sample_x0(i, rngs[i], k), p, n, T,
                            budget, env_factory=lambda o: counted_env(task, T, o))
            oracles[i] = oracle
            reports[i].append((0, K0[i].copy()))

            def report(K):
                reports[i].append((oracle.used, checked(K, p, n)))

            final = spec.solve(oracle, K0[i].copy(), settings, rngs[i], report)
            reports[i].append((oracle.used, checked(final, p, n)))
            return oracle.used
        return go

    def engine(K: np.ndarray, x0: np.ndarray) -> np.ndarray:
        return problem.rollouts(np.zeros(len(K), dtype=int), K, x0, T).truncated

    if spec.uses_env:
        done = []
        for i in range(r):
            try:
                done.append((job(i)(engine), None))
            except Exception as err:  # noqa: BLE001  (the run fails, the others go on)
                done.append((None, err))
    else:
        done = run_lockstep(engine, [job(i) for i in range(r)])
    errors = [_message(err) for _, err in done]
    return judge_reports(spec.name, problem, reports, oracles, errors, every, budget)


def checked(K: Any, p: int, n: int) -> np.ndarray:
    """A reported gain as ``(p, n)`` floats, or :class:`MethodError`."""
    K = np.asarray(K, dtype=float)
    if K.shape != (p, n):
        raise MethodError(f"reported a gain of shape {K.shape}, not ({p}, {n})")
    if not np.all(np.isfinite(K)):
        raise MethodError("reported a gain that is not finite")
    return K.copy()


def _message(err: BaseException | None) -> str:
    if err is None or isinstance(err, BudgetExhausted):
        return ""
    if isinstance(err, KeyboardInterrupt | SystemExit):
        raise err
    return f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]


def judge_reports(name: str, problem: Problem, reports, oracles, errors, every: int,
                  budget: int) -> Runs:
    """Thin each run's reports to the last in every ``every``-sample window (and the final
    one), judge the distinct gains in one batch, and build the runs' curves."""
    kept = []
    for rep in reports:
        last: dict[int, tuple[int, np.ndarray]] = {}
        for s, K in rep:
            last[-1 if s == 0 else (s - 1) // every] = (s, K)  # the start is its own window
        items = [last[w] for w in sorted(last)]
        if rep and items[-1][0] != rep[-1][0]:
            items.append(rep[-1])
        kept.append(items)
    gains, where = [], {}
    for items in kept:
        for _, K in items:
            key = K.tobytes()
            if key not in where:
                where[key] = len(gains)
                gains.append(K)
    j = problem.judge(np.zeros(len(gains), dtype=int), np.stack(gains)) if gains else None
    samples, cost, finals, outcome = [], [], [], []
    for items, err in zip(kept, errors, strict=True):
        idx = [where[K.tobytes()] for _, K in items]
        samples.append(np.array([s for s, _ in items], dtype=np.int64))
        cost.append(np.asarray(j.cost)[idx])
        finals.append(items[-1][1])
        outcome.append(ERROR if err else str(j.outcome[idx[-1]]))
    used = np.array([o.used if o is not None else 0 for o in oracles], dtype=np.int64)
    if np.any(used > budget):  # the oracle refuses more; a safeguard on the accounting
        raise AssertionError(f"{name}: a run used {used.max()} samples of {budget}")
    return Runs(method=name, start=np.array([]), seed=np.array([]), run=np.array([]),
                samples=samples, cost=cost, K_final=np.stack(finals),
                outcome=np.array(outcome, dtype=object), used=used, error=list(errors))


def counted_env(task: str, T: int, oracle: Oracle):
    """The task's Gymnasium environment with every step charged to ``oracle``."""
    import gymnasium as gym

    from hybridpg_mj.envs import TaskEnv

    class Counted(gym.Wrapper):
        def step(self, action):
            oracle.charge(1)
            return self.env.step(action)

    return Counted(TaskEnv(task, horizon=T))
