"""Batched closed-loop rollouts: the cost of ``u = -K x`` and whether it stabilises.

This is the hot path.  ``evaluate`` runs ``b`` closed loops at once: the plant's
simulator advances all of them (MuJoCo: in C, across threads), and the feedback, the
cost and the divergence test are computed for the whole batch in numpy between steps.

The cost is Algorithm 2's ``Σ_{t=0}^{T} (x_tᵀ Q x_t + u_tᵀ R u_t)`` with ``u_t = -K x_t``:
``T + 1`` terms and ``T`` transitions (the samples a rollout costs).

A gain is *stabilising* from ``x_0`` when all three hold:

1. bounded: every ``|x_t,i| ≤ bound · max(1, ‖x_0‖_∞)`` and finite, for t ≤ T;
2. the simulator never faulted (MuJoCo resets a simulation whose accelerations blow up,
   which would otherwise turn a divergence into a finite cost);
3. converged: ``‖x_T‖ ≤ converge_rtol · ‖x_0‖``.

A gain that is not stabilising has cost ``+inf``.  A pendulum that falls and keeps
swinging below the cart is bounded but fails (3).  ``truncated`` is the plain sum that
Algorithm 2 observes (``+inf`` only where (1) or (2) failed): the search samples it,
while ``costs`` is the cost of a gain judged as a controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridpg_mj.plants import Plant


@dataclass(frozen=True)
class Criterion:
    """When a closed-loop rollout counts as stabilised (see the module docstring)."""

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
    """Closed-loop cost of ``b`` gains, ``K: (b, p, n)`` from ``x0: (b, n)`` or ``(n,)``.

    Memory is ``O(b)`` unless ``trajectories`` is set, then ``O(b T)``.
    """
    K, X0 = _batch_inputs(plant, K, x0)
    b, n, p = K.shape[0], plant.n, plant.p
    if T < 1:
        raise ValueError(f"T must be >= 1, got {T}")
    Q, R = np.asarray(Q, dtype=float), np.asarray(R, dtype=float)
    sim = plant.simulator(b, threads)
    sim.set_state(X0)
    bound = criterion.bound * np.maximum(1.0, np.abs(X0).max(axis=1))
    bound_min = bound.min()
    q_terms, r_terms = _quad_terms(Q), _quad_terms(R)

    # Everything per system is elementwise (no BLAS, no reductions across a row), so a
    # system's numbers do not depend on the batch it is in: batched == one-by-one, exactly.
    cols = [np.ascontiguousarray(K[:, :, j]) for j in range(n)]  # (b, p) each
    x = np.array(X0)
    u = np.empty((b, p))
    acc_x = np.zeros((b, n))  # running Σ_t x_t ⊙ (Q x_t), summed over columns at the end
    acc_u = np.zeros((b, p))
    alive = np.ones(b, dtype=bool)
    all_alive = True
    live = np.arange(b)
    X_all = np.empty((b, T + 1, n)) if trajectories else None
    U_all = np.empty((b, T + 1, p)) if trajectories else None
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(T + 1):
            np.multiply(cols[0], x[:, :1], out=u)
            for j in range(1, n):
                u += cols[j] * x[:, j : j + 1]
            np.negative(u, out=u)
            if not all_alive:
                u[~alive] = 0.0  # a diverged system is parked at the origin with u = 0
            q_terms(x, acc_x)
            r_terms(u, acc_u)
            if trajectories:
                X_all[:, t], U_all[:, t] = x, u
            if t == T:
                break
            if all_alive:
                sim.step(u)
            elif live.size == 0:  # every system diverged: nothing left to simulate
                if trajectories:
                    X_all[:, t + 1 :], U_all[:, t + 1 :] = 0.0, 0.0
                break
            else:
                sim.step(u, live)  # the parked systems stay at the origin
            x = sim.state()
            if not np.abs(x).max() <= bound_min:  # slow path only when something is off
                ok = np.abs(x).max(axis=1) <= bound  # False for NaN as well as a blow-up
                sim.park(np.flatnonzero(alive & ~ok))
                alive &= ok
                all_alive = bool(alive.all())
                live = np.flatnonzero(alive)
                x[~alive] = 0.0

        cost = acc_x.sum(axis=1) + acc_u.sum(axis=1)
        diverged = ~alive | sim.faulted()
        x_norm = np.linalg.norm(x, axis=1)
        converged = x_norm <= criterion.converge_rtol * np.linalg.norm(X0, axis=1)
    stabilised = ~diverged & converged & np.isfinite(cost)
    return RolloutResult(
        costs=np.where(stabilised, cost, np.inf),
        stabilised=stabilised,
        truncated=np.where(diverged, np.inf, cost),
        diverged=diverged,
        samples=b * T,
        X=X_all,
        U=U_all,
    )
