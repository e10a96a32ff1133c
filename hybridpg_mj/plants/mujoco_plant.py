"""MuJoCo plants: an MJCF model stepped for many systems at once by ``mujoco.batch``.

The state is ``x = [qpos, qvel]`` of the named joints (in the order given), the input
``u`` is the ``ctrl`` of the named actuators.  Joints and actuators are looked up by name
once, at construction; nothing here relies on a bare index into ``qpos``.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants.base import Plant, Simulator


def model_path(filename: str) -> Path:
    """Path of an MJCF file shipped in the package (``models/`` in the source tree)."""
    return Path(str(importlib.resources.files("hybridpg_mj.models") / filename))


def load_model(path: str | Path) -> mujoco.MjModel:
    """Compile an MJCF file; a missing or malformed file raises :class:`InputError`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"MJCF file not found: {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # MuJoCo's parse and compile errors
        message = " ".join(str(err).split())
        raise InputError(f"MJCF file {path} does not compile: {message}") from None


class MujocoSimulator(Simulator):
    """``batch`` simulations of one MjModel in a ``mujoco.batch.Batch``."""

    def __init__(self, plant: MujocoPlant, batch: int, threads: int):
        self.batch = batch
        self._plant = plant
        self._sim = mujoco.batch.Batch(plant.model, nsim=batch, nthread=threads)
        self._qpos = self._sim.bind("qpos")
        self._qvel = self._sim.bind("qvel")
        self._ctrl = self._sim.bind("ctrl")
        # columns of our x = [qpos, qvel] in the batch's state rows, so one take() reads x
        state_ptr = self._sim.state.__array_interface__["data"][0]
        qpos_col = (self._qpos.__array_interface__["data"][0] - state_ptr) // 8
        qvel_col = (self._qvel.__array_interface__["data"][0] - state_ptr) // 8
        self._cols = np.concatenate([qpos_col + plant.qpos_ids, qvel_col + plant.qvel_ids])
        self._all_ctrl = np.array_equal(plant.ctrl_ids, np.arange(plant.model.nu))
        self._warnings0 = np.zeros(batch, dtype=np.int64)
        self._errors = np.zeros(batch, dtype=bool)

    def _warning_count(self) -> np.ndarray:
        return self._sim.warning[:, :, 1].sum(axis=1)

    def set_state(self, X: np.ndarray) -> None:
        p = self._plant
        X = np.broadcast_to(X, (self.batch, p.n))
        self._sim.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._qpos[:, p.qpos_ids] = X[:, : p.nq]
        self._qvel[:, p.qvel_ids] = X[:, p.nq :]
        self._warnings0 = self._warning_count().astype(np.int64)
        self._errors[:] = False

    def state(self) -> np.ndarray:
        return np.take(self._sim.state, self._cols, axis=1)

    def step(self, U: np.ndarray, rows: np.ndarray | None = None) -> None:
        if self._all_ctrl:
            self._ctrl[...] = U
        else:
            self._ctrl[:, self._plant.ctrl_ids] = U
        try:
            self._sim.step(rows)
        except mujoco.batch.SimulationError as err:  # those simulations kept their state
            self._errors[err.ids] = True

    def park(self, rows: np.ndarray) -> None:
        p = self._plant
        self._qpos[np.ix_(rows, p.qpos_ids)] = 0.0
        self._qvel[np.ix_(rows, p.qvel_ids)] = 0.0

    def faulted(self) -> np.ndarray:
        return self._errors | (self._warning_count() > self._warnings0)


class MujocoPlant(Plant):
    """A MuJoCo model as a plant: state ``[qpos, qvel]`` of ``joints``, input ``actuators``.

    Args:
      path: MJCF file.
      joints: names of the (hinge or slide) joints that make up the state, in order.
      actuators: names of the actuators that make up the input, in order.
      dt: time step (s); ``None`` keeps the model's ``opt.timestep``.
      name: the plant's registry name.
    """

    def __init__(
        self,
        path: str | Path,
        joints: tuple[str, ...],
        actuators: tuple[str, ...],
        dt: float | None = None,
        name: str = "mujoco",
    ):
        self.name = name
        self.path = Path(path)
        self.model = load_model(path)
        if dt is not None:
            self.model.opt.timestep = dt
        if int(self.model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
            raise InputError(f"{path}: RK4 is not supported by mjd_transitionFD; use Euler")
        self.joints, self.actuators = tuple(joints), tuple(actuators)
        try:
            jnts = [self.model.joint(j) for j in self.joints]
            self.ctrl_ids = np.array([self.model.actuator(a).id for a in self.actuators])
        except KeyError as err:
            raise InputError(f"{path}: no joint or actuator named {err}") from None
        one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        for j in jnts:
            if int(j.type[0]) not in one_dof:
                raise InputError(f"{path}: joint {j.name!r} is not a hinge or slide joint")
        self.qpos_ids = np.array([j.qposadr[0] for j in jnts])
        self.qvel_ids = np.array([j.dofadr[0] for j in jnts])
        self.nq = len(jnts)
        self.n = 2 * self.nq
        self.p = len(self.actuators)
        self.dt = float(self.model.opt.timestep)
        self._cache: dict[tuple[int, int], MujocoSimulator] = {}

    def simulator(self, batch: int, threads: int | None = None) -> MujocoSimulator:
        """A cached ``mujoco.batch.Batch`` of ``batch`` simulations on ``threads`` threads."""
        key = (batch, int(threads or os.cpu_count() or 1))
        if key not in self._cache:
            if len(self._cache) >= 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = MujocoSimulator(self, batch, key[1])
        return self._cache[key]

    def transition_matrices(self, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Discrete ``(A: (n, n), B: (n, p))`` at the origin by ``mjd_transitionFD``.

        MuJoCo's tangent state is ``[dqpos, dqvel]`` of all dofs; the rows and columns of
        our joints are picked out by name.  Centred differences, step ``eps``.
        """
        m = self.model
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        nx = 2 * m.nv + m.na
        A = np.zeros((nx, nx))
        B = np.zeros((nx, m.nu))
        mujoco.mjd_transitionFD(m, data, eps, True, A, B, None, None)
        rows = np.concatenate([self.qvel_ids, m.nv + self.qvel_ids])  # hinge/slide: dq = dqpos
        return A[np.ix_(rows, rows)], B[np.ix_(rows, self.ctrl_ids)]

    def describe(self) -> dict:
        return {
            **super().describe(),
            "mjcf": self.path.name,
            "integrator": mujoco.mjtIntegrator(self.model.opt.integrator).name,
            "joints": list(self.joints),
            "actuators": list(self.actuators),
            "mujoco": mujoco.__version__,
        }
