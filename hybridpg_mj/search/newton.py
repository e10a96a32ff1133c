"""The per-system reference optimum of the synthetic experiments: damped Newton on the
exact cost of every system at once (one batch of rollouts per Newton iteration)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridpg_mj.search.problem import Problem


@dataclass(frozen=True)
class Optima:
    """Per-system reference optima: ``K (S, p, n)``, ``cost (S,)``, gradient norms ``(S,)``,
    Newton iterations used ``(S,)``; ``cost = inf`` where the start was not stabilising."""

    K: np.ndarray
    cost: np.ndarray
    grad_norm: np.ndarray
    iterations: np.ndarray
    hessian_min: np.ndarray
    """``(S,)`` smallest eigenvalue of the last finite-difference Hessian (> 0: a minimum)."""


def reference_optima(problem: Problem, K0: np.ndarray, h: float = 1e-4, gtol: float = 1e-7,
                     max_iter: int = 50) -> Optima:
    """Damped Newton on every system's exact cost ``problem.exact_cost``, all in one batch
    (``problem`` has one run per system).

    Gradient and Hessian by central differences of step ``h`` (``1 + 2d²`` costs per
    system per iteration, ``d = p n``); the step solves ``(H + λ I) s = g`` with ``λ``
    raised until ``H + λ I`` is positive definite and the cost decreases
    (Levenberg–Marquardt).  Deterministic.  ``K0: (S, p, n)``, one start per system.
    """
    S, p, n = K0.shape
    d = p * n
    ids = np.arange(S)
    E = np.eye(d)
    # stencil: 0, ±h e_i, and ±h e_i ± h e_j (i < j)
    offs = [np.zeros(d)] + [s * h * E[i] for i in range(d) for s in (1, -1)]
    pairs = [(i, j) for i in range(d) for j in range(i + 1, d)]
    offs += [h * (si * E[i] + sj * E[j]) for i, j in pairs for si in (1, -1) for sj in (1, -1)]
    offs = np.array(offs)  # (P, d)
    P = len(offs)
    K = K0.reshape(S, d).copy()
    cost = problem.exact_cost(ids, K.reshape(S, p, n))
    lam = np.full(S, 1e-6)
    gnorm = np.full(S, np.inf)
    iters = np.zeros(S, dtype=int)
    hmin = np.full(S, np.nan)
    active = np.isfinite(cost)
    with np.errstate(invalid="ignore", over="ignore"):
        for _ in range(max_iter):
            act = np.flatnonzero(active)
            if act.size == 0:
                break
            pts = K[act, None] + offs[None]  # (a, P, d)
            c = problem.exact_cost(np.repeat(act, P), pts.reshape(-1, p, n)).reshape(len(act), P)
            c0 = c[:, 0]
            cp, cm = c[:, 1:2 * d + 1:2], c[:, 2:2 * d + 1:2]
            g = (cp - cm) / (2 * h)
            H = np.empty((len(act), d, d))
            H[:, range(d), range(d)] = (cp - 2 * c0[:, None] + cm) / h**2
            q = c[:, 2 * d + 1:].reshape(len(act), len(pairs), 4)
            hij = (q[..., 0] - q[..., 1] - q[..., 2] + q[..., 3]) / (4 * h**2)
            for k, (i, j) in enumerate(pairs):
                H[:, i, j] = H[:, j, i] = hij[:, k]
            ok = np.all(np.isfinite(c), axis=1)
            gnorm[act] = np.where(ok, np.linalg.norm(g, axis=1), np.inf)
            done = ok & (gnorm[act] < gtol)
            active[act[done | ~ok]] = False
            sel = ok & ~done
            act, g, H = act[sel], g[sel], H[sel]
            if act.size == 0:
                break
            iters[act] += 1
            # step with λ raised until H + λI is PD and the cost decreases
            trial_done = np.zeros(len(act), dtype=bool)
            for _ in range(30):
                todo = np.flatnonzero(~trial_done)
                if todo.size == 0:
                    break
                w, V = np.linalg.eigh(H[todo])  # (t, d), (t, d, d)
                scale = np.maximum(np.abs(w).max(axis=1), 1e-12)
                lam[act[todo]] = np.maximum(lam[act[todo]], -w.min(axis=1) + 1e-8 * scale)
                inv = 1.0 / (w + lam[act[todo], None])  # > 0: (H + λI)⁻¹ in H's eigenbasis
                step = np.einsum("tij,tj,tkj,tk->ti", V, inv, V, g[todo])
                newK = K[act[todo]] - step
                newc = problem.exact_cost(act[todo], newK.reshape(-1, p, n))
                better = np.isfinite(newc) & (newc < cost[act[todo]])
                acc = todo[better]
                K[act[acc]], cost[act[acc]] = newK[better], newc[better]
                lam[act[acc]] = np.maximum(lam[act[acc]] / 10, 1e-9)
                lam[act[todo[~better]]] *= 10
                trial_done[acc] = True
            stuck = ~trial_done
            active[act[stuck]] = False  # no decrease found: at the optimum up to rounding
            hmin[act] = np.linalg.eigvalsh(H)[:, 0]
    return Optima(K=K.reshape(S, p, n), cost=cost, grad_norm=gnorm, iterations=iters,
                  hessian_min=hmin)
