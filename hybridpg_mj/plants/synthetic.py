"""The synthetic family of the paper's Section 4.1 as one batched plant: row ``i`` is its own
system ``x' = A_i x + B_i u + ℓ_i x / (1 − 0.9 sin x)``."""

from __future__ import annotations

import numpy as np

from hybridpg_mj.plants.analytic import SyntheticPlant, paper_synthetic_f
from hybridpg_mj.plants.base import NumpyPlant


class SyntheticFamily(NumpyPlant):
    """``S`` synthetic systems, row ``i`` being ``x' = A_i x + B_i u + f_i(x)``.

    ``A: (S, n, n)``, ``B: (S, n, p)``, ``ell: (S,)`` and ``f_i(x) = ℓ_i x / (1 − 0.9 sin x)``
    elementwise.  A simulator of this plant must have exactly ``S`` rows; use
    :meth:`select` for a plant whose rows are chosen systems.  The transition is
    elementwise per row (no BLAS), so a system's trajectory does not depend on the
    batch it is in.
    """

    dt = 1.0

    def __init__(self, A: np.ndarray, B: np.ndarray, ell: np.ndarray, name: str = "synthetic"):
        self.A = np.asarray(A, dtype=float)
        self.B = np.asarray(B, dtype=float)
        self.ell = np.asarray(ell, dtype=float).reshape(-1)
        S, n, _ = self.A.shape
        if self.A.shape != (S, n, n) or self.B.shape[:2] != (S, n) or self.ell.shape != (S,):
            raise ValueError(f"bad family shapes A {self.A.shape}, B {self.B.shape}, "
                             f"ell {self.ell.shape}")
        self.n, self.p = n, self.B.shape[2]
        self.size = S
        self.name = name
        # columns as contiguous (S,) arrays: a[i][j] = A[:, i, j]
        self._a = [[np.ascontiguousarray(self.A[:, i, j]) for j in range(n)] for i in range(n)]
        self._b = [[np.ascontiguousarray(self.B[:, i, j]) for j in range(self.p)]
                   for i in range(n)]
        self._ell = self.ell[:, None]

    def select(self, ids: np.ndarray) -> SyntheticFamily:
        """The family whose row ``k`` is system ``ids[k]``."""
        ids = np.asarray(ids, dtype=int)
        return SyntheticFamily(self.A[ids], self.B[ids], self.ell[ids], self.name)

    def member(self, i: int) -> SyntheticPlant:
        """System ``i`` as a plain :class:`SyntheticPlant`."""
        return SyntheticPlant(self.A[i], self.B[i], paper_synthetic_f(float(self.ell[i])),
                              name=f"{self.name}[{i}]")

    def transition(
        self, X: np.ndarray, U: np.ndarray, rows: np.ndarray | None = None
    ) -> np.ndarray:
        a, b, ell = self._a, self._b, self._ell
        if rows is not None:
            a = [[c[rows] for c in row] for row in a]
            b = [[c[rows] for c in row] for row in b]
            ell = ell[rows]
        if X.shape[0] != ell.shape[0]:
            raise ValueError(f"the family has {ell.shape[0]} rows here, X has {X.shape[0]}")
        out = np.empty_like(X)
        for i in range(self.n):
            lin = a[i][0] * X[:, 0]
            for j in range(1, self.n):
                lin = lin + a[i][j] * X[:, j]
            inp = b[i][0] * U[:, 0]
            for j in range(1, self.p):
                inp = inp + b[i][j] * U[:, j]
            out[:, i] = lin + inp
        return out + ell * X / (1.0 - 0.9 * np.sin(X))

    def describe(self) -> dict:
        return {**super().describe(), "systems": self.size,
                "f": "ell * x / (1 - 0.9 sin x), elementwise"}
