"""MuJoCo plants: an MJCF model stepped for many systems at once by ``mujoco.batch``.

(One module: loading and checking a user MJCF, the equilibrium search and the batched
simulator belong together.)

The state is the *deviation from the equilibrium*: ``x = [qpos − qpos_eq, qvel]`` of the
model's hinge and slide joints (all of them, so that the state covers every degree of
freedom; in the order given, looked up by name), and the input is the deviation
``u = ctrl − ctrl_eq`` of the named actuators.  So the origin is the equilibrium for the
rest of the code, wherever the model's equilibrium is.

The equilibrium (:func:`find_equilibrium`): ``qpos`` from the keyframe ``keyframe``
(default: a keyframe named ``equilibrium`` if the model has one, else ``qpos0``), moved
by the least change of the joints that makes the unactuated part of the inverse dynamics
vanish (Gymnasium's pendulum is tilted by 1.67 mrad: its upright is not ``qpos = 0``);
``ctrl_eq`` from inverse dynamics (``mj_inverse`` with ``qacc = 0``, mapped onto the
actuators by the pseudo-inverse of the actuator moments, as in MuJoCo's LQR tutorial).
A point whose residual acceleration under ``ctrl_eq`` is not ~0 is refused.

``mjd_transitionFD`` does not support RK4: a model that uses it is switched to
``integrator`` (Euler by default) for linearisation *and* simulation, with a notice in
:attr:`MujocoPlant.notices` (the CLI prints it).  ``frame_skip`` steps of the model make
one control step (zero-order hold), as Gymnasium's environments do.

Actuator limits: MuJoCo clamps ``ctrl`` to ``ctrlrange`` and a motor's force to
``forcerange``; :attr:`MujocoPlant.input_limits` is the box of *applied* inputs (in
deviation coordinates), which the rollout engine clips ``u`` to, so the cost counts the
input the plant received.  Joint ranges are MuJoCo's own limit constraints.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.resources
import os
from collections.abc import Callable, Iterator
from pathlib import Path

import mujoco
import mujoco.batch
import numpy as np

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants import native
from hybridpg_mj.plants.base import Plant, Simulator
from hybridpg_mj.plants.native_layout import block_length

INTEGRATORS = ("Euler", "implicit", "implicitfast")
"""Integrators ``mjd_transitionFD`` supports."""
EQUILIBRIUM_KEY = "equilibrium"
"""Name of the keyframe taken as the equilibrium guess when the model has one."""
MAX_EQUILIBRIUM_SHIFT = 0.1
"""The equilibrium search moves no joint by more than this (m or rad)."""
EQUILIBRIUM_TOL = 1e-8
"""Largest residual acceleration |qacc| (m/s² or rad/s²) accepted at an equilibrium."""


def model_path(filename: str) -> Path:
    """Path of an MJCF file shipped in the package (``models/`` in the source tree)."""
    return Path(str(importlib.resources.files("hybridpg_mj.models") / filename))


def load_model(path: str | Path, user_data: bool = False) -> mujoco.MjModel:
    """Compile an MJCF file; a missing or malformed file raises :class:`InputError`.

    ``user_data``: room at the end of ``mjData.userdata`` for the native feedback
    (:func:`hybridpg_mj.plants.native.block_length` of every degree of freedom and actuator;
    the model's own user data is kept before it), through ``mujoco.MjSpec`` (the same
    compiler: the same physics)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"MJCF file not found: {path}")
    try:
        if user_data:
            spec = mujoco.MjSpec.from_file(str(path))
            probe = spec.compile()
            spec.nuserdata = probe.nuserdata + block_length(2 * probe.nv, probe.nu)
            model = spec.compile()
        else:
            model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # MuJoCo's parse and compile errors
        message = " ".join(str(err).split())
        raise InputError(f"MJCF file {path} does not compile: {message}") from None
    if not model.opt.timestep > 0:
        raise InputError(f"MJCF file {path}: option timestep must be > 0, got "
                         f"{model.opt.timestep:g}")
    return model


def _name(m: mujoco.MjModel, kind: str, i: int) -> str:
    obj = m.joint(i) if kind == "joint" else m.actuator(i)
    return obj.name or f"{kind}{i}"


def _lookup(m: mujoco.MjModel, kind: str, names, where: str) -> list[int]:
    count = m.njnt if kind == "joint" else m.nu
    known = {_name(m, kind, i): i for i in range(count)}
    out = []
    for name in names:
        if name not in known:
            raise InputError(f"{where}: no {kind} named {name!r} (the model's {kind}s: "
                             f"{', '.join(known) or 'none'})")
        out.append(known[name])
    return out


def find_equilibrium(m: mujoco.MjModel, qpos_guess: np.ndarray, ctrl_ids: np.ndarray,
                     where: str = "model") -> tuple[np.ndarray, np.ndarray, float]:
    """``(qpos_eq, ctrl_eq, shift)``: the equilibrium nearest ``qpos_guess`` at rest.

    At ``qvel = qacc = 0``, ``mj_inverse`` gives the generalised force ``f(q)`` the point
    needs; the actuators supply ``Mᵀ u`` (``M = actuator_moment``), so ``q`` is an
    equilibrium iff ``f(q)`` lies in their span.  Gauss–Newton with minimum-norm steps on
    the part of ``f`` outside the span moves ``q`` as little as needed; then
    ``u = pinv(Mᵀ) f``.  Raises :class:`InputError` with the residual acceleration if no
    equilibrium is within :data:`MAX_EQUILIBRIUM_SHIFT` of the guess.
    """
    d = mujoco.MjData(m)

    def moment_T() -> np.ndarray:  # (nv, p): generalised force per unit of each ctrl
        mujoco.mj_forward(m, d)
        Mt = np.zeros((m.nv, len(ctrl_ids)))
        for k, a in enumerate(ctrl_ids):
            d.ctrl[:] = 0
            d.ctrl[a] = 1.0
            d.act[:] = 0
            mujoco.mj_fwdActuation(m, d)
            Mt[:, k] = d.qfrc_actuator
        d.ctrl[:] = 0
        return Mt

    def force(q: np.ndarray) -> np.ndarray:
        d.qpos[:] = q
        d.qvel[:] = 0
        d.qacc[:] = 0
        d.ctrl[:] = 0
        mujoco.mj_inverse(m, d)
        return d.qfrc_inverse.copy()

    def residual(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = force(q)
        d.qpos[:] = q
        Mt = moment_T()
        proj = np.eye(m.nv) - Mt @ np.linalg.pinv(Mt) if Mt.size else np.eye(m.nv)
        return proj @ f, Mt

    q = np.array(qpos_guess, dtype=float)
    r, Mt = residual(q)
    for _ in range(30):
        if np.abs(r).max() <= 1e-12 * max(1.0, np.abs(force(q)).max()):
            break
        J = np.zeros((m.nv, m.nq))
        h = 1e-6
        for i in range(m.nq):
            e = np.zeros(m.nq)
            e[i] = h
            J[:, i] = (residual(q + e)[0] - residual(q - e)[0]) / (2 * h)
        step, *_ = np.linalg.lstsq(J, -r, rcond=None)
        q = q + step
        r, Mt = residual(q)
    shift = float(np.abs(q - qpos_guess).max())
    f = force(q)
    u = np.linalg.pinv(Mt) @ f if Mt.size else np.zeros(0)
    d.qpos[:] = q
    d.qvel[:] = 0
    d.ctrl[:] = 0
    d.ctrl[ctrl_ids] = u
    mujoco.mj_forward(m, d)
    acc = float(np.abs(d.qacc).max())
    if shift > MAX_EQUILIBRIUM_SHIFT or not acc <= EQUILIBRIUM_TOL:
        d.qpos[:] = qpos_guess
        d.ctrl[:] = 0
        mujoco.mj_forward(m, d)
        raise InputError(
            f"{where}: not an equilibrium: at rest the residual acceleration is "
            f"{np.abs(d.qacc).max():.3g} (m/s² or rad/s²) with the best input, and no "
            f"equilibrium is within {MAX_EQUILIBRIUM_SHIFT} of the keyframe / qpos0")
    return q, u, shift


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity; all of them where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


class MujocoSimulator(Simulator):
    """``batch`` simulations of one MjModel in a ``mujoco.batch.Batch``."""

    def __init__(self, plant: MujocoPlant, batch: int, threads: int):
        self.batch = batch
        self._plant = plant
        self._sim = mujoco.batch.Batch(plant.model, nsim=batch, nthread=threads)
        self._qpos = self._sim.bind("qpos")
        self._qvel = self._sim.bind("qvel")
        self._ctrl = self._sim.bind("ctrl")
        self._userdata = self._sim.bind("userdata")
        self._qfrc = self._sim.bind("qfrc_applied")
        # columns of our x = [qpos, qvel] in the batch's state rows, so one take() reads x
        state_ptr = self._sim.state.__array_interface__["data"][0]
        qpos_col = (self._qpos.__array_interface__["data"][0] - state_ptr) // 8
        qvel_col = (self._qvel.__array_interface__["data"][0] - state_ptr) // 8
        self._cols = np.concatenate([qpos_col + plant.qpos_ids, qvel_col + plant.qvel_ids])
        self._all_ctrl = np.array_equal(plant.ctrl_ids, np.arange(plant.model.nu))
        self._offset = np.concatenate([plant.qpos_eq[plant.qpos_ids], np.zeros(plant.nq)])
        self._zero_offset = not self._offset.any()
        self._ctrl_eq = plant.ctrl_eq
        self._zero_ctrl = not self._ctrl_eq.any()
        self._warnings0 = np.zeros(batch, dtype=np.int64)
        self._errors = np.zeros(batch, dtype=bool)
        self._read_all: Callable[[], np.ndarray] | None = None  # reader(None), kept

    def _warning_count(self) -> np.ndarray:
        return self._sim.warning[:, :, 1].sum(axis=1)

    def set_state(self, X: np.ndarray) -> None:
        p = self._plant
        X = np.broadcast_to(X, (self.batch, p.n))
        self._sim.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._qpos[:, p.qpos_ids] = X[:, : p.nq] + p.qpos_eq[p.qpos_ids]
        self._qvel[:, p.qvel_ids] = X[:, p.nq :]
        self._warnings0 = self._warning_count().astype(np.int64)
        self._errors[:] = False

    def set_rows(self, rows: np.ndarray, X: np.ndarray) -> None:
        p = self._plant
        rows = np.asarray(rows, dtype=np.int64)
        order = np.argsort(rows)  # mujoco.batch takes sorted ids
        rows, X = rows[order], np.asarray(X)[order]
        self._sim.reset(rows, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self._qpos[np.ix_(rows, p.qpos_ids)] = X[:, : p.nq] + p.qpos_eq[p.qpos_ids]
        self._qvel[np.ix_(rows, p.qvel_ids)] = X[:, p.nq :]
        self._warnings0[rows] = self._warning_count()[rows]
        self._errors[rows] = False

    def state(self) -> np.ndarray:
        return self.reader(None)()

    def state_rows(self, rows: np.ndarray | None) -> np.ndarray:
        return self.reader(rows)()

    def reader(self, rows: np.ndarray | None) -> Callable[[], np.ndarray]:
        # one take() from the flat state by precomputed (k, n) indices: a fifth of the cost of
        # indexing rows and columns anew at every step
        if rows is None and self._read_all is not None:
            return self._read_all
        state = self._sim.state
        flat = state.view()
        flat.shape = (-1,)  # a view of the batch's state, never a copy (that would raise)
        ids = np.arange(self.batch) if rows is None else np.asarray(rows)
        index = ids.astype(np.int64)[:, None] * state.shape[1] + self._cols
        offset = None if self._zero_offset else self._offset

        def read() -> np.ndarray:
            x = np.take(flat, index)
            if offset is not None:
                x -= offset
            return x

        if rows is None:
            self._read_all = read
        return read

    def step_rows(self, U: np.ndarray, rows: np.ndarray | None) -> None:
        if not self._zero_ctrl:
            U = U + self._ctrl_eq
        if rows is None:
            at = (slice(None),) if self._all_ctrl else (slice(None), self._plant.ctrl_ids)
        else:
            at = (rows,) if self._all_ctrl else np.ix_(rows, self._plant.ctrl_ids)
        self._ctrl[at] = U
        try:
            with native.LOCK:  # never while the native callback is installed
                self._sim.step(rows, nstep=self._plant.frame_skip)
        except mujoco.batch.SimulationError as err:  # those simulations kept their state
            self._errors[err.ids] = True

    def step(self, U: np.ndarray, rows: np.ndarray | None = None) -> None:
        self.step_rows(U if rows is None else np.asarray(U)[rows], rows)

    # ------------------------------------------------------------- native feedback
    def feedback_table(self, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
        """The native callback's table for this plant and the weights ``Q, R`` (None:
        the native feedback is not available, :func:`~hybridpg_mj.plants.native.status`)."""
        if native.status() is not None:
            return None
        p = self._plant
        lo, hi = p.input_limits if p.input_limits is not None else (
            np.full(p.p, -np.inf), np.full(p.p, np.inf))
        return native.table(p.qpos_ids, p.qvel_ids, p.ctrl_ids, p.qpos_eq[p.qpos_ids],
                            p.ctrl_eq[p.ctrl_ids], lo, hi, p.frame_skip, Q, R)

    def feedback(self, table: np.ndarray, rows: np.ndarray, steps: int, x: np.ndarray,
                 K: np.ndarray, bound: np.ndarray, accumulate: np.ndarray, acc_x: np.ndarray,
                 acc_u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``steps`` control steps of ``u = -K x`` on the simulations ``rows: (k,)`` (sorted)
        inside MuJoCo's loop (:mod:`~hybridpg_mj.plants.native`), from the states ``x: (k,
        n)`` (the engine's: a row just loaded starts from its ``x0`` exactly); gains ``K:
        (k, p, n)``, divergence bounds ``(k,)``, whether each accumulates its stage costs
        ``(k,)`` onto ``acc_x: (k, n)``, ``acc_u: (k, p)``.  Returns ``(diverged (k,) bool,
        control steps each took (k,), acc_x, acc_u)``; the states are the simulations'."""
        p = self._plant
        k, n, m = len(rows), p.n, p.p
        lay = native.layout(n, m)
        length = int(table[native.T_LEN])
        block = np.zeros((k, length))
        block[:, native.B_BOUND] = bound
        block[:, native.B_ACC] = accumulate
        block[:, lay["x"]:lay["x"] + n] = x
        block[:, lay["acc_x"]:lay["acc_x"] + n] = acc_x
        block[:, lay["acc_u"]:lay["acc_u"] + m] = acc_u
        block[:, lay["K"]:lay["end"]] = K.reshape(k, m * n)
        block[:, -2] = float(table.ctypes.data)
        block[:, -1] = native.MAGIC
        ud = self._userdata
        base = ud.shape[1] - length
        ud[rows, base:] = block
        try:
            with native.installed():
                self._sim.rollout(steps * p.frame_skip, record=(), ids=rows)
        except mujoco.batch.SimulationError as err:  # those simulations kept their state
            self._errors[err.ids] = True
        out = ud[rows, base:]
        return (out[:, native.B_STATUS] != 0, out[:, native.B_COUNT].astype(np.int64),
                out[:, lay["acc_x"]:lay["acc_x"] + n], out[:, lay["acc_u"]:lay["acc_u"] + m])

    def apply_forces(self, F: np.ndarray, rows: np.ndarray | None) -> None:
        at = (slice(None), self._plant.qvel_ids) if rows is None else \
            np.ix_(rows, self._plant.qvel_ids)
        self._qfrc[at] = F

    def park(self, rows: np.ndarray) -> None:
        p = self._plant
        self._qpos[np.ix_(rows, p.qpos_ids)] = p.qpos_eq[p.qpos_ids]
        self._qvel[np.ix_(rows, p.qvel_ids)] = 0.0

    def faulted(self) -> np.ndarray:
        return self._errors | (self._warning_count() > self._warnings0)


_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
"""The joint types that can be state coordinates (hinge first)."""


def skip_idle_stages(m: mujoco.MjModel) -> None:
    """Switch off the stages of ``mj_step`` that can never act on ``m``: collision detection
    when no two geoms can collide (no geom has both a non-zero ``contype`` and a partner
    whose ``conaffinity`` matches, and no explicit ``<pair>``), and the constraint solver
    when, besides, nothing else makes a constraint (no equality, no limited joint or tendon,
    no friction loss, no flex).  Such a stage finds nothing and changes no number (the
    engine's trajectories are bit-identical, tests/core/test_task_plants.py); skipping it makes
    each step about a quarter cheaper on the cart-poles."""
    D = mujoco.mjtDisableBit
    contype, conaffinity = m.geom_contype, m.geom_conaffinity
    can_collide = m.npair > 0 or bool(
        m.ngeom and (np.bitwise_and.outer(contype, conaffinity) != 0).any())
    if can_collide:
        return
    m.opt.disableflags |= int(D.mjDSBL_CONTACT)
    limited = (m.njnt and np.any(m.jnt_limited)) or (m.ntendon and np.any(m.tendon_limited))
    friction = (m.nv and np.any(m.dof_frictionloss)) or (
        m.ntendon and np.any(m.tendon_frictionloss))
    if not (m.neq or limited or friction or m.nflex):
        m.opt.disableflags |= int(D.mjDSBL_CONSTRAINT)


class MujocoPlant(Plant):
    """A MuJoCo model as a plant: state ``[qpos − qpos_eq, qvel]`` of ``joints``, input
    ``ctrl − ctrl_eq`` of ``actuators``.

    Args:
      path: MJCF file.
      joints: names of the hinge or slide joints that make up the state, in order; they
        must cover every degree of freedom (default: all joints, in model order).
      actuators: names of the actuators that make up the input (default: all).
      dt: physics time step (s); ``None`` keeps the model's ``opt.timestep``.
      name: the plant's registry name.
      keyframe: keyframe whose ``qpos`` is the equilibrium guess (default:
        :data:`EQUILIBRIUM_KEY` if present, else ``qpos0``).
      frame_skip: physics steps per control step; the plant's ``dt`` is their total.
      integrator: used instead of RK4 (one of :data:`INTEGRATORS`); a model that does not
        use RK4 keeps its own unless this is given.
      edit: ``edit(model)`` changes the compiled model in place before the equilibrium is
        computed (the model errors of :mod:`hybridpg_mj.plants.model_error`).
    """

    def __init__(
        self,
        path: str | Path,
        joints: tuple[str, ...] | None = None,
        actuators: tuple[str, ...] | None = None,
        dt: float | None = None,
        name: str = "mujoco",
        *,
        keyframe: str | None = None,
        frame_skip: int = 1,
        integrator: str | None = None,
        edit=None,
    ):
        # top to bottom, in the order the model is read: every check of a user's MJCF names
        # what is wrong in one line
        self.name = name
        self.path = Path(path)
        self.model_sha256 = hashlib.sha256(self.path.read_bytes()).hexdigest() \
            if self.path.is_file() else None
        """sha256 of the MJCF file (what a cached ``K*`` of this plant is keyed by)."""
        self.model = m = load_model(path, user_data=True)
        # a simulation whose accelerations blow up keeps its non-finite state (the engine's
        # bound finds it) instead of being reset to qpos0 and going on as if nothing happened
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.notices: list[str] = []
        where = str(self.path.name)
        self._set_integration(dt, integrator, where)
        if edit is not None:
            edit(m)
        skip_idle_stages(m)
        self._check_actuation(frame_skip, where)
        jids, aids = self._state_and_input(joints, actuators, where)
        self.dt = float(m.opt.timestep) * self.frame_skip
        self._set_equilibrium(keyframe, where)
        lo, hi = self._input_box(aids)
        if np.isfinite(lo).any() or np.isfinite(hi).any():
            self.input_limits = (lo, hi)
        self._cache: dict[tuple[int, int], MujocoSimulator] = {}

    def _set_integration(self, dt: float | None, integrator: str | None, where: str) -> None:
        """The physics step and the integrator (RK4, which mjd_transitionFD does not
        support, becomes Euler or ``integrator``, with a notice)."""
        m = self.model
        if dt is not None:
            m.opt.timestep = dt
        if integrator is not None and integrator not in INTEGRATORS:
            raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                             f"{integrator!r}")
        if int(m.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_RK4):
            chosen = integrator or "Euler"
            self.notices.append(f"{where} uses RK4, which mjd_transitionFD does not support: "
                                f"linearising and simulating with {chosen} instead (--integrator "
                                f"to choose)")
            m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{chosen.upper()}")
        elif integrator is not None:
            m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")

    def _check_actuation(self, frame_skip: int, where: str) -> None:
        """An actuator without activation states, a frame skip in range, and only hinge and
        slide joints."""
        m = self.model
        if m.nu == 0:
            raise InputError(f"{where}: the model has no actuator: nothing can control it")
        if m.na:
            raise InputError(f"{where}: actuators with activation states (na = {m.na}) are "
                             f"not supported: the state would not be [qpos, qvel]")
        if not 1 <= int(frame_skip) <= 1000:
            raise InputError(f"frame_skip must be in [1, 1000], got {frame_skip}")
        self.frame_skip = int(frame_skip)
        for i in range(m.njnt):
            if int(m.jnt_type[i]) not in _ONE_DOF:
                kind = mujoco.mjtJoint(m.jnt_type[i]).name[6:].lower()
                raise InputError(f"{where}: joint {_name(m, 'joint', i)!r} is a {kind} joint; "
                                 f"only hinge and slide joints can be state coordinates")

    def _state_and_input(self, joints, actuators, where: str) -> tuple[list[int], list[int]]:
        """The state's joints (covering every degree of freedom) and the input's actuators,
        looked up by name: their ids, and the plant's sizes and index arrays."""
        m = self.model
        jids = (list(range(m.njnt)) if joints is None
                else _lookup(m, "joint", joints, where))
        self.joints = tuple(_name(m, "joint", j) for j in jids)
        covered = {int(m.jnt_dofadr[j]) for j in jids}
        if len(covered) != m.nv:
            missing = [_name(m, "joint", j) for j in range(m.njnt) if j not in jids]
            raise InputError(f"{where}: the joints {list(self.joints)} give {2 * len(covered)} "
                             f"of the model's {2 * m.nv} states; missing: {missing} (the state "
                             f"must cover every degree of freedom)")
        aids = (list(range(m.nu)) if actuators is None
                else _lookup(m, "actuator", actuators, where))
        self.actuators = tuple(_name(m, "actuator", a) for a in aids)
        self.ctrl_ids = np.array(aids, dtype=int)
        self.qpos_ids = np.array([m.jnt_qposadr[j] for j in jids], dtype=int)
        self.qvel_ids = np.array([m.jnt_dofadr[j] for j in jids], dtype=int)
        self.joint_types = tuple("hinge" if int(m.jnt_type[j]) == _ONE_DOF[0] else "slide"
                                 for j in jids)
        self.nq = len(jids)
        self.n = 2 * self.nq
        self.p = len(aids)
        return jids, aids

    def _set_equilibrium(self, keyframe: str | None, where: str) -> None:
        """The equilibrium ``qpos_eq``, ``ctrl_eq``, sought from ``keyframe``, the model's
        :data:`EQUILIBRIUM_KEY` keyframe, or ``qpos0``."""
        m = self.model
        guess = m.qpos0.copy()
        if keyframe is not None or any(m.key(k).name == EQUILIBRIUM_KEY for k in range(m.nkey)):
            key = keyframe or EQUILIBRIUM_KEY
            names = [m.key(k).name for k in range(m.nkey)]
            if key not in names:
                raise InputError(f"{where}: no keyframe named {key!r} (keyframes: "
                                 f"{', '.join(names) or 'none'})")
            guess = m.key(key).qpos.copy()
        elif m.nkey:
            names = ", ".join(m.key(k).name or f"#{k}" for k in range(m.nkey))
            self.notices.append(f"{where} has keyframes ({names}) but none named "
                                f"{EQUILIBRIUM_KEY!r}: the equilibrium is sought from qpos0 (set "
                                f"task.keyframe=NAME to start from one)")
        self.keyframe = keyframe
        qpos_eq, ctrl_eq, shift = find_equilibrium(m, guess, self.ctrl_ids, where)
        self.qpos_eq = qpos_eq
        self.ctrl_eq = np.zeros(m.nu)
        self.ctrl_eq[self.ctrl_ids] = ctrl_eq
        self.u_eq = ctrl_eq
        self.equilibrium_shift = shift

    def _input_box(self, aids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)``: the box of applied inputs in deviation coordinates (the control
        range, and a motor's force range; ±inf where there is none)."""
        m = self.model
        lo, hi = np.full(self.p, -np.inf), np.full(self.p, np.inf)
        for k, a in enumerate(aids):
            if m.actuator_ctrllimited[a]:
                lo[k], hi[k] = m.actuator_ctrlrange[a]
            gain, bias = m.actuator_gainprm[a, 0], m.actuator_biasprm[a, :3]
            gear = m.actuator_gear[a, 0]
            simple = (int(m.actuator_gaintype[a]) == 0 and int(m.actuator_biastype[a]) == 0
                      and not bias.any() and gain * gear != 0)
            if m.actuator_forcelimited[a] and simple:  # force = gain * ctrl (a motor)
                f_lo, f_hi = np.sort(np.array(m.actuator_forcerange[a]) / gain)
                lo[k], hi[k] = max(lo[k], f_lo), min(hi[k], f_hi)
        return lo - self.u_eq, hi - self.u_eq

    def state_names(self) -> list[str]:
        units = {"hinge": ("rad", "rad/s"), "slide": ("m", "m/s")}
        pairs = list(zip(self.joints, self.joint_types, strict=True))
        return ([f"{j} [{units[t][0]}]" for j, t in pairs]
                + [f"{j}_dot [{units[t][1]}]" for j, t in pairs])

    def input_names(self) -> list[str]:
        return list(self.actuators)

    def simulator(self, batch: int, threads: int | None = None) -> MujocoSimulator:
        """A cached ``mujoco.batch.Batch`` of ``batch`` simulations on ``threads`` threads
        (None: the cores this process may run on, as ``taskset`` or a scheduler set them)."""
        key = (batch, int(threads or available_cores()))
        if key not in self._cache:
            if len(self._cache) >= 4:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = MujocoSimulator(self, batch, key[1])
        return self._cache[key]

    def transition_matrices(self, eps: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        """Discrete ``(A: (n, n), B: (n, p))`` at the equilibrium by ``mjd_transitionFD``.

        MuJoCo's tangent state is ``[dqpos, dqvel]`` of all dofs; the rows and columns of
        our joints are picked out by name.  Centred differences, step ``eps``.  With
        ``frame_skip = k`` (input held): ``A_k = A^k``, ``B_k = Σ_{i<k} A^i B`` (exact for
        the Jacobian of k steps at a fixed point).
        """
        m = self.model
        data = mujoco.MjData(m)
        data.qpos[:] = self.qpos_eq
        data.ctrl[:] = self.ctrl_eq
        mujoco.mj_forward(m, data)
        nx = 2 * m.nv + m.na
        A = np.zeros((nx, nx))
        B = np.zeros((nx, m.nu))
        mujoco.mjd_transitionFD(m, data, eps, True, A, B, None, None)
        rows = np.concatenate([self.qvel_ids, m.nv + self.qvel_ids])  # hinge/slide: dq = dqpos
        A, B = A[np.ix_(rows, rows)], B[np.ix_(rows, self.ctrl_ids)]
        if self.frame_skip > 1:
            Ak, Bk = np.eye(self.n), np.zeros_like(B)
            for _ in range(self.frame_skip):
                Bk = A @ Bk + B
                Ak = A @ Ak
            A, B = Ak, Bk
        return A, B

    def describe(self) -> dict:
        out = {
            **super().describe(),
            "mjcf": self.path.name,
            "mjcf_path": str(self.path),
            "integrator": mujoco.mjtIntegrator(self.model.opt.integrator).name,
            "physics_dt": float(self.model.opt.timestep),
            "frame_skip": self.frame_skip,
            "joints": list(self.joints),
            "actuators": list(self.actuators),
            "qpos_eq": self.qpos_eq[self.qpos_ids],
            "ctrl_eq": self.u_eq,
            "equilibrium_shift": self.equilibrium_shift,
            "mujoco": mujoco.__version__,
        }
        if self.input_limits is not None:
            out["input_limits"] = [list(self.input_limits[0]), list(self.input_limits[1])]
        if self.notices:
            out["notices"] = list(self.notices)
        return out


@contextlib.contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """MuJoCo's warnings (printed to stdout by default, e.g. "Nan, Inf or huge value in
    QACC") collected into the yielded list instead.  The rollout engine already counts
    them per rollout as divergence (:meth:`MujocoSimulator.faulted`), so the CLI prints
    one summary notice rather than one line per failing gain."""
    seen: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(seen.append)
    try:
        yield seen
    finally:
        mujoco.set_mju_user_warning(previous)
