"""Independent audit of the verdict on random cart-pole gains, against plain ``mujoco``.

    python runners/audit_verdict.py [--gains 5000] [--horizon-s 400] [--long-s 4000]
                                    [--seed 0] [--engine rollout|mjstep] [--out FILE.jsonl]
    python runners/audit_verdict.py --quick        # 100 gains, 200 s (the tests)

Nothing of the project's engine is used for the reference: this file loads
``models/cartpole.xml`` itself (``mujoco.MjModel.from_xml_path``), finds the joints
``slider``, ``hinge`` and the actuator ``force`` by name, and closes the loop in its own
numpy: ``x = [qpos − qpos_eq, qvel]``, ``u = −K x``, ``ctrl = ctrl_eq + u`` clipped to the
actuator's ``ctrlrange`` (and a motor's ``forcerange``) when it is limited, one
``mj_step`` per control step (the card has no frame skip), the model's time step and its
integrator (Euler; RK4 would be switched to Euler, as the project does).  Two steppers,
which must agree: ``mjstep`` (one ``MjData`` per gain, ``mujoco.mj_step`` in a Python loop)
and ``rollout`` (``mujoco.rollout`` with ``nstep = 1`` on the whole batch, its state fed
back every step: a closed loop, stepped in C on ``--threads`` threads).  ``ρ(A − BK)``
comes from this file's own ``mujoco.mjd_transitionFD`` (centred) at the equilibrium and
its own discrete Riccati solution (scipy) gives K_lin.  Before the audit the runner
checks that its loop and ``hybridpg cost`` agree on C(K_lin) to 1e-9 relative (exit 2 if
not).

Gains (own ``numpy`` Generator, ``--seed``): half uniform in the paper's box restricted to
ρ < 1.03 (the hard boundary region), half ``K_lin · exp(0.7 N(0, 1))`` per entry.

Reference, per gain, from the paper's x0 with ``‖x‖`` sampled every second:

* ``fails``: diverged (non-finite, ``‖x‖ > 1e6 ‖x0‖``, or MuJoCo reset the simulation),
  or ρ ≥ 1, or settled on a non-origin set: within 1e-3 ‖x0‖ of a closed-loop
  equilibrium ``(−K_φ kπ / K_y, kπ, 0, 0)``, ``k ≠ 0`` (pole hanging, or upright after a
  full turn) that is locally attracting, or a norm envelope that neither shrinks nor
  grows (max and min of the last tenth of the horizon within 1 % of the tenth before);
* ``converges``: ``‖x_end‖ ≤ 1e-3 ‖x0‖`` and shrinking (the last tenth's max below the
  previous tenth's, or ``‖x_end‖ ≤ 1e-12 ‖x0‖``);
* ``undecided``: neither.

All gains get ``--horizon-s``; those with ``|ρ − 1| < 1e-3`` (slow) or undecided then are
continued to ``--long-s`` and judged there.  The project's verdict (``judge`` as ``hybridpg
cost`` calls it) on the same gains is compared: *false stabilised* (project: stabilising;
reference: fails) and *converging called failed* (project: a failure class; reference:
converges), with the K of each disagreement (JSON lines to ``--out``), and
``max |ρ_project − ρ_own|``.
"""

from __future__ import annotations

import argparse
import collections
import json
import subprocess
import sys
import time
from pathlib import Path

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import mujoco
    import numpy as np
    import scipy.linalg
    from mujoco import rollout as mj_rollout
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "cartpole.xml"
JOINTS = ("slider", "hinge")
ACTUATORS = ("force",)
if MISSING is None:  # the constants that need numpy and mujoco
    X0 = np.array([0.8, 0.8, 0.2, 0.2])
    Q, R = np.eye(4), np.eye(1)
    FAULTS = tuple(int(getattr(mujoco.mjtWarning, f"mjWARN_BAD{w}"))
                   for w in ("QPOS", "QVEL", "QACC", "CTRL"))
    """The warnings of a simulation that MuJoCo reset (bad qpos, qvel, qacc, ctrl)."""
    FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
BOX = ((-15.0, 0.0), (0.0, 15.0), (-15.0, 0.0), (0.0, 15.0))
"""The paper's model-free box of the cart-pole (Section 4.2)."""
COST_S = 100.0
"""Horizon of C(K) (the cart-pole card's)."""
BOUND = 1e6
"""``‖x‖ > BOUND ‖x0‖`` is divergence."""
FD_EPS = 1e-6
MAX_RECHECK = 200
"""Disagreements re-judged under rounding-level changes."""


def log(msg: str) -> None:
    print(msg, flush=True)


# ----------------------------------------------------------------------------- the plant


class CartPole:
    """The MJCF model, its equilibrium, input box and linearisation, read directly."""

    def __init__(self, path: Path = MODEL):
        m = self.model = mujoco.MjModel.from_xml_path(str(path))
        if m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4:  # the project's rule
            m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        self.integrator = mujoco.mjtIntegrator(m.opt.integrator).name
        self.dt = float(m.opt.timestep)
        jids = [m.joint(name).id for name in JOINTS]
        self.qpos_ids = np.array([m.jnt_qposadr[j] for j in jids])
        self.qvel_ids = np.array([m.jnt_dofadr[j] for j in jids])
        self.act_ids = np.array([m.actuator(name).id for name in ACTUATORS])
        self.n, self.p = 2 * len(jids), len(self.act_ids)
        assert m.nv == len(jids) and m.na == 0, "the state must be [qpos, qvel] of all dofs"
        # equilibrium: the model's qpos0 at rest with zero input must be one
        self.qpos_eq = m.qpos0.copy()
        self.ctrl_eq = np.zeros(m.nu)
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos_eq
        mujoco.mj_forward(m, d)
        assert np.abs(d.qacc).max() < 1e-12, "qpos0 is not an equilibrium of this model"
        # applied-input box, in ctrl units
        lo, hi = np.full(m.nu, -np.inf), np.full(m.nu, np.inf)
        for a in range(m.nu):
            if m.actuator_ctrllimited[a]:
                lo[a], hi[a] = m.actuator_ctrlrange[a]
            if m.actuator_forcelimited[a] and m.actuator_gaintype[a] == 0 \
                    and m.actuator_biastype[a] == 0:
                f = np.sort(m.actuator_forcerange[a] / m.actuator_gainprm[a, 0])
                lo[a], hi[a] = max(lo[a], f[0]), min(hi[a], f[1])
        self.ctrl_lo, self.ctrl_hi = lo, hi
        self.limited = bool(np.isfinite(lo).any() or np.isfinite(hi).any())

    def linearise(self, qpos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` of one step at rest at ``qpos`` (default: the equilibrium), input 0."""
        m = self.model
        d = mujoco.MjData(m)
        d.qpos[:] = self.qpos_eq if qpos is None else qpos
        d.ctrl[:] = self.ctrl_eq
        mujoco.mj_forward(m, d)
        A = np.zeros((2 * m.nv, 2 * m.nv))
        B = np.zeros((2 * m.nv, m.nu))
        mujoco.mjd_transitionFD(m, d, FD_EPS, True, A, B, None, None)
        rows = np.concatenate([self.qvel_ids, m.nv + self.qvel_ids])
        return A[np.ix_(rows, rows)], B[np.ix_(rows, self.act_ids)]

    def applied(self, U: np.ndarray) -> np.ndarray:
        """``(b, nu)`` ctrl for deviations ``U: (b, p)``, clipped as MuJoCo would."""
        ctrl = np.tile(self.ctrl_eq, (len(U), 1))
        ctrl[:, self.act_ids] += U
        if self.limited:
            np.clip(ctrl, self.ctrl_lo, self.ctrl_hi, out=ctrl)
        return ctrl


def spectral_radius(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``ρ(A − B K)`` of ``K: (b, p, n)``."""
    return np.abs(np.linalg.eigvals(A[None] - B[None] @ K)).max(axis=1)


def dlqr(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


# ----------------------------------------------------------------------------- steppers


class MjStepEngine:
    """One ``MjData`` per gain, ``mujoco.mj_step`` in a Python loop."""

    def __init__(self, plant: CartPole, b: int, threads: int = 1):
        self.plant, self.m = plant, plant.model
        self.datas = [mujoco.MjData(self.m) for _ in range(b)]

    def set_state(self, X: np.ndarray) -> None:
        pl = self.plant
        for d, x in zip(self.datas, X, strict=True):
            mujoco.mj_resetData(self.m, d)
            d.qpos[pl.qpos_ids] = pl.qpos_eq[pl.qpos_ids] + x[: pl.n // 2]
            d.qvel[pl.qvel_ids] = x[pl.n // 2 :]

    def step(self, ctrl: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Step systems ``rows`` once with ``ctrl: (len(rows), nu)``; returns faulted (bool)."""
        m, bad = self.m, np.zeros(len(rows), dtype=bool)
        for k, i in enumerate(rows):
            d = self.datas[i]
            t_next = d.time + m.opt.timestep
            before = sum(d.warning[w].number for w in FAULTS)
            d.ctrl[:] = ctrl[k]
            mujoco.mj_step(m, d)
            # a reset (bad qpos/qvel/qacc) restarts the clock and counts a warning
            bad[k] = d.time != t_next or sum(d.warning[w].number for w in FAULTS) > before
        return bad

    def state(self, rows: np.ndarray) -> np.ndarray:
        pl = self.plant
        out = np.empty((len(rows), pl.n))
        for k, i in enumerate(rows):
            d = self.datas[i]
            out[k, : pl.n // 2] = d.qpos[pl.qpos_ids] - pl.qpos_eq[pl.qpos_ids]
            out[k, pl.n // 2 :] = d.qvel[pl.qvel_ids]
        return out


class RolloutEngine:
    """``mujoco.rollout`` of one step on the whole batch, its full physics state fed back."""

    def __init__(self, plant: CartPole, b: int, threads: int = 2):
        self.plant, self.m = plant, plant.model
        self.ns = mujoco.mj_stateSize(self.m, FULLPHYSICS)
        self.i_qpos = mujoco.mj_stateSize(self.m, mujoco.mjtState.mjSTATE_TIME)
        self.i_qvel = self.i_qpos + self.m.nq
        self.S = np.zeros((b, self.ns))
        self.threads = threads
        self.pool = mj_rollout.Rollout(nthread=threads)
        self.datas = [mujoco.MjData(self.m) for _ in range(max(1, threads))]

    def set_state(self, X: np.ndarray) -> None:
        pl, d = self.plant, mujoco.MjData(self.m)
        for i, x in enumerate(X):
            mujoco.mj_resetData(self.m, d)
            d.qpos[pl.qpos_ids] = pl.qpos_eq[pl.qpos_ids] + x[: pl.n // 2]
            d.qvel[pl.qvel_ids] = x[pl.n // 2 :]
            mujoco.mj_getState(self.m, d, self.S[i], FULLPHYSICS)

    def step(self, ctrl: np.ndarray, rows: np.ndarray) -> np.ndarray:
        S0 = self.S[rows]
        out, _ = self.pool.rollout(self.m, self.datas, S0, ctrl[:, None, :], nstep=1,
                                   control_spec=mujoco.mjtState.mjSTATE_CTRL)
        S1 = out[:, 0]
        self.S[rows] = S1
        # MuJoCo resets a simulation whose accelerations blow up: the clock restarts
        return S1[:, 0] != S0[:, 0] + self.m.opt.timestep

    def state(self, rows: np.ndarray) -> np.ndarray:
        pl, S = self.plant, self.S[rows]
        return np.concatenate([S[:, self.i_qpos + pl.qpos_ids] - pl.qpos_eq[pl.qpos_ids],
                               S[:, self.i_qvel + pl.qvel_ids]], axis=1)

    def close(self) -> None:
        self.pool.close()


ENGINES = {"mjstep": MjStepEngine, "rollout": RolloutEngine}
U_ORDERS = ("einsum", "sequential")


class Loop:
    """``b`` closed loops ``u = −K x`` from ``x0``, advanced in seconds."""

    def __init__(self, plant: CartPole, engine: str, K: np.ndarray, x0: np.ndarray,
                 threads: int = 2, u_order: str = "einsum"):
        self.plant, self.K = plant, np.asarray(K, float)
        self.u_order = u_order
        self.b = len(self.K)
        self.x0 = np.broadcast_to(np.asarray(x0, float), (self.b, plant.n)).copy()
        self.engine = ENGINES[engine](plant, self.b, threads)
        self.engine.set_state(self.x0)
        self.x = self.x0.copy()
        self.alive = np.ones(self.b, dtype=bool)
        self.diverged = np.zeros(self.b, dtype=bool)
        self.steps = np.zeros(self.b, dtype=np.int64)
        self.cost = np.zeros(self.b)
        self.limit = BOUND * np.linalg.norm(self.x0, axis=1)

    def control(self, X: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Deviation ``u = −K x`` (as applied, after clipping) and the ctrl vector."""
        K = self.K[rows]
        if self.u_order == "einsum":
            U = -np.einsum("bpn,bn->bp", K, X)
        else:  # left to right, (((K_0 x_0 + K_1 x_1) + K_2 x_2) + K_3 x_3), then negated
            U = K[:, :, 0] * X[:, None, 0]
            for j in range(1, X.shape[1]):
                U = U + K[:, :, j] * X[:, None, j]
            U = -U
        ctrl = self.plant.applied(U)
        U_applied = ctrl[:, self.plant.act_ids] - self.plant.ctrl_eq[self.plant.act_ids]
        return U_applied, ctrl

    def stage(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        return np.einsum("bi,ij,bj->b", X, Q, X) + np.einsum("bi,ij,bj->b", U, R, U)

    def run(self, steps: int, rows: np.ndarray | None = None, *, accumulate: bool = False,
            sample_every: int = 0, progress: str | None = None) -> np.ndarray | None:
        """Advance ``rows`` (bool mask) by ``steps``; returns ``‖x‖`` every ``sample_every``
        steps (``(b, steps // sample_every)``, inf once diverged) if asked."""
        chosen = np.ones(self.b, bool) if rows is None else np.asarray(rows, bool)
        norms = (np.full((self.b, steps // sample_every), np.nan) if sample_every else None)
        t0, last_print = time.perf_counter(), time.perf_counter()
        for s in range(steps):
            idx = np.flatnonzero(chosen & self.alive)
            if idx.size == 0:
                break
            X = self.x[idx]
            U, ctrl = self.control(X, idx)
            if accumulate:
                self.cost[idx] += self.stage(X, U)
            with np.errstate(all="ignore"):
                fault = self.engine.step(ctrl, idx)
                Xn = self.engine.state(idx)
                ok = ~fault & np.isfinite(Xn).all(axis=1) & (
                    np.linalg.norm(Xn, axis=1) <= self.limit[idx])
            self.steps[idx] += 1
            self.x[idx] = np.where(ok[:, None], Xn, 0.0)
            dead = idx[~ok]
            self.alive[dead] = False
            self.diverged[dead] = True
            if sample_every and (s + 1) % sample_every == 0:
                norms[:, (s + 1) // sample_every - 1] = np.linalg.norm(self.x, axis=1)
            now = time.perf_counter()
            if progress and now - last_print > 20:
                last_print = now
                done = (s + 1) / steps
                log(f"  [{progress}] {(s + 1) * self.plant.dt:.0f}/{steps * self.plant.dt:.0f}"
                    f" s, {idx.size} loops running, {now - t0:.0f} s elapsed, ~"
                    f"{(now - t0) * (1 - done) / done:.0f} s to go")
        if norms is not None:
            norms[self.diverged] = np.inf
        return norms

    def final_stage(self) -> None:
        """Add the stage cost of the current state (the t = T term of C(K))."""
        idx = np.flatnonzero(self.alive)
        U, _ = self.control(self.x[idx], idx)
        self.cost[idx] += self.stage(self.x[idx], U)
        self.cost[~self.alive] = np.inf

    def close(self) -> None:
        if hasattr(self.engine, "close"):
            self.engine.close()


def own_cost(plant: CartPole, K: np.ndarray, engine: str, seconds: float = COST_S,
             u_order: str = "einsum") -> float:
    """``Σ_{t=0}^{T} x_tᵀQx_t + u_tᵀRu_t`` over ``T = seconds / dt`` transitions from x0."""
    loop = Loop(plant, engine, np.asarray(K, float)[None], X0, threads=1, u_order=u_order)
    loop.run(round(seconds / plant.dt), accumulate=True)
    loop.final_stage()
    loop.close()
    return float(loop.cost[0])


# ----------------------------------------------------------------------------- reference


def classify(plant: CartPole, K: np.ndarray, rho: np.ndarray, norms: np.ndarray,
             x_end: np.ndarray, diverged: np.ndarray, rho_hang: np.ndarray) -> tuple[list, list]:
    """``(verdicts, reasons)`` per gain from the norm samples ``norms: (b, seconds)``."""
    x0n = np.linalg.norm(X0)
    r = norms / x0n
    w = max(1, r.shape[1] // 10)
    last, prev = r[:, -w:], r[:, -2 * w : -w]
    r_end = r[:, -1]
    verdict, reason = [], []
    for i in range(len(K)):
        if diverged[i]:
            verdict.append("fails"), reason.append("diverged")
            continue
        if rho[i] >= 1:
            verdict.append("fails"), reason.append("rho>=1")
            continue
        if r_end[i] <= 1e-3 and (last[i].max() < prev[i].max() or r_end[i] <= 1e-12):
            verdict.append("converges"), reason.append("converges")
            continue
        y, phi = x_end[i, 0], x_end[i, 1]
        k = int(np.rint(phi / np.pi))
        if k != 0:
            ky, kphi = K[i, 0, 0], K[i, 0, 1]
            y_star = -kphi * k * np.pi / ky if ky != 0 else y
            x_star = np.array([y_star, k * np.pi, 0.0, 0.0])
            attracting = (rho[i] if k % 2 == 0 else rho_hang[i]) < 1
            if np.linalg.norm(x_end[i] - x_star) <= 1e-3 * x0n and attracting:
                verdict.append("fails")
                reason.append("settled_" + ("upright_after_turn" if k % 2 == 0
                                            else "hanging") + f"_k={k}")
                continue
        lm, pm = last[i].max(), prev[i].max()
        ln, pn = last[i].min(), prev[i].min()
        if r_end[i] > 1e-3 and abs(lm - pm) <= 0.01 * pm and abs(ln - pn) <= 0.01 * pm:
            verdict.append("fails"), reason.append("settled_periodic_or_stuck")
            continue
        verdict.append("undecided"), reason.append("undecided")
    return verdict, reason


def reference(plant: CartPole, K: np.ndarray, rho: np.ndarray, rho_hang: np.ndarray,
              horizon_s: float, long_s: float, engine: str, threads: int, *,
              x0: np.ndarray | None = None, u_order: str = "einsum",
              quiet: bool = False) -> dict:
    """``x0`` defaults to :data:`X0`."""
    x0 = X0 if x0 is None else x0
    say = (lambda msg: None) if quiet else log
    per_s = round(1.0 / plant.dt)
    loop = Loop(plant, engine, K, x0, threads=threads, u_order=u_order)
    t0 = time.perf_counter()
    say(f"reference phase 1: {len(K)} gains x {horizon_s:g} s ({engine} engine, u summed "
        f"{u_order})")
    norms = loop.run(round(horizon_s * per_s), sample_every=per_s,
                     progress=None if quiet else "phase 1")
    verdict, reason = classify(plant, K, rho, norms, loop.x, loop.diverged, rho_hang)
    horizon = np.full(len(K), horizon_s)
    t1 = time.perf_counter() - t0
    say(f"  phase 1 done in {t1:.1f} s: {dict(collections.Counter(verdict))}")
    verdict = np.array(verdict, dtype=object)
    reason = np.array(reason, dtype=object)
    extend = (~loop.diverged & (rho < 1)
              & ((np.abs(rho - 1) < 1e-3) | (verdict == "undecided")))
    if extend.any() and long_s > horizon_s:
        more = round((long_s - horizon_s) * per_s)
        say(f"reference phase 2: {int(extend.sum())} gains (|rho - 1| < 1e-3 or undecided) "
            f"continued to {long_s:g} s")
        idx = np.flatnonzero(extend)
        sub = Loop(plant, engine, K[idx], loop.x[idx], threads=threads, u_order=u_order)
        n2 = sub.run(more, sample_every=per_s, progress=None if quiet else "phase 2")
        v2, r2 = classify(plant, K[idx], rho[idx], n2, sub.x, sub.diverged, rho_hang[idx])
        sub.close()
        verdict[idx], reason[idx], horizon[idx] = v2, r2, long_s
        say(f"  phase 2 done: {dict(collections.Counter(v2))}")
    loop.close()
    x_end = loop.x.copy()
    return {"verdict": verdict.astype(str), "reason": reason.astype(str), "horizon_s": horizon,
            "ratio_end": np.where(loop.diverged, np.inf,
                                  np.linalg.norm(x_end, axis=1) / np.linalg.norm(X0)),
            "wall_s": time.perf_counter() - t0}


def recheck(plant: CartPole, K: np.ndarray, rho: np.ndarray, rho_hang: np.ndarray,
            horizon_s: float, long_s: float, engine: str, threads: int,
            u_order: str = "einsum") -> dict[str, list]:
    """The reference verdicts of gains ``K`` again, under rounding-level changes: ``u``
    summed in the other order, and x0 scaled by 1 ± 1e-12."""
    other = "sequential" if u_order == "einsum" else "einsum"
    out = {}
    ref = reference(plant, K, rho, rho_hang, horizon_s, long_s, engine, threads,
                    u_order=other, quiet=True)
    out[f"u_{other}"] = ref["verdict"].tolist()
    scales = {"x0_plus_1e-12": 1 + 1e-12, "x0_minus_1e-12": 1 - 1e-12}
    x0 = np.concatenate([np.tile(X0 * f, (len(K), 1)) for f in scales.values()])
    ref = reference(plant, np.tile(K, (len(scales), 1, 1)), np.tile(rho, len(scales)),
                    np.tile(rho_hang, len(scales)), horizon_s, long_s, engine, threads,
                    x0=x0, u_order=u_order, quiet=True)
    for k, name in enumerate(scales):
        out[name] = ref["verdict"][k * len(K) : (k + 1) * len(K)].tolist()
    return out


def draw_gains(rng: np.random.Generator, count: int, A, B, k_lin) -> np.ndarray:
    """``(count, 1, 4)``: half box gains with own ρ < 1.03, half log-normal around K_lin."""
    lo, hi = np.array(BOX).T
    box, have = [], 0
    while have < count // 2:
        K = rng.uniform(lo, hi, (20000, 1, 4))
        keep = K[spectral_radius(A, B, K) < 1.03]
        box.append(keep)
        have += len(keep)
    box = np.concatenate(box)[: count // 2]
    near = k_lin[None] * np.exp(0.7 * rng.standard_normal((count - len(box), 1, 4)))
    return np.concatenate([box, near])


# ----------------------------------------------------------------------------- the project


def project_cli(*args: str) -> dict:
    """``hybridpg <args> --json``, parsed."""
    proc = subprocess.run([sys.executable, "-m", "hybridpg_mj", *args, "--json"],
                          capture_output=True, text=True, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def project_verdict(K: np.ndarray):
    """The project's verdict on gains ``K: (b, 1, 4)``, as ``hybridpg cost`` calls it."""
    from hybridpg_mj.control import linearize
    from hybridpg_mj.plants import make_plant, task
    from hybridpg_mj.plants.mujoco_plant import collected_warnings
    from hybridpg_mj.verdict import VerdictConfig, judge, plant_local_model

    plant = make_plant("cartpole")
    horizon = task("cartpole").horizon_s
    cfg = VerdictConfig(horizon_s=horizon, max_horizon_s=max(400.0, horizon),
                        chunk_s=min(horizon, 400.0))
    A, B = linearize(plant)
    model = plant_local_model(plant, A, B, np.random.default_rng(np.random.SeedSequence(0)))
    with collected_warnings():
        return judge(plant, model, np.zeros(len(K), dtype=int), K, X0[None], Q, R, cfg)


# ----------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=int, default=5000)
    ap.add_argument("--horizon-s", type=float, default=400.0)
    ap.add_argument("--long-s", type=float, default=4000.0,
                    help="horizon of gains with |rho - 1| < 1e-3 or undecided")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--engine", choices=list(ENGINES), default=None,
                    help="stepper (default: rollout; mjstep with --quick)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--u-order", choices=U_ORDERS, default="einsum",
                    help="how u = -K x is summed: numpy einsum (own), or left to right")
    ap.add_argument("--out", default=None, help="JSON lines: each disagreement, then a summary")
    ap.add_argument("--quick", action="store_true", help="100 gains, 200 s, long 2000 s")
    args = ap.parse_args(argv)
    if MISSING is not None:
        ap.exit(2, f"{ap.prog}: error: {MISSING}; see the README's set-up\n")
    if args.quick:
        args.gains, args.horizon_s, args.long_s = 100, 200.0, 2000.0
    engine = args.engine or ("mjstep" if args.quick else "rollout")
    t_start = time.perf_counter()
    mujoco.set_mju_user_warning(lambda msg: None)  # divergence is detected, not printed

    plant = CartPole()
    A, B = plant.linearise()
    k_lin = dlqr(A, B)
    rho_lin = float(spectral_radius(A, B, k_lin[None])[0])
    log(f"model {MODEL.relative_to(ROOT)}: dt {plant.dt:g} s, {plant.integrator}, 1 mj_step "
        f"per control step, ctrl limited: {plant.limited}")
    log(f"own K_lin {np.round(k_lin, 6).tolist()}, own rho(A - B K_lin) {rho_lin:.12f}")

    # --- the loop against `hybridpg cost` on K_lin
    cli = project_cli("cost", "--K", json.dumps(k_lin.tolist()))
    costs = {e: own_cost(plant, k_lin, e, u_order=args.u_order) for e in ENGINES}
    rel = {e: abs(c - cli["cost"]) / abs(cli["cost"]) for e, c in costs.items()}
    ok = max(rel.values()) <= 1e-9
    log(f"C(K_lin) over {COST_S:g} s: own mj_step loop {costs['mjstep']:.12f}, own rollout "
        f"loop {costs['rollout']:.12f}, hybridpg cost {cli['cost']:.12f}; relative "
        f"differences {rel['mjstep']:.1e}, {rel['rollout']:.1e} "
        f"({'agree to 1e-9' if ok else 'DISAGREE beyond 1e-9'})")
    log(f"rho(K_lin): own {rho_lin:.12f}, hybridpg cost {cli['spectral_radius']:.12f}")
    if not ok:
        return 2

    # --- gains, own rho, reference
    rng = np.random.default_rng(args.seed)
    K = draw_gains(rng, args.gains, A, B, k_lin)
    rho = spectral_radius(A, B, K)
    A_h, B_h = plant.linearise(plant.qpos_eq + np.array([0.0, np.pi]))  # pole hanging
    rho_hang = spectral_radius(A_h, B_h, K)
    log(f"{len(K)} gains (seed {args.seed}): {len(K) // 2} box with rho < 1.03, "
        f"{len(K) - len(K) // 2} log-normal around K_lin; {int((rho < 1).sum())} with "
        f"rho < 1, {int((np.abs(rho - 1) < 1e-3).sum())} within 1e-3 of 1")
    ref = reference(plant, K, rho, rho_hang, args.horizon_s, args.long_s, engine,
                    args.threads, u_order=args.u_order)

    # --- the project's verdict
    from hybridpg_mj.verdict import FAILED, STABILISING

    t0 = time.perf_counter()
    j = project_verdict(K)
    t_project = time.perf_counter() - t0
    log(f"project verdict on {len(K)} gains in {t_project:.1f} s: "
        f"{dict(collections.Counter(j.outcome.tolist()))}")

    v = ref["verdict"]
    stab = np.isin(j.outcome, list(STABILISING))
    failed = np.isin(j.outcome, list(FAILED))
    false_stab = np.flatnonzero(stab & (v == "fails"))
    conv_failed = np.flatnonzero(failed & (v == "converges"))
    d_rho = np.abs(j.rho - rho)
    table = {o: dict(collections.Counter(v[j.outcome == o].tolist()))
             for o in sorted(set(j.outcome.tolist()))}
    summary = {
        "gains": len(K), "seed": args.seed, "engine": engine, "horizon_s": args.horizon_s,
        "long_s": args.long_s, "extended": int((ref["horizon_s"] > args.horizon_s).sum()),
        "cost_K_lin": {"own_mjstep": costs["mjstep"], "own_rollout": costs["rollout"],
                       "hybridpg_cost": cli["cost"], "max_rel_diff": max(rel.values())},
        "reference": dict(collections.Counter(v.tolist())),
        "reference_reasons": dict(collections.Counter(ref["reason"].tolist())),
        "project": dict(collections.Counter(j.outcome.tolist())),
        "project_by_reference": table,
        "false_stabilised": len(false_stab),
        "converging_called_failed": len(conv_failed),
        "undecided": int((v == "undecided").sum()),
        "undecided_project_stabilising": int((stab & (v == "undecided")).sum()),
        "max_abs_rho_diff": float(d_rho.max()),
        "rho_sides_differ": int(((j.rho < 1) != (rho < 1)).sum()),
        "wall_s": {"reference": ref["wall_s"], "project": t_project,
                   "total": time.perf_counter() - t_start},
    }
    rows = []
    for kind, ids in (("false_stabilised", false_stab), ("converging_called_failed",
                                                          conv_failed)):
        for i in ids:
            rows.append({"kind": kind, "K": K[i].tolist(), "rho_own": float(rho[i]),
                         "rho_project": float(j.rho[i]), "project_outcome": str(j.outcome[i]),
                         "project_decided_s": float(j.decided_s[i]),
                         "reference": str(v[i]), "reference_reason": str(ref["reason"][i]),
                         "reference_horizon_s": float(ref["horizon_s"][i]),
                         "reference_ratio_end": float(ref["ratio_end"][i])})
    ids = np.concatenate([false_stab, conv_failed]).astype(int)[:MAX_RECHECK]
    if ids.size:
        t0 = time.perf_counter()
        again = recheck(plant, K[ids], rho[ids], rho_hang[ids], args.horizon_s, args.long_s,
                        engine, args.threads, args.u_order)
        for k, row in enumerate(rows[: len(ids)]):
            row["recheck"] = {name: verdicts[k] for name, verdicts in again.items()}
            row["rounding_sensitive"] = any(verdicts[k] != row["reference"]
                                            for verdicts in again.values())
        log(f"re-judged the {len(ids)} disagreements with rounding-level changes (u summed "
            f"in the other order; x0 scaled by 1 +- 1e-12) in "
            f"{time.perf_counter() - t0:.1f} s")
    summary["wall_s"]["total"] = time.perf_counter() - t_start
    summary["disagreements_rounding_sensitive"] = sum(bool(r.get("rounding_sensitive"))
                                                      for r in rows)
    log(f"reference: {summary['reference']}  ({summary['reference_reasons']})")
    log(f"project outcome -> reference: {json.dumps(table)}")
    log(f"false stabilised (project stabilising, reference fails): {len(false_stab)}")
    log(f"converging called failed (project failure class, reference converges): "
        f"{len(conv_failed)}")
    for row in rows[:40]:
        log("  " + json.dumps(row))
    log(f"of the disagreements, {summary['disagreements_rounding_sensitive']} change their "
        f"reference verdict under a rounding-level change (chaotic transient: the fate is "
        f"set by rounding, not by the rule)")
    log(f"undecided by the reference: {summary['undecided']} (of which the project calls "
        f"{summary['undecided_project_stabilising']} stabilising)")
    log(f"rho agreement: max |rho_project - rho_own| = {summary['max_abs_rho_diff']:.2e}; "
        f"sides of 1 differ for {summary['rho_sides_differ']} gains")
    log(f"time: reference {ref['wall_s']:.1f} s, project {t_project:.1f} s, total (with "
        f"the checks and re-judging) "
        f"{summary['wall_s']['total']:.1f} s")
    log("SUMMARY " + json.dumps(summary))
    if args.out:
        with open(args.out, "w") as fh:
            for row in rows:
                fh.write(json.dumps(row) + "\n")
            fh.write(json.dumps({"kind": "summary", **summary}) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
