"""Batched closed-loop rollouts: the cost of ``u = -K x`` over a finite horizon.

This is the hot path.  :class:`ClosedLoop` holds ``b`` closed loops at once: the plant's
simulator advances all of them (MuJoCo: in C, across threads), and the feedback, the
cost and the divergence test are computed for the whole batch in numpy between steps.
It can be advanced in chunks (the verdict in :mod:`hybridpg_mj.verdict` extends the
horizon of the loops it has not decided yet) and only on chosen rows.

The cost is Algorithm 2's ``Σ_{t=0}^{T} (x_tᵀ Q x_t + u_tᵀ R u_t)`` with ``u_t = -K x_t``:
``T + 1`` terms and ``T`` transitions (the samples a rollout costs).  A plant with
``input_limits`` (a saturating actuator) gets ``u_t`` clipped to them, and the cost and
the recorded inputs are those of the clipped, applied input.

A loop has *diverged* when a state leaves ``|x_t,i| ≤ bound · max(1, ‖x_0‖_∞)`` or is not
finite, or when the simulator faulted (MuJoCo resets a simulation whose accelerations
blow up, which would otherwise turn a divergence into a finite cost).  A diverged system
is parked at the origin and no longer stepped, so it cannot blow up the simulator.

:func:`evaluate` is one finite-horizon rollout with the *fixed-window rule*
:class:`Criterion` (``‖x_T‖ ≤ converge_rtol · ‖x_0‖``): the search samples its
``truncated`` sum, and the sensitivity tables compare the verdict with this rule.
Whether a gain is a controller is decided by :func:`hybridpg_mj.verdict.judge`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridpg_mj.plants import Plant


@dataclass(frozen=True)
class Criterion:
    """The fixed-window rule: stabilised iff bounded and ``‖x_T‖ ≤ converge_rtol ‖x_0‖``."""

    converge_rtol: float = 1e-3
    """``‖x_T‖ ≤ converge_rtol · ‖x_0‖`` is required."""
    bound: float = 1e4
    """A rollout with ``|x_t,i| > bound · max(1, ‖x_0‖_∞)`` has diverged."""


@dataclass(frozen=True)
class RolloutResult:
    """Costs ``(b,)`` (``+inf`` when not stabilised) and outcome flags ``(b,)``."""

    costs: np.ndarray
    stabilised: np.ndarray
    truncated: np.ndarray
    """``(b,)`` the plain sum over t = 0..T (Algorithm 2's Ĉ): finite unless diverged."""
    diverged: np.ndarray
    """Left the bound, went non-finite or faulted in the simulator (a subset of ~stabilised)."""
    samples: int
    """State transitions received from the plant: ``b · T``."""
    X: np.ndarray | None = None
    """``(b, T + 1, n)`` states, when trajectories were asked for."""
    U: np.ndarray | None = None
    """``(b, T + 1, p)`` inputs, when trajectories were asked for."""


def _batch_inputs(
    plant: Plant, K: np.ndarray, x0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    K = np.asarray(K, dtype=float)
    if K.ndim == 2:
        K = K[None]
    if K.ndim != 3 or K.shape[1:] != (plant.p, plant.n):
        raise ValueError(f"K must be (b, {plant.p}, {plant.n}), got {K.shape}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape[-1] != plant.n or x0.ndim > 2:
        raise ValueError(f"x0 must be ({plant.n},) or (b, {plant.n}), got {x0.shape}")
    b = max(K.shape[0], x0.shape[0] if x0.ndim == 2 else 1)
    return np.broadcast_to(K, (b, plant.p, plant.n)), np.broadcast_to(x0, (b, plant.n))


def _quad_terms(W: np.ndarray):
    """``f(x, acc)``: add the per-coordinate terms of ``xᵀ W x`` to ``acc: (b, k)``,
    elementwise only."""
    if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
        w = np.diag(W).copy()

        def diagonal(x: np.ndarray, acc: np.ndarray) -> None:
            tmp = x * x
            tmp *= w
            acc += tmp

        return diagonal
    pairs = [(i, j, W[i, j]) for j in range(W.shape[0]) for i in range(W.shape[0]) if W[i, j]]

    def terms(x: np.ndarray, acc: np.ndarray) -> None:
        out = np.zeros_like(x)
        for i, j, w in pairs:
            out[:, j] += x[:, i] * w * x[:, j]
        acc += out

    return terms


class ClosedLoop:
    """``b`` closed loops ``x_{t+1} = F(x_t, -K x_t)`` of one plant, advanced in chunks.

    ``K: (b, p, n)`` (or ``(p, n)``), ``x0: (b, n)`` or ``(n,)``.  Everything per system is
    elementwise (no BLAS, no reductions across a row), so a system's numbers do not depend
    on the batch it is in: batched == one-by-one, exactly.
    """

    def __init__(self, plant: Plant, K: np.ndarray, x0: np.ndarray, Q: np.ndarray,
                 R: np.ndarray, *, threads: int | None = None, bound: float = 1e4):
        K, X0 = _batch_inputs(plant, K, x0)
        self.b, self.n, self.p = K.shape[0], plant.n, plant.p
        self.x0 = np.array(X0)
        self.sim = plant.simulator(self.b, threads)
        self.sim.set_state(X0)
        self._bound = bound * np.maximum(1.0, np.abs(X0).max(axis=1))
        self._q, self._r = _quad_terms(np.asarray(Q, float)), _quad_terms(np.asarray(R, float))
        self._cols = [np.ascontiguousarray(K[:, :, j]) for j in range(self.n)]  # (b, p) each
        self.x = np.array(X0)
        """``(b, n)`` current state (zero for parked systems)."""
        self.t = np.zeros(self.b, dtype=np.int64)
        """``(b,)`` transitions simulated so far, per system."""
        self.alive = np.ones(self.b, dtype=bool)
        self._limits = plant.input_limits  # u is clipped to the applied input's box
        self._acc_x = np.zeros((self.b, self.n))  # Σ_t x_t ⊙ (Q x_t), summed over columns later
        self._acc_u = np.zeros((self.b, self.p))

    @property
    def cost(self) -> np.ndarray:
        """``(b,)`` the sum of the stage costs accumulated so far."""
        return self._acc_x.sum(axis=1) + self._acc_u.sum(axis=1)

    @property
    def diverged(self) -> np.ndarray:
        """``(b,)`` left the bound, went non-finite, or the simulator faulted."""
        return ~self.alive | self.sim.faulted()

    def run(self, steps: int, rows: np.ndarray | None = None, *, accumulate: bool = True,
            final_term: bool = True, trajectories: bool = False):
        """Advance the systems ``rows`` (bool ``(b,)``, default all) by ``steps`` transitions.

        With ``accumulate`` the stage costs of ``x_t, u_t`` before each transition are
        added (and those of the last state if ``final_term``).  Returns ``(X, U)``,
        ``(b, steps + 1, ·)`` trajectories of all rows, when ``trajectories``.
        """
        b, n, p = self.b, self.n, self.p
        chosen = np.ones(b, dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
        alive, sim, cols, x = self.alive, self.sim, self._cols, self.x
        live = np.flatnonzero(alive & chosen)
        everyone = live.size == b
        bound_min = self._bound[live].min() if live.size else np.inf
        u = np.empty((b, p))
        X_all = np.zeros((b, steps + 1, n)) if trajectories else None
        U_all = np.zeros((b, steps + 1, p)) if trajectories else None
        with np.errstate(over="ignore", invalid="ignore"):
            for t in range(steps + 1):
                np.multiply(cols[0], x[:, :1], out=u)
                for j in range(1, n):
                    u += cols[j] * x[:, j : j + 1]
                np.negative(u, out=u)
                if self._limits is not None:
                    np.clip(u, self._limits[0], self._limits[1], out=u)
                if not everyone:
                    u[~alive] = 0.0  # a diverged system is parked at the origin with u = 0
                if accumulate and (t < steps or final_term):
                    if everyone:
                        self._q(x, self._acc_x)
                        self._r(u, self._acc_u)
                    else:
                        acc_x, acc_u = self._acc_x[live], self._acc_u[live]
                        self._q(x[live], acc_x)
                        self._r(u[live], acc_u)
                        self._acc_x[live], self._acc_u[live] = acc_x, acc_u
                if trajectories:
                    X_all[:, t], U_all[:, t] = x, u
                if t == steps:
                    break
                if live.size == 0:  # nothing left to simulate
                    if trajectories:
                        X_all[:, t + 1 :], U_all[:, t + 1 :] = x[:, None], u[:, None]
                    break
                sim.step(u, None if everyone else live)
                self.t[live] += 1
                x = sim.state()
                if not np.abs(x[live] if not everyone else x).max() <= bound_min:
                    ok = np.abs(x).max(axis=1) <= self._bound  # False for NaN and a blow-up
                    sim.park(np.flatnonzero(alive & ~ok))
                    alive &= ok
                    x[~alive] = 0.0
                    live = np.flatnonzero(alive & chosen)
                    everyone = live.size == b
                    bound_min = self._bound[live].min() if live.size else np.inf
        self.x = x
        return (X_all, U_all) if trajectories else None


def evaluate(
    plant: Plant,
    K: np.ndarray,
    x0: np.ndarray,
    T: int,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    threads: int | None = None,
    trajectories: bool = False,
    criterion: Criterion = Criterion(),
) -> RolloutResult:
    """Closed-loop cost of ``b`` gains, ``K: (b, p, n)`` from ``x0: (b, n)`` or ``(n,)``,
    judged by the fixed-window rule ``criterion``.

    Memory is ``O(b)`` unless ``trajectories`` is set, then ``O(b T)``.
    """
    if T < 1:
        raise ValueError(f"T must be >= 1, got {T}")
    loop = ClosedLoop(plant, K, x0, Q, R, threads=threads, bound=criterion.bound)
    traj = loop.run(T, trajectories=trajectories)
    with np.errstate(over="ignore", invalid="ignore"):
        cost = loop.cost
        diverged = loop.diverged
        converged = (np.linalg.norm(loop.x, axis=1)
                     <= criterion.converge_rtol * np.linalg.norm(loop.x0, axis=1))
    stabilised = ~diverged & converged & np.isfinite(cost)
    X, U = traj if trajectories else (None, None)
    return RolloutResult(
        costs=np.where(stabilised, cost, np.inf),
        stabilised=stabilised,
        truncated=np.where(diverged, np.inf, cost),
        diverged=diverged,
        samples=loop.b * T,
        X=X,
        U=U,
    )
