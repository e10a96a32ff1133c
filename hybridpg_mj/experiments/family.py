"""The paper's synthetic family (Section 4.1), shared by Figure 3 and the Theorem 1
measurement: the generator of systems, their LQR gains, weights, remainder bounds and
per-system problems, the search presets, and the run generators."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hybridpg_mj.control import lqr
from hybridpg_mj.plants.synthetic import SyntheticFamily
from hybridpg_mj.search import Problem, SearchConfig
from hybridpg_mj.verdict import LocalModel, VerdictConfig, measure_remainder

N_STATE, N_INPUT = 2, 2


SPECTRAL_RADIUS = 0.5


X0_NORM = 2.0


N_X0 = 2


Q_DIAG, R_DIAG = 2.0, 1.0


@dataclass(frozen=True)
class Systems:
    """``S`` synthetic systems: ``A (S, n, n)``, ``B (S, n, p)``, ``x0s (S, m, n)``, ``ell (S,)``.

    ``ell_index (S,)`` and ``repeat (S,)`` say where each system sits in the sweep.
    """

    A: np.ndarray
    B: np.ndarray
    x0s: np.ndarray
    ell: np.ndarray
    ell_index: np.ndarray
    repeat: np.ndarray

    @property
    def size(self) -> int:
        return len(self.ell)

    def family(self) -> SyntheticFamily:
        return SyntheticFamily(self.A, self.B, self.ell)


def system_generator(seed: int, ell_index: int, repeat: int) -> np.random.Generator:
    """The generator of system ``(ell_index, repeat)``: ``SeedSequence(seed, (0, i, k))``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, ell_index, repeat)))


def draw_system(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One draw of the paper's generator: ``A (2, 2)`` with ρ(A) = 0.5, ``B (2, 2)``,
    support ``x0s (2, 2)`` of norm 2 each (draw order: A, B, x0s)."""
    A = rng.standard_normal((N_STATE, N_STATE))
    A *= SPECTRAL_RADIUS / np.abs(np.linalg.eigvals(A)).max()
    B = rng.standard_normal((N_STATE, N_INPUT))
    x0s = rng.standard_normal((N_X0, N_STATE))
    x0s *= X0_NORM / np.linalg.norm(x0s, axis=1, keepdims=True)
    return A, B, x0s


def make_systems(ells: np.ndarray, repeats: int, seed: int, common: bool = False) -> Systems:
    """``len(ells) · repeats`` systems, ℓ-major (system ``i · repeats + k`` is ``(ℓ_i, k)``).

    With ``common`` the same ``repeats`` draws are reused at every ``ℓ`` (their generator
    is ``(0, 0, k)``): a sweep over ``ℓ`` on fixed ``(A, B, x0s)``.
    """
    ells = np.asarray(ells, dtype=float)
    A, B, X0, ell, ii, kk = [], [], [], [], [], []
    for i, e in enumerate(ells):
        for k in range(repeats):
            a, b, x0 = draw_system(system_generator(seed, 0 if common else i, k))
            A.append(a), B.append(b), X0.append(x0)
            ell.append(e), ii.append(i), kk.append(k)
    return Systems(A=np.array(A), B=np.array(B), x0s=np.array(X0), ell=np.array(ell),
                   ell_index=np.array(ii), repeat=np.array(kk))


def weights() -> tuple[np.ndarray, np.ndarray]:
    """The paper's ``Q = 2 I (n, n)`` and ``R = I (p, p)``."""
    return Q_DIAG * np.eye(N_STATE), R_DIAG * np.eye(N_INPUT)


def lqr_gains(systems: Systems) -> np.ndarray:
    """``K_lin (S, p, n)``: the LQR gain of every system's linear part."""
    Q, R = weights()
    return np.stack([lqr(a, b, Q, R).K for a, b in zip(systems.A, systems.B, strict=True)])


def local_model(family: SyntheticFamily, rng: np.random.Generator,
                safety: float = 4.0) -> LocalModel:
    """The verdict's model of every system: the true linearisation ``(A + ℓ I, B)`` at the
    origin (``f'(0) = ℓ I``) and the measured remainder bound."""
    n = family.n
    A_true = family.A + family.ell[:, None, None] * np.eye(n)

    def step(ids: np.ndarray, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return family.select(ids).transition(X, U)

    return measure_remainder(step, A_true, family.B, rng, safety=safety)


def system_problem(systems: Systems, model: LocalModel, verdict: VerdictConfig,
                   run_system: np.ndarray | None = None) -> Problem:
    """The runs ``run_system`` (default: one per system) over the systems, judged by
    ``verdict``; ``problem.exact_cost(runs, K)`` is ``C(K)`` of the runs' systems."""
    Q, R = weights()
    ids = np.arange(systems.size) if run_system is None else run_system
    return Problem(plant_for=systems.family().select, Q=Q, R=R, x0s=systems.x0s,
                   systems=ids, model=model, verdict=verdict,
                   linear_model=(systems.A, systems.B))


def paper_search() -> SearchConfig:
    """The paper's settings: one-point, η = 0.01, T = 50, r = 0.001, J = 10, M = 200.

    C(K) is the sum over the verdict's 100 steps (``dt = 1``).
    """
    return SearchConfig(estimator="one_point", step="fixed", eta=0.01, r=0.001, J=10, T=50,
                        M=200)


def default_search() -> SearchConfig:
    """Our measured choice (README, "Figure 3"): two-point over a full orthogonal frame
    (J = d = 4), heavy-ball momentum η = 1e-3, β = 0.9, steps clipped to 0.05, M = 200."""
    return SearchConfig(estimator="two_point", step="momentum", eta=1e-3, beta=0.9, r=0.001,
                        J=4, orthogonal=True, T=50, M=200, max_step=0.05)


def natural_search() -> SearchConfig:
    """Model-informed (issue 12): the default's two-point frame (J = d = 4, T = 50) with the
    paper's linear part ``(A, B)`` (the model of ``K_lin``, not the true linearisation
    ``(A + ℓ I, B)``) as control variate and its Gauss–Newton step, M = 60.

    The step is damped (``gn_step = 0.2``, clipped to 0.05): with x0 drawn from a two-state
    support the estimate's noise does not vanish at the plant's optimum, and the full
    policy-iteration step (1/2) amplifies it (10 systems per ℓ ∈ {0.02, 0.05, 0.08},
    seed 0: 0.5 reached 98 % of the improvement in 0–30 % of hybrid runs, 0.2 in 60–90 %).
    The control variate itself adds variance here: at the plant's optimum the model's
    per-state gradients ``2 E_K^model X(x0)`` are not zero, so ``natural-plain`` (the same
    step on the plain two-point estimate) converges in fewer samples."""
    return SearchConfig(estimator="model_cv", step="natural", eta=1e-3, r=0.001, J=4,
                        orthogonal=True, T=50, M=60, max_step=0.05, gn_step=0.2)


def natural_plain_search() -> SearchConfig:
    """``natural`` on the plain two-point estimate (no control variate)."""
    return dataclasses.replace(natural_search(), estimator="two_point")


PRESETS: dict[str, Callable[[], SearchConfig]] = {
    "paper": paper_search, "default": default_search, "natural": natural_search,
    "natural-plain": natural_plain_search}


def paper_ells() -> tuple[float, ...]:
    """ℓ from 0.005 to 0.08, 8 values evenly spaced (linear, as the paper's axis)."""
    return tuple(float(e) for e in np.linspace(0.005, 0.08, 8))


def run_generator(seed: int, method: int, ell_index: int, repeat: int) -> np.random.Generator:
    """Run generator: ``SeedSequence(seed, (1, method, ell index, repeat))``, method 0 = hybrid."""
    key = (1, method, ell_index, repeat)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))
