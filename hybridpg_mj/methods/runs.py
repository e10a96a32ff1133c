"""Runs of one method on one problem, evaluated the same way for every method.

:func:`protocol_runs` runs a method of the protocol (:mod:`hybridpg_mj.methods.protocol`)
on every run of a problem, their rollouts batched (:func:`~hybridpg_mj.methods.lockstep.
run_lockstep`; a plug-in's runs in worker processes, :mod:`~hybridpg_mj.methods.isolate`),
and judges every gain the runs reported with the verdict, uncounted.  :func:`batched_runs`
takes a vectorised method's (the policy search's) own per-iteration verdicts.  Either gives
:class:`Runs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridpg_mj.methods.isolate import Limits, isolated_runs
from hybridpg_mj.methods.lockstep import run_lockstep
from hybridpg_mj.methods.protocol import (
    BudgetExhausted,
    MethodSpec,
    Oracle,
    checked,
)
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
                  settings: Any, rngs, T: int, task: str, x0_rngs,
                  target: str | None = None, limits: Limits = Limits(),
                  condition=None) -> Runs:
    """Every run of a protocol method, then the verdict on every gain it reported.

    Each run's ``k``-th rollout starts from the ``k``-th draw of its own stream ``x0_rngs[i]``
    (the same for every method: common random numbers), whatever the method draws from its
    own generator ``rngs[i]``.  A plug-in (``target``, its ``"module:attr"``) runs in worker
    processes (:mod:`~hybridpg_mj.methods.isolate`); a built-in in threads of this process
    whose rollouts are batched (:func:`run_lockstep`), or one after another for a method
    that steps the environment (the task's environment under ``condition``, a
    :class:`~hybridpg_mj.conditions.ConditionConfig`, seeded from the run's
    stream).  The samples of a run are counted here, at the engine."""
    r, p, n = K0.shape
    served = np.zeros(r, dtype=np.int64)

    def rollouts(K: np.ndarray, runs: list[int]) -> np.ndarray:
        """Sampled costs of gains ``K`` of runs ``runs``: each its run's next draws of
        ``x0`` and noise (:meth:`~hybridpg_mj.search.problem.Problem.draws`), in order."""
        draws = [problem.draws(i, x0_rngs[i], 1, T) for i in runs]
        x0 = np.concatenate([d.x0 for d in draws])
        noise = None
        if problem.noisy:
            noise = tuple(None if getattr(draws[0], f) is None else
                          np.concatenate([getattr(d, f) for d in draws])
                          for f in ("sensor", "process"))
        np.add.at(served, np.asarray(runs, dtype=np.int64), T)
        return problem.rollouts(np.zeros(len(K), dtype=int), K, x0, T, noise).truncated

    if target is not None:
        reports, _, errors = isolated_runs(target, settings, K0, rngs, p, n, T, budget,
                                           rollouts, limits)
        return judge_reports(spec.name, problem, reports, served, errors, budget)
    reports: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(r)]

    def job(i: int):
        def go(evaluate):
            oracle = Oracle(lambda K, _x0: evaluate(K, [i] * len(K)), lambda k: None,
                            p, n, T, budget,
                            env_factory=lambda o: counted_env(task, T, o, condition,
                                                              x0_rngs[i]))
            reports[i].append((0, K0[i].copy()))

            def report(K):
                reports[i].append((oracle.used, checked(K, p, n)))

            final = spec.solve(oracle, K0[i].copy(), settings, rngs[i], report)
            reports[i].append((oracle.used, checked(final, p, n)))
            return oracle.used
        return go

    if spec.uses_env:
        done = []
        for i in range(r):
            try:
                done.append((job(i)(rollouts), None))
            except Exception as err:  # noqa: BLE001  (the run fails, the others go on)
                done.append((None, err))
            served[i] = max(served[i], done[-1][0] or 0)  # env steps, counted by the env
    else:
        done = run_lockstep(lambda K, owners: rollouts(K, owners),
                            [job(i) for i in range(r)], owners=True)
    errors = [_message(err) for _, err in done]
    return judge_reports(spec.name, problem, reports, served, errors, budget)


def _message(err: BaseException | None) -> str:
    if err is None or isinstance(err, BudgetExhausted):
        return ""
    if isinstance(err, KeyboardInterrupt | SystemExit):
        raise err
    return f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]


def judge_reports(name: str, problem: Problem, reports, used, errors, budget: int) -> Runs:
    """Judge every distinct gain the runs reported (each once, in one batch) and build the
    runs' curves: every report, at the samples it was made (so samples to a target are the
    first report that reaches it, exactly)."""
    gains, where = [], {}
    for rep in reports:
        for _, K in rep:
            key = K.tobytes()
            if key not in where:
                where[key] = len(gains)
                gains.append(K)
    j = problem.judge(np.zeros(len(gains), dtype=int), np.stack(gains)) if gains else None
    samples, cost, finals, outcome = [], [], [], []
    for rep, err in zip(reports, errors, strict=True):
        idx = [where[K.tobytes()] for _, K in rep]
        samples.append(np.array([s for s, _ in rep], dtype=np.int64))
        cost.append(np.asarray(j.cost)[idx])
        finals.append(rep[-1][1])
        outcome.append(ERROR if err else str(j.outcome[idx[-1]]))
    used = np.asarray(used, dtype=np.int64)
    if np.any(used > budget):  # the engine refuses more; a safeguard on the accounting
        raise AssertionError(f"{name}: a run used {used.max()} samples of {budget}")
    return Runs(method=name, start=np.array([]), seed=np.array([]), run=np.array([]),
                samples=samples, cost=cost, K_final=np.stack(finals),
                outcome=np.array(outcome, dtype=object), used=used, error=list(errors))


def counted_env(task: str, T: int, oracle: Oracle, condition=None,
                stream: np.random.Generator | None = None):
    """The task's Gymnasium environment under ``condition`` with every step charged to
    ``oracle``, its generator seeded from ``stream`` (a learner's later ``reset()``
    without a seed keeps it)."""
    import gymnasium as gym

    from hybridpg_mj.envs import TaskEnv

    class Counted(gym.Wrapper):
        def step(self, action):
            oracle.charge(1)
            return self.env.step(action)

    env = Counted(TaskEnv(task, horizon=T, condition=condition))
    if stream is not None:
        env.reset(seed=int(stream.integers(2**63)))
    return env
