"""Measure what switching RK4 to Euler changes on the built-in plants whose MJCF uses RK4.

    python runners/integrator_difference.py [--plants NAME ...] [--refine 10] [--eps 1e-6]
                                            [--json]

``dmc-cartpole``, ``gym-inverted-pendulum`` and ``gym-inverted-double-pendulum`` come from
MJCF files that use RK4; ``mjd_transitionFD`` does not support it, so
:class:`~hybridpg_mj.plants.mujoco_plant.MujocoPlant` linearises *and* simulates them with
Euler at the same time step.  For each plant this compares the Euler plant the project
uses (``TASKS[name].build()``, ``linearize``, the rollout engine) with the original model
(``mujoco.MjModel.from_xml_path``, RK4 untouched) simulated here with plain ``mujoco``,
in the plant's coordinates: state ``[qpos − qpos_eq, qvel]`` of its joints, input
``ctrl − ctrl_eq`` clipped to ``input_limits``, ``frame_skip`` physics steps per control
step with the input held.  RK4's ``(A, B)`` are centred finite differences (step ``--eps``)
of that control-step map.  Printed per plant, each variant against RK4 at the model's
time step ``h``:

* max |ΔA|, max |ΔB|; ``‖K − K_rk4‖ / ‖K_rk4‖`` of the LQR gains;
* ρ(A − B K) of the variant's own pair and gain, and ρ(A_rk4 − B_rk4 K_lin) (the gain the
  project uses, on the RK4 linearisation);
* C(K_lin): the project's cost ``Σ_{t=0}^{T} xᵀQx + uᵀRu`` (applied u, no dt factor,
  T = horizon_s / τ) of the project's K_lin simulated with the variant, its relative
  difference from the RK4 cost, and the largest |x_t,i| difference between the two closed
  loops over the horizon.

Variants: ``euler h`` (what the project simulates), and, for the question "does the time
step matter", ``euler h/f`` and ``rk4 h/f`` (physics step ``h / --refine``, ``f ·
frame_skip`` steps per control step, so τ is unchanged).  Checks of the measurement
machinery: this script's own Euler loop and finite differences against the project's
rollout engine (and its :class:`~hybridpg_mj.search.problem.Problem` verdict) and
``mjd_transitionFD``.  Deterministic (the verdict's remainder sampling is seeded).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

try:  # the project and its dependencies (the README's set-up); --help needs neither
    import mujoco
    import numpy as np

    from hybridpg_mj.control import linearize, lqr
    from hybridpg_mj.plants.mujoco_plant import MujocoPlant
    from hybridpg_mj.plants.tasks import TASKS
    from hybridpg_mj.rollout import evaluate
    from hybridpg_mj.search.problem import Problem
    from hybridpg_mj.verdict import VerdictConfig, plant_local_model
except ImportError as err:
    MISSING: ImportError | None = err
else:
    MISSING = None

RK4_PLANTS = ("dmc-cartpole", "dmc-cartpole-wall", "gym-inverted-pendulum",
              "gym-inverted-double-pendulum")


@dataclass(frozen=True)
class Weights:
    """A card's control task: ``x0 (n,)``, ``Q (n, n)``, ``R (p, p)``, horizon ``T`` steps."""

    x0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    T: int


def card_weights(name: str, plant: MujocoPlant) -> Weights:
    """``Q = diag(q or ones)``, ``R = diag(r or ones)``, the card's x0 and horizon."""
    card = TASKS[name]
    q = card.q if card.q is not None else (1.0,) * plant.n
    r = card.r if card.r is not None else (1.0,) * plant.p
    T = VerdictConfig(horizon_s=card.horizon_s, max_horizon_s=card.horizon_s).steps(plant.dt)[0]
    return Weights(np.asarray(card.x0, float), np.diag(q).astype(float),
                   np.diag(r).astype(float), T)


@dataclass(frozen=True)
class Loop:
    """One closed-loop run: ``C(K)``, states ``X (T + 1, n)``, MuJoCo's warning count, and
    the control steps with a constraint active (a joint limit) in any physics step."""

    cost: float
    X: np.ndarray
    warnings: int
    constrained: int


class StepMap:
    """The control-step map of one ``MjModel`` in ``plant``'s coordinates, in plain mujoco.

    ``model`` must be the same MJCF as ``plant`` (any integrator and time step); the
    equilibrium, joints, actuators and input box are ``plant``'s.
    """

    def __init__(self, model: mujoco.MjModel, plant: MujocoPlant, frame_skip: int):
        self.m = model
        self.d = mujoco.MjData(model)
        self.frame_skip = frame_skip
        self.qpos_ids, self.qvel_ids, self.ctrl_ids = plant.qpos_ids, plant.qvel_ids, plant.ctrl_ids
        self.qpos_eq = plant.qpos_eq[plant.qpos_ids]
        self.ctrl_eq = plant.ctrl_eq[plant.ctrl_ids]
        self.nq, self.n, self.p = plant.nq, plant.n, plant.p
        self.limits = plant.input_limits
        self.constrained = False
        """Whether a constraint was active in the last :meth:`step`."""

    def set_state(self, x: np.ndarray) -> None:
        mujoco.mj_resetData(self.m, self.d)
        self.d.qpos[self.qpos_ids] = x[: self.nq] + self.qpos_eq
        self.d.qvel[self.qvel_ids] = x[self.nq :]

    def state(self) -> np.ndarray:
        return np.concatenate([self.d.qpos[self.qpos_ids] - self.qpos_eq,
                               self.d.qvel[self.qvel_ids]])

    def step(self, u: np.ndarray) -> None:
        self.d.ctrl[self.ctrl_ids] = u + self.ctrl_eq
        self.constrained = False
        for _ in range(self.frame_skip):
            mujoco.mj_step(self.m, self.d)
            self.constrained |= self.d.nefc > 0

    def map(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``F(x, u)``: one control step from ``x`` (fresh data, no warm start)."""
        self.set_state(x)
        self.step(u)
        return self.state()

    def linearise(self, eps: float) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` by centred differences of :meth:`map` at the origin."""
        n, p = self.n, self.p
        J = np.zeros((n, n + p))
        for i in range(n + p):
            e = np.zeros(n + p)
            e[i] = eps
            plus, minus = self.map(e[:n], e[n:]), self.map(-e[:n], -e[n:])
            J[:, i] = (plus - minus) / (2 * eps)
        return J[:, :n], J[:, n:]

    def closed_loop(self, K: np.ndarray, w: Weights) -> Loop:
        """The closed loop ``u = clip(−K x)`` from ``w.x0`` over ``w.T`` control steps."""
        self.set_state(w.x0)
        x = w.x0.copy()
        X = np.zeros((w.T + 1, self.n))
        cost = 0.0
        constrained = 0
        for t in range(w.T + 1):
            u = -(K @ x)
            if self.limits is not None:
                u = np.clip(u, self.limits[0], self.limits[1])
            cost += float(x @ w.Q @ x + u @ w.R @ u)
            X[t] = x
            if t == w.T:
                break
            self.step(u)
            constrained += self.constrained
            x = self.state()
        return Loop(cost, X, int(self.d.warning.number.sum()), int(constrained))


def spectral_radius(M: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(M)).max())


def rel(a: float, b: float) -> float:
    """``(a − b) / |b|``."""
    return (a - b) / abs(b)


def rk4_model(plant: MujocoPlant, h: float) -> mujoco.MjModel:
    m = mujoco.MjModel.from_xml_path(str(plant.path))
    if int(m.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4):
        raise SystemExit(f"{plant.path.name} does not use RK4")
    m.opt.timestep = h
    return m


def euler_model(plant: MujocoPlant, h: float) -> mujoco.MjModel:
    m = mujoco.MjModel.from_xml_path(str(plant.path))
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    m.opt.timestep = h
    return m


def measure(name: str, refine: int, eps: float) -> dict:
    """All numbers of one plant (see the module docstring)."""
    t0 = time.perf_counter()
    plant = TASKS[name].build()
    if mujoco.mjtIntegrator(plant.model.opt.integrator) != mujoco.mjtIntegrator.mjINT_EULER:
        raise SystemExit(f"{name}: the project's plant is not Euler")
    w = card_weights(name, plant)
    h, fs = float(plant.model.opt.timestep), plant.frame_skip
    # the project: Euler at h
    A_e, B_e = linearize(plant, eps)
    K_lin = lqr(A_e, B_e, w.Q, w.R).K
    res = evaluate(plant, K_lin[None], w.x0, w.T, w.Q, w.R, threads=1, trajectories=True)
    C_project = float(res.truncated[0])
    X_project = res.X[0]
    model = plant_local_model(plant, A_e, B_e, np.random.default_rng(np.random.SeedSequence(0)))
    problem = Problem.shared(plant, w.Q, w.R, w.x0, 1, model, threads=1,
                             verdict=VerdictConfig(horizon_s=TASKS[name].horizon_s))
    judgement = problem.judge(np.zeros(1, dtype=int), K_lin[None])
    # checks of this script's machinery on the project's own (Euler) model
    own_euler = StepMap(plant.model, plant, fs)
    A_fd, B_fd = own_euler.linearise(eps)
    own = own_euler.closed_loop(K_lin, w)
    C_own, X_own = own.cost, own.X
    checks = {
        "C_project_rollout": C_project,
        "C_project_verdict": float(judgement.truncated[0]),
        "verdict_outcome": str(judgement.outcome[0]),
        "C_own_euler": C_own,
        "rel_C_own_vs_project": rel(C_own, C_project),
        "max_dx_own_vs_project": float(np.abs(X_own - X_project).max()),
        "max_dA_own_fd_vs_transitionFD": float(np.abs(A_fd - A_e).max()),
        "max_dB_own_fd_vs_transitionFD": float(np.abs(B_fd - B_e).max()),
    }
    # the reference: the original RK4 model at h
    ref = StepMap(rk4_model(plant, h), plant, fs)
    A_r, B_r = ref.linearise(eps)
    K_r = lqr(A_r, B_r, w.Q, w.R).K
    loop_r = ref.closed_loop(K_lin, w)
    C_r, X_r = loop_r.cost, loop_r.X
    C_rr = ref.closed_loop(K_r, w).cost
    reference = {
        "A": A_r.tolist(), "B": B_r.tolist(), "K_lin_rk4": K_r.tolist(),
        "rho": spectral_radius(A_r - B_r @ K_r), "C_K_lin": C_r, "C_K_lin_rk4": C_rr,
        "warnings": loop_r.warnings, "constrained_steps": loop_r.constrained,
    }

    def compare(A: np.ndarray, B: np.ndarray, loop: Loop) -> dict:
        C = loop.cost
        K = lqr(A, B, w.Q, w.R).K
        return {
            "max_dA": float(np.abs(A - A_r).max()),
            "max_dB": float(np.abs(B - B_r).max()),
            "rel_dK": float(np.linalg.norm(K - K_r) / np.linalg.norm(K_r)),
            "rho": spectral_radius(A - B @ K),
            "C_K_lin": C,
            "rel_dC": rel(C, C_r),
            "max_dx": float(np.abs(loop.X - X_r).max()),
            "constrained_steps": loop.constrained,
            "warnings": loop.warnings,
        }

    # the project's own rollout gives the Euler cost; the checks show own == project
    variants = {f"euler h={h:g}": compare(A_e, B_e, Loop(C_project, X_project, own.warnings,
                                                           own.constrained))}
    for label, make in ((f"euler h={h / refine:g}", euler_model),
                        (f"rk4 h={h / refine:g}", rk4_model)):
        sim = StepMap(make(plant, h / refine), plant, fs * refine)
        A, B = sim.linearise(eps)
        variants[label] = compare(A, B, sim.closed_loop(K_lin, w))
    return {
        "plant": name, "physics_dt": h, "frame_skip": fs, "tau": plant.dt, "T": w.T,
        "x0": w.x0.tolist(), "K_lin": K_lin.tolist(),
        "rho_rk4_under_K_lin": spectral_radius(A_r - B_r @ K_lin),
        "A_euler": A_e.tolist(), "B_euler": B_e.tolist(),
        "reference_rk4": reference, "variants": variants, "checks": checks,
        "seconds": time.perf_counter() - t0,
    }


def table(results: list[dict]) -> str:
    """The comparison as text, one block per plant."""
    lines = []
    head = (f"{'variant':<14} {'max|dA|':>9} {'max|dB|':>9} {'rel dK':>9} {'rho':>8} "
            f"{'C(K_lin)':>14} {'rel dC':>10} {'max|dx|':>9} {'limit':>5}")
    for r in results:
        ref, chk = r["reference_rk4"], r["checks"]
        lines.append(f"{r['plant']}: h = {r['physics_dt']:g} s, frame_skip {r['frame_skip']}, "
                     f"tau = {r['tau']:g} s, T = {r['T']}, x0 = {tuple(r['x0'])}")
        lines.append(head)
        lines.append(f"{'rk4 (ref)':<14} {'':>9} {'':>9} {'':>9} {ref['rho']:8.5f} "
                     f"{ref['C_K_lin']:14.8f} {'':>10} {'':>9} {ref['constrained_steps']:5d}")
        for label, v in r["variants"].items():
            lines.append(f"{label:<14} {v['max_dA']:9.2e} {v['max_dB']:9.2e} {v['rel_dK']:9.2e} "
                         f"{v['rho']:8.5f} {v['C_K_lin']:14.8f} {v['rel_dC']:10.2e} "
                         f"{v['max_dx']:9.2e} {v['constrained_steps']:5d}")
        lines.append(f"  rho(A_rk4 - B_rk4 K_lin) = {r['rho_rk4_under_K_lin']:.5f};  "
                     f"C_rk4(K_lin_rk4) = {ref['C_K_lin_rk4']:.8f}  "
                     f"(rel to C_rk4(K_lin): {rel(ref['C_K_lin_rk4'], ref['C_K_lin']):.2e})")
        lines.append(f"  checks: own Euler loop vs rollout engine rel dC = "
                     f"{chk['rel_C_own_vs_project']:.1e}, max|dx| = "
                     f"{chk['max_dx_own_vs_project']:.1e}; verdict C = "
                     f"{chk['C_project_verdict']:.8f} ({chk['verdict_outcome']}); own FD vs "
                     f"mjd_transitionFD: max|dA| = {chk['max_dA_own_fd_vs_transitionFD']:.1e}, "
                     f"max|dB| = {chk['max_dB_own_fd_vs_transitionFD']:.1e}")
        lines.append(f"  ({r['seconds']:.1f} s)")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", nargs="+", default=list(RK4_PLANTS), choices=RK4_PLANTS)
    parser.add_argument("--refine", type=int, default=10,
                        help="the time-step variants use physics step h / REFINE (default 10)")
    parser.add_argument("--eps", type=float, default=1e-6, help="finite-difference step")
    parser.add_argument("--json", action="store_true", help="print a JSON object instead")
    args = parser.parse_args(argv)
    if MISSING is not None:
        parser.exit(2, f"{parser.prog}: error: {MISSING}; see the README's set-up\n")
    if args.refine < 1:
        parser.error("--refine must be >= 1")
    t0 = time.perf_counter()
    results = [measure(name, args.refine, args.eps) for name in args.plants]
    wall = time.perf_counter() - t0
    if args.json:
        out = {"refine": args.refine, "eps": args.eps, "mujoco": mujoco.__version__,
               "wall_s": wall, "plants": results}
        print(json.dumps(out, indent=1, default=float, allow_nan=True))
    else:
        print(table(results))
        print(f"wall time {wall:.1f} s")
    return 0 if all(math.isfinite(r["reference_rk4"]["C_K_lin"]) for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
