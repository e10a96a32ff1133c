"""The plant interface: a batched discrete-time system ``x_{t+1} = F(x_t, u_t)``.

Every plant has a state size ``n``, an input size ``p`` and a time step ``dt`` (s), and
its equilibrium is the origin (``F(0, 0) = 0``): a plant whose physical equilibrium is
elsewhere reports the deviation from it (state and input).  ``input_limits``, when not
``None``, is the box ``(lo: (p,), hi: (p,))`` of inputs the plant applies (a saturating
actuator); the rollout engine clips ``u`` to it, so that costs count the applied input.
The hot path does not call ``step`` in a loop: it asks for a :class:`Simulator`, which
holds the state of ``b`` systems and advances them in place (for MuJoCo, inside
``mujoco.batch.Batch``).
"""

from __future__ import annotations

import abc
from collections.abc import Callable

import numpy as np


class Simulator(abc.ABC):
    """``b`` copies of one plant, advanced together."""

    batch: int

    @abc.abstractmethod
    def set_state(self, X: np.ndarray) -> None:
        """Set the state of every system, ``X: (b, n)``, and clear the fault flags."""

    def set_rows(self, rows: np.ndarray, X: np.ndarray) -> None:
        """Set the state of systems ``rows`` to ``X: (len(rows), n)`` and clear their fault
        flags, as :meth:`set_state` would; the other systems are untouched."""
        full = self.state()
        full[rows] = X
        self.set_state(full)

    @abc.abstractmethod
    def state(self) -> np.ndarray:
        """Return a copy of the state, ``(b, n)``."""

    @abc.abstractmethod
    def step(self, U: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Advance the systems ``rows`` (default: all) one time step under ``U: (b, p)``.

        Rows not stepped keep their state; ``U`` always has all ``b`` rows.
        """

    def state_rows(self, rows: np.ndarray | None) -> np.ndarray:
        """Return a copy of the state of systems ``rows: (k,)`` (sorted; ``None``: all),
        ``(k, n)``."""
        return self.state() if rows is None else self.state()[rows]

    def reader(self, rows: np.ndarray | None) -> Callable[[], np.ndarray]:
        """A function that returns :meth:`state_rows` of ``rows`` (for a loop that reads the
        same rows after every step; ``rows`` must not change while it is used)."""
        return lambda: self.state_rows(rows)

    def step_rows(self, U: np.ndarray, rows: np.ndarray | None) -> None:
        """Advance systems ``rows: (k,)`` (sorted, unique; ``None``: all) one time step under
        ``U: (k, p)``, their inputs only; as :meth:`step` with those rows of ``U``."""
        if rows is None:
            self.step(U)
            return
        full = np.zeros((self.batch, U.shape[1]))
        full[rows] = U
        self.step(full, rows)

    def apply_forces(self, F: np.ndarray, rows: np.ndarray | None) -> None:
        """Hold the generalised forces ``F: (k, dofs)`` on systems ``rows`` (``None``: all)
        until they are set again (process noise; MuJoCo plants)."""
        raise NotImplementedError(f"{type(self).__name__} takes no generalised forces: process "
                                  f"noise needs a MuJoCo plant")

    @abc.abstractmethod
    def park(self, rows: np.ndarray) -> None:
        """Put systems ``rows`` at the equilibrium (the rollout engine parks diverged ones,
        so that they cannot blow up the simulator while the others go on)."""

    @abc.abstractmethod
    def faulted(self) -> np.ndarray:
        """``(b,)`` bool: systems whose simulator failed since ``set_state``.

        A fault means the state it reports is no longer the plant's: MuJoCo, for one,
        resets a simulation to its initial state when accelerations blow up.
        """


class Plant(abc.ABC):
    """A discrete-time plant with state size ``n``, input size ``p`` and step ``dt``."""

    name: str
    n: int
    p: int
    dt: float
    input_limits: tuple[np.ndarray, np.ndarray] | None = None
    notices: list[str] = []
    """One-line notices for the user (e.g. an integrator switched); the CLI prints them."""

    @abc.abstractmethod
    def simulator(self, batch: int, threads: int | None = None) -> Simulator:
        """A simulator of ``batch`` copies, using up to ``threads`` threads."""

    def step(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """One step of the dynamics, ``X: (b, n), U: (b, p) -> (b, n)``.

        Non-finite rows are returned where the simulator faulted.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        U = np.atleast_2d(np.asarray(U, dtype=float))
        sim = self.simulator(X.shape[0])
        sim.set_state(X)
        sim.step(U)
        out = sim.state()
        out[sim.faulted()] = np.nan
        return out

    def state_names(self) -> list[str]:
        """Labels of the state coordinates (for figures and recordings)."""
        return [f"x{i}" for i in range(self.n)]

    def input_names(self) -> list[str]:
        """Labels of the inputs."""
        return [f"u{i}" for i in range(self.p)]

    def describe(self) -> dict:
        """JSON-ready description of the plant (name, sizes, time step)."""
        return {"name": self.name, "n": self.n, "p": self.p, "dt": self.dt,
                "state": self.state_names(), "input": self.input_names()}


class NumpySimulator(Simulator):
    """Simulator for plants whose one-step map is a vectorised numpy function."""

    def __init__(self, plant: NumpyPlant, batch: int):
        self._plant = plant
        self.batch = batch
        self._X = np.zeros((batch, plant.n))
        self._F: np.ndarray | None = None  # generalised forces held on the rows

    def set_state(self, X: np.ndarray) -> None:
        self._X = np.array(np.broadcast_to(X, (self.batch, self._plant.n)), dtype=float)
        self._F = None

    def set_rows(self, rows: np.ndarray, X: np.ndarray) -> None:
        self._X[rows] = X
        if self._F is not None:
            self._F[rows] = 0.0

    def state(self) -> np.ndarray:
        return self._X.copy()

    def _forces(self, rows) -> dict:
        if self._F is None:
            return {}
        return {"forces": self._F if rows is None else self._F[rows]}

    def apply_forces(self, F: np.ndarray, rows: np.ndarray | None) -> None:
        if not getattr(self._plant, "takes_forces", False):
            super().apply_forces(F, rows)
        if self._F is None:
            self._F = np.zeros((self.batch, self._plant.n // 2))
        if rows is None:
            self._F[:] = F
        else:
            self._F[rows] = F

    def step(self, U: np.ndarray, rows: np.ndarray | None = None) -> None:
        with np.errstate(over="ignore", invalid="ignore"):
            if rows is None:
                self._X = self._plant.transition(self._X, U, None, **self._forces(None))
            else:
                self._X[rows] = self._plant.transition(self._X[rows], U[rows], rows,
                                                       **self._forces(rows))

    def state_rows(self, rows: np.ndarray | None) -> np.ndarray:
        return self._X.copy() if rows is None else self._X[rows]

    def step_rows(self, U: np.ndarray, rows: np.ndarray | None) -> None:
        if rows is None:
            self.step(U)
            return
        with np.errstate(over="ignore", invalid="ignore"):
            self._X[rows] = self._plant.transition(self._X[rows], U, rows,
                                                   **self._forces(rows))

    def park(self, rows: np.ndarray) -> None:
        self._X[rows] = 0.0

    def faulted(self) -> np.ndarray:
        return np.zeros(self.batch, dtype=bool)


class NumpyPlant(Plant):
    """A plant defined by a vectorised ``transition(X, U)`` in numpy."""

    @abc.abstractmethod
    def transition(
        self, X: np.ndarray, U: np.ndarray, rows: np.ndarray | None = None
    ) -> np.ndarray:
        """``X: (k, n), U: (k, p) -> (k, n)`` for the simulator rows ``rows`` (default: all).

        ``rows`` matters only to plants whose rows are different systems.
        """

    def simulator(self, batch: int, threads: int | None = None) -> Simulator:
        return NumpySimulator(self, batch)
