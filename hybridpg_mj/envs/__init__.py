"""The benchmark's tasks as Gymnasium environments: one id per task card.

    import gymnasium as gym
    import hybridpg_mj.envs                     # registers hybridpg/<card>-v0
    env = gym.make("hybridpg/cartpole-v0")
    envs = gym.make_vec("hybridpg/cartpole-v0", num_envs=256,
                        vectorization_mode="vector_entry_point")   # one mujoco.batch

(``gym.make("hybridpg_mj.envs:hybridpg/cartpole-v0")`` imports this module itself.)

* observation: the state deviation ``x: (n,)`` from the plant's equilibrium, in the card's
  state order (``hybridpg plants``);
* action: ``u: (p,)``, the box of the actuator's limits (``R^p`` when the plant does not
  saturate); an action outside the box is clipped, as the rollout engine clips ``-K x``;
* reward: ``-(x_tᵀ Q x_t + u_tᵀ R u_t)`` of the state the action was chosen on and the
  applied input, so the return of ``T`` steps is minus the engine's cost
  ``Σ_{t=0}^{T-1}`` (its sum without the final term at ``x_T``);
* terminated: the state left the verdict's divergence bound ``|x_i| ≤ bound · max(1,
  ‖x_0‖_∞)``, is not finite, or the simulator faulted; the terminating step's reward is
  then the cost of staying at the bound for the rest of the horizon, ``-(T - t) ·
  (bound · max(1, ‖x_0‖_∞))² · trace Q`` (so that ending an episode early never pays,
  as an infinite cost never does for the engine); truncated: after the task's search
  horizon ``T`` steps.

``reset`` starts from the card's ``x0`` (``options={"x0": ...}`` for another state, one
per copy in a vector env or one for all); the dynamics are deterministic.  The vector
environment advances all its copies in one simulator (for MuJoCo, one
``mujoco.batch.Batch``) with Gymnasium 1.x's next-step autoreset, exactly as
``SyncVectorEnv`` over single environments: the step after an episode ends resets that copy
to the card's ``x0`` and ignores its action.  Inputs are validated: an action or ``x0`` of
the wrong shape, not numbers, or not finite is a ``ValueError`` that names it, and a step
after the episode ended (or before ``reset``) is Gymnasium's ``ResetNeeded``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hybridpg_mj.plants import TASKS, Plant, task
from hybridpg_mj.plants.tasks import card_overrides, default_x0
from hybridpg_mj.search.presets import default_search
from hybridpg_mj.verdict import VerdictConfig

VERSION = "v0"


def env_id(card: str) -> str:
    """The Gymnasium id of task card ``card``: ``hybridpg/<card>-v0``."""
    return f"hybridpg/{card}-{VERSION}"


@dataclass(frozen=True)
class TaskSpec:
    """What an environment of one card needs: the plant, ``x0``, ``Q``, ``R``, ``T``."""

    card: str
    plant: Plant
    x0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    T: int
    bound: float

    @classmethod
    def of(cls, card: str, horizon: int | None = None) -> TaskSpec:
        """The card's task; ``horizon``: steps per episode (default: the default preset's
        search horizon on the card, 600 on the cart-pole)."""
        c = task(card)
        plant = c.build()
        search = dataclasses.replace(default_search(),
                                     **card_overrides(c, "default").get("search", {}))
        T = horizon if horizon is not None else search.for_step(plant.dt).T
        if T < 1:
            raise ValueError(f"horizon must be >= 1 step, got {T}")
        x0 = np.array(c.x0 if c.x0 is not None else default_x0(plant), dtype=float)
        return cls(card=card, plant=plant, x0=x0,
                   Q=np.diag(c.q or (1.0,) * plant.n), R=np.diag(c.r or (1.0,) * plant.p),
                   T=int(T), bound=VerdictConfig().bound)

    def action_box(self) -> tuple[np.ndarray, np.ndarray]:
        if self.plant.input_limits is None:
            return np.full(self.plant.p, -np.inf), np.full(self.plant.p, np.inf)
        lo, hi = self.plant.input_limits
        return np.asarray(lo, float), np.asarray(hi, float)


MAX_X0 = 1e3
"""The largest ``|x0_i|`` a reset accepts (as the experiments' ``task.x0``)."""


def checked_x0(x0, n: int, copies: int | None = None) -> np.ndarray:
    """``options["x0"]`` as floats ``(n,)`` (or ``(copies, n)`` for a vector env, where an
    ``(n,)`` state is every copy's): a ``ValueError`` naming it otherwise (no broadcasting
    of a shorter state, nothing non-finite, nothing beyond :data:`MAX_X0`)."""
    try:
        if np.iscomplexobj(x0):
            raise TypeError("complex")
        x = np.array(x0, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"options['x0'] must be an array of {n} real numbers, got "
                         f"{type(x0).__name__}") from None
    shapes = [(n,)] + ([(copies, n)] if copies is not None else [])
    if x.shape not in shapes:
        raise ValueError(f"options['x0'] must have shape {' or '.join(map(str, shapes))} "
                         f"(the state: {n} numbers), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("options['x0'] must be finite")
    if np.abs(x).max() > MAX_X0:
        raise ValueError(f"options['x0'] has an entry of {np.abs(x).max():.3g}, beyond "
                         f"|x0_i| <= {MAX_X0:g}")
    return x


def checked_action(action, shape: tuple[int, ...]) -> np.ndarray:
    """An action as floats of ``shape``: a ``ValueError`` naming the action, its expected
    shape and dtype otherwise (``None``, strings, NaN and ±inf are refused)."""
    if action is None:
        raise ValueError(f"the action is None; expected float64 of shape {shape}")
    try:
        if np.iscomplexobj(action):
            raise TypeError("complex")
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"the action must be real numbers of shape {shape}, got "
                         f"{type(action).__name__}") from None
    if a.shape != shape:
        raise ValueError(f"the action must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("the action must be finite (got NaN or ±inf)")
    return a


def quadratic(x: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``(b,)`` the rows' ``xᵀ W x`` for ``x: (b, k)``, elementwise only (a row's value does
    not depend on the batch it is in)."""
    out = np.zeros(x.shape[0])
    for i, j in zip(*np.nonzero(W), strict=True):
        out += W[i, j] * x[:, i] * x[:, j]
    return out


class _Loops:
    """``b`` copies of a task in one simulator: the state, the step counters, the
    divergence test; shared by the single and the vector environment."""

    def __init__(self, spec: TaskSpec, b: int, threads: int | None):
        self.spec, self.b = spec, b
        self.sim = spec.plant.simulator(b, threads)
        self.lo, self.hi = spec.action_box()
        self.x = np.zeros((b, spec.plant.n))
        self.t = np.zeros(b, dtype=np.int64)
        self.limit = np.zeros(b)

    def reset(self, rows: np.ndarray, x0: np.ndarray) -> None:
        x0 = np.broadcast_to(x0, (len(rows), self.spec.plant.n))
        if len(rows) == self.b:
            self.sim.set_state(x0)
        else:
            self.sim.set_rows(rows, x0)
        self.x[rows] = x0
        self.t[rows] = 0
        self.limit[rows] = self.spec.bound * np.maximum(1.0, np.abs(x0).max(axis=1))

    def step(self, U: np.ndarray, rows: np.ndarray):
        """Advance ``rows``; returns ``(reward, terminated, truncated)`` over all rows
        (meaningful on ``rows``)."""
        u = np.clip(np.asarray(U, dtype=float).reshape(self.b, -1), self.lo, self.hi)
        reward = -(quadratic(self.x, self.spec.Q) + quadratic(u, self.spec.R))
        with np.errstate(over="ignore", invalid="ignore"):
            self.sim.step(u, None if len(rows) == self.b else rows)
            x = self.sim.state()
            self.x[rows] = x[rows]
            self.t[rows] += 1
            out = ~(np.abs(self.x).max(axis=1) <= self.limit)  # True for NaN
        terminated = out | self.sim.faulted()
        if terminated[rows].any():
            rest = (self.spec.T - self.t) * self.limit**2 * np.trace(self.spec.Q)
            reward = np.where(terminated, -rest.astype(float), reward)
        truncated = ~terminated & (self.t >= self.spec.T)
        return reward, terminated, truncated


class TaskEnv(gym.Env):
    """One copy of a task card's plant as a Gymnasium environment (see the module)."""

    metadata = {"render_modes": []}

    def __init__(self, plant: str = "cartpole", horizon: int | None = None,
                 render_mode: str | None = None):
        self.spec_ = TaskSpec.of(plant, horizon)
        n, _ = self.spec_.plant.n, self.spec_.plant.p
        lo, hi = self.spec_.action_box()
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.action_space = gym.spaces.Box(lo, hi, dtype=np.float64)
        self.render_mode = render_mode
        self._loops = _Loops(self.spec_, 1, 1)
        self._all = np.arange(1)
        self._live = False  # reset and not yet ended

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        x0 = (checked_x0(options["x0"], self.spec_.plant.n) if "x0" in options
              else self.spec_.x0)
        self._loops.reset(self._all, x0)
        self._live = True
        return self._loops.x[0].copy(), {}

    def step(self, action):
        if not self._live:
            raise gym.error.ResetNeeded("step() before reset() or after the episode ended "
                                        "(terminated or truncated): call reset()")
        a = checked_action(action, self.action_space.shape)
        reward, term, trunc = self._loops.step(a[None], self._all)
        self._live = not (term[0] or trunc[0])
        return self._loops.x[0].copy(), float(reward[0]), bool(term[0]), bool(trunc[0]), {}


class TaskVectorEnv(VectorEnv):
    """``num_envs`` copies of a task card's plant in one simulator (next-step autoreset)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, plant: str = "cartpole", horizon: int | None = None,
                 threads: int | None = None, render_mode: str | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or not 1 <= num_envs <= 1_000_000:
            raise ValueError(f"num_envs must be an integer in [1, 1000000], got {num_envs!r}")
        self.spec_ = TaskSpec.of(plant, horizon)
        self.num_envs = int(num_envs)
        n = self.spec_.plant.n
        lo, hi = self.spec_.action_box()
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.single_action_space = gym.spaces.Box(lo, hi, dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self._loops = _Loops(self.spec_, self.num_envs, threads)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._reset = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        x0 = (checked_x0(options["x0"], self.spec_.plant.n, self.num_envs) if "x0" in options
              else self.spec_.x0)
        self._loops.reset(np.arange(self.num_envs), x0)
        self._done[:] = False
        self._reset = True
        return self._loops.x.copy(), {}

    def step(self, actions):
        """Next-step autoreset, as ``SyncVectorEnv`` over single environments: a copy whose
        episode ended restarts from the card's ``x0`` (as a single environment's ``reset()``
        without options does) and its action is ignored."""
        if not self._reset:
            raise gym.error.ResetNeeded("step() before reset(): call reset()")
        a = checked_action(actions, self.action_space.shape)
        again = np.flatnonzero(self._done)
        live = np.flatnonzero(~self._done)
        reward, term, trunc = self._loops.step(a, live)
        if again.size:
            self._loops.reset(again, np.broadcast_to(self.spec_.x0, (again.size,
                                                                     self.spec_.plant.n)))
            reward[again], term[again], trunc[again] = 0.0, False, False
        self._done = term | trunc
        return self._loops.x.copy(), reward, term, trunc, {}


def register_envs() -> list[str]:
    """Register ``hybridpg/<card>-v0`` for every task card (idempotent); returns the ids."""
    ids = []
    for card in TASKS:
        eid = env_id(card)
        if eid not in gym.registry:
            gym.register(id=eid, entry_point="hybridpg_mj.envs:TaskEnv",
                         vector_entry_point="hybridpg_mj.envs:TaskVectorEnv",
                         kwargs={"plant": card}, disable_env_checker=True)
        ids.append(eid)
    return ids


IDS = register_envs()
"""The registered ids, one per task card."""
