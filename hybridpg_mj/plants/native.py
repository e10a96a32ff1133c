"""Feedback inside MuJoCo's own loop: ``u = -K x`` as a native control callback.

The rollout engine (:mod:`hybridpg_mj.rollout`) computes ``u = -K x`` in numpy between
``mujoco.batch.Batch.step`` calls: one call per control step, which runs at 0.6-0.8 of
MuJoCo's open loop.  This module moves the feedback into C: a function compiled at run time
by numba (``numba.cfunc``, no compiler needed at install time) is installed as MuJoCo's
``mjcb_control``; MuJoCo calls it in every ``mj_step``, in the batch's own threads, and a
whole chunk of control steps is one ``Batch.rollout`` call.

What the callback does, per simulation and control step, is exactly what the numpy loop of
:meth:`hybridpg_mj.rollout.ClosedLoop.run` does, in the same order of floating-point
operations (so the numbers are the same, bit for bit):

* ``x = [qpos[qpos_ids] − qpos_eq, qvel[qvel_ids]]``; from the second control step of a call
  on, a row with ``|x_i| > bound`` (or not finite) has *diverged*: it is stopped (its warning
  counter is raised, which stops a row of ``Batch.rollout``) and its input is ``ctrl_eq``;
* ``u = clip(−(((K₀ x₀ + K₁ x₁) + K₂ x₂) + …), lo, hi)``, ``ctrl[ctrl_ids] = u + ctrl_eq``,
  held for ``frame_skip`` physics steps (zero-order hold);
* where the row accumulates, the per-coordinate stage costs ``(x_j x_j) w_j`` (diagonal Q),
  or ``Σ (x_i w_ij) x_j`` in the numpy loop's order of pairs, and the same of ``u`` with R;
* a counter of the control steps it took while alive.

Everything it reads is in the simulation's ``mjData.userdata``: a block at its end (the
model's own user data before it is left alone) and, at the very end, a magic number and the
address of a constant table (the plant's indices, equilibrium, input box and weights).  A
simulation whose user data does not carry the magic number is left alone, so the callback is
harmless to any other simulation; it is installed only for the duration of a native call,
under :data:`LOCK`, which the engine's Python-stepped calls take too.  Field offsets of
``mjModel``/``mjData`` are read from the headers in the MuJoCo wheel and checked against the
live structures once, and the compiled callback reports the offsets it was built with (a
cached build for another MuJoCo is rebuilt).  Where numba is missing or any check fails,
:func:`status` says why and the engine keeps its numpy loop.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import threading
from collections.abc import Iterator

import mujoco
import numpy as np

from hybridpg_mj.plants.native_layout import (  # noqa: F401  (the layout, re-exported)
    _HEADERS_ERROR,
    _OFFSETS,
    B_ACC,
    B_BOUND,
    B_COUNT,
    B_DATA,
    B_PHASE,
    B_STATUS,
    MAGIC,
    STOP_CODE,
    T_LEN,
    TABLE_MAGIC,
    TRAILER,
    block_length,
    check_offsets,
    header_offsets,
    layout,
)

LOCK = threading.RLock()
"""Held while the callback is installed, and by every Python-stepped call of a batch: a
Python-controlled step never runs while the native callback is installed."""

_PROBE = """<mujoco><size nuserdata="3"/><worldbody><body><joint name="j" type="slide"/>
<geom size="0.1"/></body></worldbody><actuator><motor joint="j"/></actuator></mujoco>"""
"""A model with every array the callback reads non-empty (an empty array's address is
not its field's pointer)."""

_STATE: dict = {}
"""``callback`` (the cfunc) or ``reason`` (why there is none), found once per process."""


_NUMPY_LOOP = contextvars.ContextVar("numpy_loop", default=False)


@contextlib.contextmanager
def numpy_loop() -> Iterator[None]:
    """Within the block the engine runs its numpy loop (for comparisons: ``hybridpg
    bench`` times both; the numbers are the same)."""
    token = _NUMPY_LOOP.set(True)
    try:
        yield
    finally:
        _NUMPY_LOOP.reset(token)


def status() -> str | None:
    """``None`` if the native callback is ready (built, offsets checked on a live model),
    else one line saying why the engine keeps its numpy loop (``HYBRIDPG_ENGINE=python``
    or :func:`numpy_loop` ask for that loop)."""
    if _NUMPY_LOOP.get():
        return "the numpy loop was asked for"
    if os.environ.get("HYBRIDPG_ENGINE", "").lower() == "python":
        return "HYBRIDPG_ENGINE=python"
    if "reason" in _STATE:
        return _STATE["reason"]
    if "callback" not in _STATE:
        try:
            if _OFFSETS is None:
                raise ValueError(f"the MuJoCo headers cannot be read ({_HEADERS_ERROR})")
            probe = mujoco.MjModel.from_xml_string(_PROBE)
            check_offsets(probe, mujoco.MjData(probe), _OFFSETS)
            from hybridpg_mj.plants import native_callback  # imports numba (0.2 s)

            try:
                cb = native_callback.build(cache=True)
            except ValueError:  # a cached build of another MuJoCo: build it afresh
                cb = native_callback.build(cache=False)
            _STATE["forward"] = mj_forward_address()
            _STATE["callback"] = cb
        except Exception as err:  # noqa: BLE001  (numba absent or broken: the numpy loop)
            _STATE["reason"] = f"{type(err).__name__}: {' '.join(str(err).split())[:200]}"
            return _STATE["reason"]
    return None


def mj_forward_address() -> int:
    """The address of ``mj_forward`` in the MuJoCo library the bindings loaded (the callback
    calls it to park a diverged row)."""
    import ctypes
    from pathlib import Path

    libs = sorted(Path(mujoco.__file__).parent.glob("libmujoco.*"))
    libs = [p for p in libs if "filament" not in p.name]
    if not libs:
        raise ValueError("no libmujoco in the mujoco package")
    fn = ctypes.CDLL(str(libs[0])).mj_forward
    return int(ctypes.cast(fn, ctypes.c_void_p).value)


@contextlib.contextmanager
def installed() -> Iterator[None]:
    """The callback as ``mjcb_control`` for the block, under :data:`LOCK`; whatever was
    installed before is put back."""
    cb = _STATE["callback"]
    with LOCK:
        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(cb.ctypes)
        try:
            yield
        finally:
            mujoco.set_mjcb_control(previous)


# ----------------------------------------------------------------------------- the table

_TABLES: list[np.ndarray] = []
"""Every table handed out, kept for the life of the process: an address in a simulation's
user data never dangles."""


def weights(W: np.ndarray) -> tuple[bool, np.ndarray]:
    """``(diagonal, entries)`` of a weight matrix as the callback reads it: its diagonal, or
    ``(i, j, w)`` for every non-zero entry in the order of the numpy loop's pairs."""
    W = np.asarray(W, float)
    if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
        return True, np.diag(W).copy()
    pairs = [(i, j, W[i, j]) for j in range(W.shape[0]) for i in range(W.shape[0]) if W[i, j]]
    return False, np.array(pairs, dtype=float).ravel()


def table(qpos_ids, qvel_ids, ctrl_ids, qpos_eq, ctrl_eq, lo, hi, hold: int, Q, R) -> np.ndarray:
    """The constant table of one plant and one pair of weights (kept alive)."""
    nj, p = len(qpos_ids), len(ctrl_ids)
    dq, wq = weights(Q)
    dr, wr = weights(R)
    head = [TABLE_MAGIC, nj, p, int(hold), block_length(2 * nj, p), float(dq), float(dr),
            0 if dq else len(wq) // 3, 0 if dr else len(wr) // 3, float(_STATE["forward"])]
    t = np.concatenate([head, qpos_ids, qvel_ids, ctrl_ids, qpos_eq, ctrl_eq, lo, hi, wq, wr]
                       ).astype(np.float64)
    _TABLES.append(t)
    return t
