"""A batch of control problems for the policy search: plant, weights, initial states.

Each *run* of an experiment solves one *system*: a plant with cost weights ``Q, R`` and
an initial distribution uniform over a finite support of states (a Dirac in the
pendulum experiment, two states in the synthetic one).  All runs of an experiment are
advanced together, so the rollout engine sees one batch of ``runs × directions`` gains.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridpg_mj.plants import Plant
from hybridpg_mj.rollout import Advance, ClosedLoop, Criterion, Job, RolloutResult, drive, evaluate
from hybridpg_mj.verdict import Judgement, LocalModel, VerdictConfig, judge_job, worst


@dataclass(frozen=True)
class Draws:
    """A batch of rollouts' draws: ``x0: (k, n)`` and their noise (None: noise-free)."""

    x0: np.ndarray
    sensor: np.ndarray | None
    process: np.ndarray | None

    @property
    def noise(self) -> tuple | None:
        return None if self.sensor is None and self.process is None else \
            (self.sensor, self.process)


@dataclass(frozen=True)
class Problem:
    """Runs over systems that share ``n``, ``p``, ``Q`` and ``R``.

    Attributes:
      plant_for: ``system ids (b,) -> Plant`` whose row ``i`` is system ``ids[i]``
        (for a single shared plant, a function that ignores its argument).
      Q, R: cost weights ``(n, n)``, ``(p, p)``.
      x0s: ``(S, m, n)`` support of each system's uniform initial distribution.
      systems: ``(runs,)`` the system each run solves.
      model: linearisation and remainder bound of every system (for the verdict).
      threads: threads for the rollout engine (``None``: all cores).
      verdict: how a gain is judged (:mod:`hybridpg_mj.verdict`).
      bound: divergence bound of the search's own rollouts.
      linear_model: ``(A: (S, n, n), B: (S, n, p))``, the linear model of every system the
        search may use (the one ``K_lin`` came from); ``None``: the verdict's
        linearisation ``(model.A, model.B)``.
      initial: ``initial.draw(rng, k) -> (k, n)``, the distribution the rollouts' ``x0`` are
        drawn from (:class:`~hybridpg_mj.conditions.Initial`); ``None``: the
        support ``x0s`` (uniformly).
      sensor, process: standard deviations of the rollouts' noise (the controller sees
        ``x + v``; a random generalised force each step); 0: none.  The verdict is never
        noisy.
      streams: ``(runs,)`` generators of the rollouts' draws (``x0`` and noise: common
        random numbers across methods); ``None``: each run's own generator.
    """

    plant_for: Callable[[np.ndarray], Plant]
    Q: np.ndarray
    R: np.ndarray
    x0s: np.ndarray
    systems: np.ndarray
    model: LocalModel
    threads: int | None = None
    verdict: VerdictConfig = VerdictConfig()
    linear_model: tuple[np.ndarray, np.ndarray] | None = None
    initial: Any = None
    sensor: float = 0.0
    process: float = 0.0
    streams: Sequence[np.random.Generator] | None = None

    @classmethod
    def shared(
        cls, plant: Plant, Q: np.ndarray, R: np.ndarray, x0s: np.ndarray, runs: int,
        model: LocalModel, **kw
    ) -> Problem:
        """``runs`` runs of one plant from the support ``x0s: (m, n)`` (or ``(n,)``)."""
        x0s = np.atleast_2d(np.asarray(x0s, dtype=float))[None]
        return cls(lambda ids: plant, np.asarray(Q, float), np.asarray(R, float), x0s,
                   np.zeros(runs, dtype=int), model, **kw)

    @property
    def runs(self) -> int:
        return len(self.systems)

    def sample_x0(self, run: int, rng: np.random.Generator, k: int) -> np.ndarray:
        """``k`` initial states ``(k, n)`` of run ``run``: from ``initial`` if set, else
        uniformly from its support."""
        if self.initial is not None:
            return self.initial.draw(rng, k)
        support = self.x0s[self.systems[run]]
        if len(support) == 1:
            return np.repeat(support, k, axis=0)
        return support[rng.integers(len(support), size=k)]

    @property
    def noisy(self) -> bool:
        return self.sensor > 0 or self.process > 0

    def draws(self, run: int, rng: np.random.Generator, k: int, T: int) -> Draws:
        """``k`` rollouts' draws of run ``run``, one rollout after another from its stream
        (``streams[run]`` if set, else ``rng``): its ``x0``, then its sensor noise ``(T + 1,
        n)``, then its process noise ``(T, dofs)``; so the ``j``-th rollout of a run sees the
        same draws whatever the method asked before it in one batch or many."""
        rng = self.streams[run] if self.streams is not None else rng
        if not self.noisy:
            return Draws(self.sample_x0(run, rng, k), None, None)
        n = self.x0s.shape[2]
        dofs = n // 2
        x0 = np.empty((k, n))
        sensor = np.zeros((k, T + 1, n)) if self.sensor > 0 else None
        process = np.zeros((k, T, dofs)) if self.process > 0 else None
        for j in range(k):
            x0[j] = self.sample_x0(run, rng, 1)[0]
            if sensor is not None:
                sensor[j] = self.sensor * rng.standard_normal((T + 1, n))
            if process is not None:
                process[j] = self.process * rng.standard_normal((T, dofs))
        return Draws(x0, sensor, process)

    def rollouts_job(self, loop: ClosedLoop, rows: np.ndarray, K: np.ndarray, x0: np.ndarray,
                     T: int, noise: tuple | None = None) -> Job:
        """:meth:`rollouts`' sampled costs ``Ĉ`` (``RolloutResult.truncated``, ``(b,)``) as a
        job on ``rows: (b,)`` of a shared loop; the same numbers.  ``noise``: ``(sensor,
        process)`` arrays of the rows (:meth:`draws`)."""
        loop.load(rows, K, x0, noise=noise)
        yield Advance(rows, T)
        with np.errstate(over="ignore", invalid="ignore"):
            truncated = np.where(loop.diverged[rows], np.inf, loop.cost_of(rows))
        loop.release(rows)
        return truncated

    def rollouts(self, runs: np.ndarray, K: np.ndarray, x0: np.ndarray, T: int,
                 noise: tuple | None = None) -> RolloutResult:
        """Rollouts of gains ``K: (b, p, n)`` of runs ``runs: (b,)`` from ``x0: (b, n)``
        (``noise``: their ``(sensor, process)`` draws)."""
        return evaluate(self.plant_for(self.systems[runs]), K, x0, T, self.Q, self.R,
                        threads=self.threads, criterion=Criterion(bound=self.verdict.bound),
                        noise=noise)

    def judge(self, runs: np.ndarray, K: np.ndarray) -> Judgement:
        """The verdict on gains ``K: (b, p, n)`` of runs ``runs: (b,)`` over the whole support.

        Per gain: the worst outcome over the support's states, ``C(K) = E_{x0~D}`` of the
        cost (``inf`` if any state fails), the smallest ρ, the longest time to decide, and
        the transitions simulated (summed).
        """
        runs = np.asarray(runs, dtype=int)
        m, n = self.x0s.shape[1], self.x0s.shape[2]
        x0 = self.x0s[self.systems[runs]].reshape(-1, n)
        loop = ClosedLoop(self.plant_for(self.systems[np.repeat(runs, m)]),
                          np.repeat(K, m, axis=0), x0, self.Q, self.R, threads=self.threads,
                          bound=self.verdict.bound)
        return drive(loop, self.judge_job(loop, np.arange(loop.b), runs, K, loaded=True))

    def judge_job(self, loop: ClosedLoop, rows: np.ndarray, runs: np.ndarray, K: np.ndarray,
                  *, loaded: bool = False) -> Job:
        """:meth:`judge` as a job on ``rows`` (``len(runs) · m`` of them, ``m`` the support's
        size) of a shared loop whose row ``rows[k]`` is system ``systems[runs[k // m]]``."""
        runs = np.asarray(runs, dtype=int)
        m, n = self.x0s.shape[1], self.x0s.shape[2]
        x0 = self.x0s[self.systems[runs]].reshape(-1, n)
        systems = self.systems[np.repeat(runs, m)]
        j = yield from judge_job(loop, rows, self.model, systems, np.repeat(K, m, axis=0),
                                 self.verdict, x0, loaded=loaded)
        return Judgement(outcome=worst(j.outcome.reshape(-1, m)),
                         cost=j.cost.reshape(-1, m).mean(axis=1),
                         truncated=j.truncated.reshape(-1, m).mean(axis=1),
                         rho=j.rho.reshape(-1, m)[:, 0],
                         decided_s=j.decided_s.reshape(-1, m).max(axis=1),
                         samples=j.samples.reshape(-1, m).sum(axis=1),
                         ratio=j.ratio.reshape(-1, m).max(axis=1))

    def exact_cost(self, runs: np.ndarray, K: np.ndarray) -> np.ndarray:
        """``C(K) = E_{x0~D} cost`` over the verdict's horizon, ``(b,)``; ``inf`` if it fails."""
        return self.judge(runs, K).cost
