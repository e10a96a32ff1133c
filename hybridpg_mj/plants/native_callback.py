"""The native control callback of :mod:`hybridpg_mj.plants.native`, compiled by numba.

A separate module, imported only when the native feedback is first used: importing numba
costs 0.2 s.  :func:`feedback` is one plain function (numba compiles it to one C function);
its offsets and layout constants are :mod:`~hybridpg_mj.plants.native`'s.
"""

from __future__ import annotations

import ctypes

import numpy as np
from llvmlite import ir
from numba import cfunc, types
from numba.extending import intrinsic

from hybridpg_mj.plants.native_layout import (
    B_ACC,
    B_BOUND,
    B_COUNT,
    B_DATA,
    B_PHASE,
    B_STATUS,
    D_CTRL,
    D_QPOS,
    D_QVEL,
    D_USERDATA,
    D_WARNING,
    M_NUSERDATA,
    MAGIC,
    REPORT,
    STOP_CODE,
    T_DATA,
    T_DIAGQ,
    T_DIAGR,
    T_FORWARD,
    T_HOLD,
    T_LEN,
    T_NJ,
    T_NQ,
    T_NR,
    T_P,
    TABLE_MAGIC,
    TRAILER,
    W_BADCTRL,
)


@intrinsic
def address(typingctx, ptr):
    """A pointer as an int64."""
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))
    return types.int64(ptr), codegen


def _cast(kind):
    @intrinsic
    def cast(typingctx, a):
        ret = types.CPointer(kind)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(ret))
        return ret(types.int64), codegen
    return cast


f64, i64, i32 = _cast(types.float64), _cast(types.int64), _cast(types.int32)
"""An int64 address as a pointer to float64, int64 or int32."""


@intrinsic
def call2(typingctx, fn, a, b):
    """Call the C function ``void (*)(void*, void*)`` at the int64 address ``fn``."""
    def codegen(context, builder, signature, args):
        ptr = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [ptr, ptr])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.bitcast(args[1], ptr), builder.bitcast(args[2], ptr)])
        return context.get_dummy_value()
    return types.void(types.int64, a, b), codegen


def build(cache: bool):
    """The numba cfunc ``void (*)(const mjModel*, mjData*)`` of :func:`feedback` (a
    module-level function, so that numba's disk cache finds it again); ``ValueError`` if a
    cached build was made with other offsets."""
    cb = cfunc(types.void(types.voidptr, types.voidptr), cache=cache, nopython=True)(feedback)
    buf = np.zeros(len(REPORT))
    cb.ctypes(None, ctypes.c_void_p(buf.ctypes.data))
    if not np.array_equal(buf, np.array(REPORT, dtype=float)):
        raise ValueError(f"a cached build has offsets {buf.tolist()}, the headers "
                         f"{list(REPORT)}")
    return cb


def feedback(m_, d_):  # noqa: C901  (one body: numba compiles it to one C function)
    """The control callback (see the module docstring): ``u`` and the stage costs as
    :meth:`hybridpg_mj.rollout.ClosedLoop.run` computes them, in the same order."""
    m = address(m_)
    d = address(d_)
    if m == 0:  # self-report: the offsets compiled in, into the buffer at d
        out = f64(d)
        for i in range(len(REPORT)):
            out[i] = REPORT[i]
        return
    nud = i64(m + M_NUSERDATA)[0]
    if nud < TRAILER + B_DATA:
        return
    ud = f64(i64(d + D_USERDATA)[0])
    if ud[nud - 1] != MAGIC:
        return
    tb = f64(np.int64(ud[nud - 2]))
    if tb[0] != TABLE_MAGIC:
        return
    nj = np.int64(tb[T_NJ])
    p = np.int64(tb[T_P])
    hold = np.int64(tb[T_HOLD])
    n = 2 * nj
    b = nud - np.int64(tb[T_LEN])  # the block: ud[b + ...]
    if b < 0:
        return
    phase = np.int64(ud[b + B_PHASE])
    ud[b + B_PHASE] = float((phase + 1) % hold)
    if phase != 0:
        return  # zero-order hold: ctrl keeps the value of the control step
    o_qid = T_DATA
    o_vid = o_qid + nj
    o_cid = o_vid + nj
    o_qeq = o_cid + p
    o_ceq = o_qeq + nj
    o_lo = o_ceq + p
    o_hi = o_lo + p
    o_q = o_hi + p
    nq_pairs = np.int64(tb[T_NQ])
    o_r = o_q + (n if tb[T_DIAGQ] != 0 else 3 * nq_pairs)
    x = b + B_DATA  # the block's scratch rows: x (n), u (p), out (max(n, p))
    u = x + n
    out = u + p
    ax = out + max(n, p)
    au = ax + n
    kk = au + p
    ctrl = f64(i64(d + D_CTRL)[0])
    if ud[b + B_STATUS] != 0:  # diverged earlier in this call: the equilibrium's input
        for i in range(p):
            ctrl[np.int64(tb[o_cid + i])] = tb[o_ceq + i]
        return
    if ud[b + B_COUNT] > 0:  # the state after a step of this call: within the bound?
        # (at the first control step of a call x is the engine's own, written in the block:
        # a row just loaded starts from x0 itself, not from (x0 + qpos_eq) − qpos_eq)
        qpos = f64(i64(d + D_QPOS)[0])
        qvel = f64(i64(d + D_QVEL)[0])
        for j in range(nj):
            ud[x + j] = qpos[np.int64(tb[o_qid + j])] - tb[o_qeq + j]
            ud[x + nj + j] = qvel[np.int64(tb[o_vid + j])]
        bound = ud[b + B_BOUND]
        ok = True
        for j in range(n):
            if not abs(ud[x + j]) <= bound:  # False for NaN too
                ok = False
        if not ok:
            ud[b + B_STATUS] = 1.0
            w = i32(d + D_WARNING + 8 * W_BADCTRL)  # {int lastinfo; int number}
            w[0] = STOP_CODE
            w[1] = w[1] + 1  # a row of Batch.rollout whose warnings rise stops
            for i in range(p):
                ctrl[np.int64(tb[o_cid + i])] = tb[o_ceq + i]
            # the step in progress is the row's last: parked at the equilibrium and its
            # forward stages computed again there (mj_forward; this callback then only
            # writes ctrl_eq), so that it is not a step of a diverged state (which MuJoCo
            # would warn about: the numpy loop never steps a diverged row)
            qpos = f64(i64(d + D_QPOS)[0])
            qvel = f64(i64(d + D_QVEL)[0])
            for j in range(nj):
                qpos[np.int64(tb[o_qid + j])] = tb[o_qeq + j]
                qvel[np.int64(tb[o_vid + j])] = 0.0
            call2(np.int64(tb[T_FORWARD]), m_, d_)
            return
    for i in range(p):
        s = ud[kk + i * n] * ud[x]
        for j in range(1, n):
            s += ud[kk + i * n + j] * ud[x + j]
        v = -s
        if v < tb[o_lo + i]:  # np.clip(v, lo, hi)
            v = tb[o_lo + i]
        if v > tb[o_hi + i]:
            v = tb[o_hi + i]
        ud[u + i] = v
    if ud[b + B_ACC] != 0:
        if tb[T_DIAGQ] != 0:
            for j in range(n):
                ud[ax + j] += (ud[x + j] * ud[x + j]) * tb[o_q + j]
        else:
            for j in range(n):
                ud[out + j] = 0.0
            for k in range(nq_pairs):
                i = np.int64(tb[o_q + 3 * k])
                j = np.int64(tb[o_q + 3 * k + 1])
                ud[out + j] += (ud[x + i] * tb[o_q + 3 * k + 2]) * ud[x + j]
            for j in range(n):
                ud[ax + j] += ud[out + j]
        if tb[T_DIAGR] != 0:
            for i in range(p):
                ud[au + i] += (ud[u + i] * ud[u + i]) * tb[o_r + i]
        else:
            for i in range(p):
                ud[out + i] = 0.0
            for k in range(np.int64(tb[T_NR])):
                i = np.int64(tb[o_r + 3 * k])
                j = np.int64(tb[o_r + 3 * k + 1])
                ud[out + j] += (ud[u + i] * tb[o_r + 3 * k + 2]) * ud[u + j]
            for i in range(p):
                ud[au + i] += ud[out + i]
    for i in range(p):
        ctrl[np.int64(tb[o_cid + i])] = ud[u + i] + tb[o_ceq + i]
    ud[b + B_COUNT] += 1.0
