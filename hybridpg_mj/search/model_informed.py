"""What a linear model ``x' = A x + B u`` tells the search beyond ``K_lin``: curvature and
a control variate.  Everything here is closed form in ``(A, B)`` and costs no samples.

Notation: ``u = -K x``, ``A_K = A − B K``, ``Q_K = Q + Kᵀ R K``, ``Σ0 = E[x0 x0ᵀ]`` over
the problem's support.  For a stable ``A_K`` the model's infinite-horizon cost is
``C(K) = tr(P_K Σ0)`` with ``P_K = Q_K + A_Kᵀ P_K A_K``, and (Fazel et al. 2018, Lemma 1)

    ∇C(K) = 2 E_K Σ_K,   E_K = (R + Bᵀ P_K B) K − Bᵀ P_K A,   Σ_K = Σ0 + A_K Σ_K A_Kᵀ.

**Preconditioned step** (:func:`natural_step`, ``SearchConfig(step="natural")``).  The
zeroth-order estimate ``ĝ`` of the *plant's* gradient is mapped by the Gauss–Newton metric
of the model at the current ``K``: ``ĝ ↦ G⁻¹ ĝ Σ_K⁻¹``, ``G = R + Bᵀ P_K B``, and the step
is ``K⁺ = K − η G⁻¹ ĝ Σ_K⁻¹`` with the Gauss–Newton step size ``η = 1/2``.  Why this
rule and not a trust region: with ``ĝ`` the model's exact gradient it *is* policy
iteration on the model, ``K⁺ = G⁻¹ Bᵀ P_K A`` (Fazel et al. 2018, Lemma 6; the proof's
η = 1/2 = 1/2 · 2 from ``∇C = 2 E_K Σ_K``), which converges quadratically, keeps every
iterate stabilising for the model and is scale free (invariant to the units of ``x``,
``u`` and ``Q``, ``R``), so there is nothing to tune per plant.  At the model's optimum
the metric equals the model's exact Hessian (the cross term is ``∝ E_K = 0``), so near
``K_lin`` it is a Newton step on the model, and on the plant a Newton step with the model's
Hessian.  The one safeguard costs no samples: the step is halved until the *model's*
closed loop at ``K⁺`` is stable (at most :data:`MAX_HALVINGS` times, else no step).
If the model's closed loop at ``K`` itself is not stable, ``P_K`` and ``Σ_K`` do not
exist: the search falls back to the plain step ``K⁺ = K − eta ĝ`` (``SearchConfig.eta``).
``SearchConfig(gn_finite=True)`` takes ``P`` and ``Σ`` as the sums over ``t = 0..T`` (the
truncated cost's horizon) instead; measured on the cart-pole it is no better (4 + 4 runs:
the same hybrid, 2 of 4 model-free runs fell instead of 0).

**Control variate** (:func:`finite_cost`, :func:`finite_gradient`,
``SearchConfig(estimator="model_cv")``).  The estimate is the model's exact gradient plus
a zeroth-order estimate of the gradient of the difference, from the same directions and
the same initial states as the plant rollouts:

    ĝ = ∇C_T^model(K) + ZO[Ĉ_plant(K ± U_j; x0_j) − C_T^model(K ± U_j; x0_j)].

Both model terms are the *finite-horizon* sum the plant's ``Ĉ`` is (``Σ_{t=0}^{T}``, the
rollout's convention), so on a linear plant with the exact model the difference is zero
and so is the variance; in general the zeroth-order part's variance is that of the
plant−model difference, and the random ``x0`` (one-point, several support states)
cancels because model and plant see the same ``x0_j``.  The model's cost need not be
stable: the finite sums exist for any ``K``.
"""

from __future__ import annotations

import numpy as np

from hybridpg_mj.interrupts import import_whole

MAX_HALVINGS = 30
"""The natural step is halved at most this often to keep the model's closed loop stable."""


def spectral_radius(M: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())


def value_and_covariance(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
    Sigma0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(P_K, Σ_K)`` of the model's closed loop at ``K: (p, n)``, or ``None`` if unstable."""
    AK = A - B @ K
    if not spectral_radius(AK) < 1:
        return None
    scipy_linalg = import_whole("scipy.linalg")
    P = scipy_linalg.solve_discrete_lyapunov(AK.T, Q + K.T @ R @ K)
    S = scipy_linalg.solve_discrete_lyapunov(AK, Sigma0)
    return 0.5 * (P + P.T), 0.5 * (S + S.T)


def model_gradient(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
    Sigma0: np.ndarray,
) -> np.ndarray:
    """The model's infinite-horizon ``∇C(K) = 2 ((R + BᵀPB) K − BᵀPA) Σ_K`` (stable K)."""
    vc = value_and_covariance(A, B, Q, R, K, Sigma0)
    if vc is None:
        raise ValueError("the model's closed loop A - B K is not stable")
    P, S = vc
    return 2 * ((R + B.T @ P @ B) @ K - B.T @ P @ A) @ S


def policy_iteration(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                     K: np.ndarray) -> np.ndarray:
    """One policy-iteration step on the model: ``(R + Bᵀ P_K B)⁻¹ Bᵀ P_K A`` (stable K)."""
    scipy_linalg = import_whole("scipy.linalg")
    AK = A - B @ K
    P = scipy_linalg.solve_discrete_lyapunov(AK.T, Q + K.T @ R @ K)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def finite_value_and_covariance(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
    Sigma0: np.ndarray, T: int,
) -> tuple[np.ndarray, np.ndarray]:
    """``(V_T, Σ_T)``: the sums ``Σ_{t=0}^{T}`` of ``P_K`` and ``Σ_K`` (exist for any K)."""
    AK = A - B @ K
    V = _power_sum(AK[None], (Q + K.T @ R @ K)[None], T + 1)[0]
    S = _power_sum(AK.T[None], np.asarray(Sigma0, dtype=float)[None], T + 1)[0]
    return 0.5 * (V + V.T), 0.5 * (S + S.T)


def natural_direction(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
    g: np.ndarray, Sigma0: np.ndarray, T: int | None = None,
) -> np.ndarray | None:
    """``(R + Bᵀ P_K B)⁻¹ g Σ_K⁻¹``, or ``None`` when the model's closed loop is unstable.

    ``T``: use the finite sums ``Σ_{t=0}^{T}`` of :func:`finite_value_and_covariance`
    (the metric of the rollouts' truncated cost) instead of the infinite-horizon ones."""
    if not spectral_radius(A - B @ K) < 1:
        return None
    if T is None:
        P, S = value_and_covariance(A, B, Q, R, K, Sigma0)
    else:
        P, S = finite_value_and_covariance(A, B, Q, R, K, Sigma0, T)
    left = np.linalg.solve(R + B.T @ P @ B, g)
    return np.linalg.solve(S.T, left.T).T  # left @ S⁻¹ (S symmetric)


def natural_step(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
    g: np.ndarray, Sigma0: np.ndarray, eta: float = 0.5, T: int | None = None,
) -> np.ndarray | None:
    """The update ``Δ`` (``K⁺ = K − Δ``): ``eta`` times the natural direction, halved until
    the model's closed loop at ``K − Δ`` is stable.  ``None``: the model is unstable at K
    (the caller falls back to the plain step)."""
    D = natural_direction(A, B, Q, R, K, g, Sigma0, T)
    if D is None:
        return None
    delta = eta * D
    for _ in range(MAX_HALVINGS):
        if spectral_radius(A - B @ (K - delta)) < 1:
            return delta
        delta = 0.5 * delta
    return np.zeros_like(delta)


def finite_cost(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray,
                x0: np.ndarray, T: int) -> np.ndarray:
    """Model rollouts in closed form: ``(b,)`` costs ``Σ_{t=0}^{T} x_tᵀ Q_K x_t`` of gains
    ``K: (b, p, n)`` from ``x0: (b, n)``, i.e. ``x0ᵀ V_T x0`` with
    ``V_T = Σ_{t=0}^{T} (A_Kᵗ)ᵀ Q_K A_Kᵗ`` (computed by doubling, ``O(log T)`` products)."""
    K = np.asarray(K, dtype=float)
    AK = A[None] - B[None] @ K  # (b, n, n)
    QK = Q[None] + np.swapaxes(K, 1, 2) @ R[None] @ K
    V = _power_sum(AK, QK, T + 1)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.einsum("bi,bij,bj->b", x0, V, x0)


def _power_sum(AK: np.ndarray, QK: np.ndarray, N: int) -> np.ndarray:
    """``Σ_{t=0}^{N-1} (A_Kᵗ)ᵀ Q_K A_Kᵗ`` for a batch ``(b, n, n)``, by binary doubling."""
    n = AK.shape[-1]
    # S(k) = Σ_{t<k}, Ak = A^k; S(2k) = S(k) + (A^k)ᵀ S(k) A^k; S(k+1) = Q + Aᵀ S(k) A
    S = np.zeros_like(QK)
    Ak = np.broadcast_to(np.eye(n), AK.shape).copy()
    with np.errstate(over="ignore", invalid="ignore"):
        for bit in bin(N)[2:]:
            S = S + np.swapaxes(Ak, 1, 2) @ S @ Ak
            Ak = Ak @ Ak
            if bit == "1":
                S = QK + np.swapaxes(AK, 1, 2) @ S @ AK
                Ak = Ak @ AK
    return S


def finite_gradient(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                    K: np.ndarray, Sigma0: np.ndarray, T: int) -> np.ndarray:
    """Exact ``∇_K tr(V_T(K) Σ0)``, the gradient of the model's ``Σ_{t=0}^{T}`` cost.

    With ``X_t = A_Kᵗ Σ0 (A_Kᵗ)ᵀ`` and ``V_s`` the ``s``-steps-to-go value
    (``V_0 = Q_K``, ``V_s = Q_K + A_Kᵀ V_{s-1} A_K``):
    ``∇ = 2 R K Σ_{t=0}^{T} X_t − 2 Bᵀ Σ_{t=0}^{T-1} V_{T-1-t} A_K X_t``.
    """
    AK = A - B @ K
    QK = Q + K.T @ R @ K
    X = np.empty((T + 1, *Sigma0.shape))
    X[0] = Sigma0
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(T):
            X[t + 1] = AK @ X[t] @ AK.T
        V = QK
        cross = V @ AK @ X[T - 1]
        for s in range(1, T):
            V = QK + AK.T @ V @ AK
            cross += V @ AK @ X[T - 1 - s]
        return 2 * R @ K @ X.sum(axis=0) - 2 * B.T @ cross


def problem_models(problem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A: (S, n, n), B: (S, n, p), Σ0: (S, n, n))`` of a :class:`Problem`: its
    ``linear_model`` (else the verdict's linearisation) and ``E[x0 x0ᵀ]`` over each support."""
    A, B = problem.linear_model if problem.linear_model is not None else (
        problem.model.A, problem.model.B)
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    x0s = problem.x0s
    Sigma0 = np.einsum("smi,smj->sij", x0s, x0s) / x0s.shape[1]
    return A, B, Sigma0
