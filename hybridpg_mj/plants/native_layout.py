"""The layout the native feedback shares with its callback: the user-data block, the
constant table, and the ``mjModel``/``mjData`` field offsets (read from the headers in the
MuJoCo wheel).  No numba here: :mod:`hybridpg_mj.plants.native` and the callback
(:mod:`hybridpg_mj.plants.native_callback`) both read it.
"""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import mujoco
import numpy as np

MAGIC = 8388607.25
"""``userdata[nuserdata − 1]``: the callback acts only on a simulation that carries it."""
TABLE_MAGIC = 1.5e-323
"""``table[0]``: a denormal, never a plausible model value."""
STOP_CODE = 0x4B5A
"""``lastinfo`` of the warning the callback raises to stop a diverged row."""

# the block at the end of userdata, then the trailer [table address, MAGIC]:
#   bound, status, count, accumulate, phase, x (n), u (p), scratch (max(n, p)),
#   acc_x (n), acc_u (p), K (p n, row-major)
B_BOUND, B_STATUS, B_COUNT, B_ACC, B_PHASE, B_DATA = 0, 1, 2, 3, 4, 5
TRAILER = 2
# the table: [TABLE_MAGIC, nj, p, hold, block length, diag Q, diag R, pairs Q, pairs R,
# address of mj_forward, qpos_ids (nj), qvel_ids (nj), ctrl_ids (p), qpos_eq (nj),
# ctrl_eq (p), lo (p), hi (p), Q (n if diagonal, else 3 per pair: i, j, w), R (likewise)]
T_NJ, T_P, T_HOLD, T_LEN, T_DIAGQ, T_DIAGR, T_NQ, T_NR, T_FORWARD, T_DATA = range(1, 11)


def layout(n: int, p: int) -> dict[str, int]:
    """Offsets within the block of a plant of ``n`` states and ``p`` inputs."""
    o_x = B_DATA
    o_u = o_x + n
    o_out = o_u + p
    o_ax = o_out + max(n, p)
    o_au = o_ax + n
    o_k = o_au + p
    return {"x": o_x, "u": o_u, "out": o_out, "acc_x": o_ax, "acc_u": o_au, "K": o_k,
            "end": o_k + p * n}


def block_length(n: int, p: int) -> int:
    """Entries of userdata the native feedback needs for a plant of ``n`` states and ``p``
    inputs (the block and the trailer)."""
    return layout(n, p)["end"] + TRAILER


# ----------------------------------------------------------------------------- offsets


_INCLUDE = Path(mujoco.__file__).parent / "include" / "mujoco"
_SCALARS = {"mjtSize": ctypes.c_int64, "int": ctypes.c_int, "size_t": ctypes.c_size_t,
            "uintptr_t": ctypes.c_size_t, "mjtBool": ctypes.c_bool, "mjtNum": ctypes.c_double,
            "mjtByte": ctypes.c_ubyte, "float": ctypes.c_float}
_FIELD = re.compile(r"^\s*([A-Za-z_]\w*)\s*(\*?)\s*([A-Za-z_]\w*)\s*(?:\[([^\]]+)\])?\s*;")


def _struct_lines(text: str, name: str) -> list[str]:
    start = text.index(f"typedef struct {name} {{")
    out, depth = [], 0
    for line in text[start:].splitlines()[1:]:
        code = line.split("//")[0]
        if "{" in code:
            depth += 1
        if "}" in code:
            if depth == 0:
                break
            depth -= 1
        if depth == 0:
            out.append(code)
    return out


def _structure(text: str, name: str, typemap: dict, consts: dict, stop: str | None = None):
    fields = []
    for code in _struct_lines(text, name):
        mt = _FIELD.match(code)
        if not mt:
            if code.strip():
                raise ValueError(f"cannot read a field of {name}: {code.strip()!r}")
            continue
        typ, star, field, dim = mt.groups()
        ct = ctypes.c_void_p if star else typemap[typ]
        if dim:
            ct = ct * int(eval(dim, {"__builtins__": {}}, consts))  # a constant expression
        fields.append((field, ct))
        if field == stop:
            break
    else:
        if stop is not None:
            raise ValueError(f"no field {stop} in {name}")
    return type(name, (ctypes.Structure,), {"_fields_": fields})


def header_offsets() -> dict[str, int]:
    """Byte offsets of the fields the callback reads, from the wheel's ``mjdata.h`` and
    ``mjmodel.h``."""
    data_h = (_INCLUDE / "mjdata.h").read_text()
    model_h = (_INCLUDE / "mjmodel.h").read_text()
    consts = {k: getattr(mujoco, k) for k in dir(mujoco)
              if k.startswith("mjN") and isinstance(getattr(mujoco, k), int)}
    consts["mjNWARNING"] = int(mujoco.mjtWarning.mjNWARNING)
    consts["mjNTIMER"] = int(mujoco.mjtTimer.mjNTIMER)
    typemap = dict(_SCALARS)
    for s in ("mjSolverStat", "mjWarningStat", "mjTimerStat"):
        typemap[s] = _structure(data_h, s + "_", typemap, consts)
    if ctypes.sizeof(typemap["mjWarningStat"]) != 8:
        raise ValueError("mjWarningStat is not {int lastinfo; int number}")
    D = _structure(data_h, "mjData_", typemap, consts, stop="userdata")
    M = _structure(model_h, "mjModel_", typemap, consts, stop="nuserdata")
    return {"d_qpos": D.qpos.offset, "d_qvel": D.qvel.offset, "d_ctrl": D.ctrl.offset,
            "d_userdata": D.userdata.offset, "d_warning": D.warning.offset,
            "m_nuserdata": M.nuserdata.offset}


def check_offsets(m: mujoco.MjModel, d: mujoco.MjData, off: dict[str, int]) -> None:
    """``ValueError`` unless the offsets hold what the live structures hold: the pointers
    of ``mjData``'s arrays are the numpy arrays' addresses, the warnings and ``nuserdata``
    their values."""
    for f in ("qpos", "qvel", "ctrl", "userdata"):
        got = ctypes.c_uint64.from_address(d._address + off["d_" + f]).value
        if got != getattr(d, f).ctypes.data:
            raise ValueError(f"mjData.{f} is not at byte {off['d_' + f]}")
    nw = int(mujoco.mjtWarning.mjNWARNING)
    w = np.frombuffer((ctypes.c_int * (2 * nw)).from_address(d._address + off["d_warning"]),
                      dtype=np.int32).reshape(-1, 2)
    if not np.array_equal(w, [[x.lastinfo, x.number] for x in d.warning]):
        raise ValueError("mjData.warning is not where the header says")
    if ctypes.c_int64.from_address(m._address + off["m_nuserdata"]).value != m.nuserdata:
        raise ValueError("mjModel.nuserdata is not where the header says")


# ----------------------------------------------------------------------------- the callback


try:
    _OFFSETS: dict[str, int] | None = header_offsets()
    _HEADERS_ERROR = ""
except (OSError, ValueError, KeyError, SyntaxError, NameError) as _err:  # another layout
    _OFFSETS, _HEADERS_ERROR = None, f"{type(_err).__name__}: {_err}"
_O = _OFFSETS or {k: -1 for k in ("d_qpos", "d_qvel", "d_ctrl", "d_userdata", "d_warning",
                                  "m_nuserdata")}
D_QPOS, D_QVEL, D_CTRL = _O["d_qpos"], _O["d_qvel"], _O["d_ctrl"]
D_USERDATA, D_WARNING, M_NUSERDATA = _O["d_userdata"], _O["d_warning"], _O["m_nuserdata"]
W_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)
REPORT = (D_QPOS, D_QVEL, D_CTRL, D_USERDATA, D_WARNING, M_NUSERDATA, W_BADCTRL)
"""The offsets the callback is compiled with (a cached build reports its own)."""
