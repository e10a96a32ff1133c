"""The benchmark's tasks as Gymnasium environments: one id per task card.

    import gymnasium as gym
    env = gym.make("hybridpg_mj.envs:hybridpg/cartpole-v0")   # imports and registers
    env = gym.make("hybridpg/cartpole-v0", condition="spread+noisy")  # once registered
    envs = gym.make_vec("hybridpg/cartpole-v0", num_envs=256,
                        vectorization_mode="vector_entry_point")   # one mujoco.batch
    from hybridpg_mj.envs.sb3 import SB3VecEnv                  # for Stable-Baselines3
    venv = SB3VecEnv(envs)

(Gymnasium 1.x loads no entry points: ``import hybridpg_mj.envs`` registers the ids, and
the ``"module:id"`` form above does that import itself.)

* observation: the state deviation ``x: (n,)`` from the plant's equilibrium, in the card's
  state order (``hybridpg plants``), plus the sensor noise of the condition;
* action: ``u: (p,)`` in a finite box: the actuator's limits, or the card's physical force
  limit (``action_limit``, ``hybridpg plants``) where the actuator does not saturate; an
  action outside the box is clipped.  The cards' limits are above every input ``K_lin``
  asks from the card's evaluation states (30 N on the cart-pole against 17.6 N at most,
  20 N on the double cart-pole against 7.5 N), so the return of ``K_lin`` is unchanged;
* reward: ``-(x_tᵀ Q x_t + u_tᵀ R u_t)`` of the true state the action was chosen on and
  the applied input, so the return of ``T`` steps is minus the engine's cost
  ``Σ_{t=0}^{T-1}`` (its sum without the final term at ``x_T``);
* terminated: the state left the verdict's divergence bound ``|x_i| ≤ bound · max(1,
  ‖x_0‖_∞)``, is not finite, or the simulator faulted; the terminating step's reward is
  then the cost of staying at the bound for the rest of the horizon, ``-(T - t) ·
  (bound · max(1, ‖x_0‖_∞))² · trace Q`` (so that ending an episode early never pays,
  as an infinite cost never does for the engine); truncated: after the task's search
  horizon ``T`` steps.

Conditions (``condition=``: a name such as ``"spread+noisy"``, a table or a
:class:`~hybridpg_mj.conditions.ConditionConfig`; default ``"paper"``):
``reset`` draws ``x0`` from the condition's initial distribution with the environment's
``np_random`` (the card's ``x0`` for ``paper``; ``options={"x0": ...}`` for a given state,
one per copy in a vector env or one for all), and ``step`` adds its noise: a random
generalised force on every degree of freedom before the step, a sensor noise on the
observation after it, in that order from the same generator.  The model axis of a
condition does not concern an environment (it is the true plant).

The vector environment advances all its copies in one simulator (for MuJoCo, one
``mujoco.batch.Batch``) with Gymnasium 1.x's next-step autoreset, exactly as
``SyncVectorEnv`` over single environments: copy ``i`` has its own generator (seeded with
``seed + i`` by ``reset(seed=seed)``, as ``SyncVectorEnv`` seeds its environments), the
step after an episode ends resets that copy as a single environment's ``reset()`` without
options does (a fresh draw from the condition) and ignores its action.  Inputs are
validated: an action or ``x0`` of the wrong shape, not numbers, or not finite is a
``ValueError`` that names it, and a step after the episode ended (or before ``reset``) is
Gymnasium's ``ResetNeeded``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from hybridpg_mj.conditions import ConditionConfig, Initial, initial_of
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
    initial: Initial
    """Where ``reset`` draws ``x0`` from (the condition's distribution)."""
    sensor: float = 0.0
    """Standard deviation of the observation's noise per state."""
    process: float = 0.0
    """Standard deviation of the generalised force on each degree of freedom per step."""
    action_limit: float | None = None

    @classmethod
    def of(cls, card: str, horizon: int | None = None, condition=None) -> TaskSpec:
        """The card's task; ``horizon``: steps per episode (default: the default preset's
        search horizon on the card, 600 on the cart-pole); ``condition``: its name, table
        or config (default: the paper's)."""
        cond = checked_condition(condition)
        c = task(card)
        plant = c.build()
        search = dataclasses.replace(default_search(),
                                     **card_overrides(c, "default").get("search", {}))
        T = horizon if horizon is not None else search.for_step(plant.dt).T
        if T < 1:
            raise ValueError(f"horizon must be >= 1 step, got {T}")
        x0 = np.array(c.x0 if c.x0 is not None else default_x0(plant), dtype=float)
        if cond.noise.process > 0 and not hasattr(plant, "model") \
                and not getattr(plant, "takes_forces", False):
            raise ValueError(f"condition {cond.name}: process noise needs a plant that takes "
                             f"generalised forces; {card} does not")
        try:
            initial = initial_of(cond, x0, np.asarray(c.default_spread(x0)))
        except Exception as err:  # an InputError naming the spread
            raise ValueError(str(err)) from None
        noise = cond.noise.scaled(c.noise_scale)
        q, r = c.weights(plant.n, plant.p)
        return cls(card=card, plant=plant, x0=x0, Q=np.diag(q), R=np.diag(r),
                   T=int(T), bound=VerdictConfig().bound, initial=initial,
                   sensor=noise.sensor, process=noise.process,
                   action_limit=c.action_limit)

    def action_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The actuator's limits, else ``±action_limit``, else unbounded."""
        if self.plant.input_limits is not None:
            lo, hi = self.plant.input_limits
            return np.asarray(lo, float), np.asarray(hi, float)
        limit = np.inf if self.action_limit is None else self.action_limit
        return np.full(self.plant.p, -limit), np.full(self.plant.p, limit)

    def draw_x0(self, rng: np.random.Generator) -> np.ndarray:
        """``(n,)`` one initial state of the condition (no draw for the paper's)."""
        return self.initial.draw(rng, 1)[0]


def checked_condition(condition) -> ConditionConfig:
    """``condition`` (None, a name, a table or a config) as a validated config; a
    ``ValueError`` naming what is wrong."""
    from hybridpg_mj.config import from_dict
    from hybridpg_mj.errors import InputError

    if isinstance(condition, ConditionConfig):
        cond = condition
    else:
        try:
            if condition is None:
                table = {}
            elif isinstance(condition, dict):
                table = {"name": "custom", **condition}
            else:
                table = ConditionConfig.from_name(condition)
            cond = from_dict(ConditionConfig, table)
        except InputError as err:
            raise ValueError(str(err)) from None
    try:
        cond.validate()
    except InputError as err:
        raise ValueError(str(err)) from None
    return cond


MAX_X0 = 1e3
"""The largest ``|x0_i|`` a reset accepts (as the experiments' ``task.x0``)."""


def _reals(value, what: str) -> np.ndarray:
    """``value`` as float64 (a copy), or a ``ValueError``: ``what``, and what it got."""
    try:
        if np.iscomplexobj(value):
            raise TypeError("complex")
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what}, got {type(value).__name__}") from None


def checked_x0(x0, n: int, copies: int | None = None) -> np.ndarray:
    """``options["x0"]`` as floats ``(n,)`` (or ``(copies, n)`` for a vector env, where an
    ``(n,)`` state is every copy's): a ``ValueError`` naming it otherwise (no broadcasting
    of a shorter state, nothing non-finite, nothing beyond :data:`MAX_X0`)."""
    x = _reals(x0, f"options['x0'] must be an array of {n} real numbers")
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
    a = _reals(action, f"the action must be real numbers of shape {shape}")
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
    """``b`` copies of a task in one simulator: the true state, what is observed, the step
    counters, the divergence test and the condition's draws; shared by the single and the
    vector environment.  Every draw of copy ``i`` comes from its generator ``rngs[i]``."""

    def __init__(self, spec: TaskSpec, b: int, threads: int | None):
        self.spec, self.b = spec, b
        self.sim = spec.plant.simulator(b, threads)
        self.lo, self.hi = spec.action_box()
        n = spec.plant.n
        self.x = np.zeros((b, n))
        self.seen = np.zeros((b, n))
        self.t = np.zeros(b, dtype=np.int64)
        self.limit = np.zeros(b)
        self.dofs = n // 2

    def reset(self, rows: np.ndarray, x0: np.ndarray | None, rngs) -> None:
        """Restart ``rows`` from ``x0`` (``(k, n)`` or ``(n,)``; None: a draw from the
        condition per row), then observe them."""
        n = self.spec.plant.n
        if x0 is None:
            x0 = np.array([self.spec.draw_x0(rngs[i]) for i in rows]).reshape(len(rows), n)
        x0 = np.broadcast_to(x0, (len(rows), n))
        if len(rows) == self.b:
            self.sim.set_state(x0)
        else:
            self.sim.set_rows(rows, x0)
        self.x[rows] = x0
        self.t[rows] = 0
        self.limit[rows] = self.spec.bound * np.maximum(1.0, np.abs(x0).max(axis=1))
        self._observe(rows, rngs)

    def _observe(self, rows: np.ndarray, rngs) -> None:
        self.seen[rows] = self.x[rows]
        if self.spec.sensor > 0:
            self.seen[rows] += self.spec.sensor * np.array(
                [rngs[i].standard_normal(self.spec.plant.n) for i in rows]
            ).reshape(len(rows), self.spec.plant.n)

    def step(self, U: np.ndarray, rows: np.ndarray, rngs):
        """Advance ``rows``; returns ``(reward, terminated, truncated)`` over all rows
        (meaningful on ``rows``)."""
        u = np.clip(np.asarray(U, dtype=float).reshape(self.b, -1), self.lo, self.hi)
        reward = -(quadratic(self.x, self.spec.Q) + quadratic(u, self.spec.R))
        some = None if len(rows) == self.b else rows
        if self.spec.process > 0:
            F = self.spec.process * np.array([rngs[i].standard_normal(self.dofs)
                                              for i in rows]).reshape(len(rows), self.dofs)
            self.sim.apply_forces(F, some)
        with np.errstate(over="ignore", invalid="ignore"):
            self.sim.step(u, some)
            x = self.sim.state()
            self.x[rows] = x[rows]
            self.t[rows] += 1
            out = ~(np.abs(self.x).max(axis=1) <= self.limit)  # True for NaN
        terminated = out | self.sim.faulted()
        if terminated[rows].any():
            rest = (self.spec.T - self.t) * self.limit**2 * np.trace(self.spec.Q)
            reward = np.where(terminated, -rest.astype(float), reward)
        truncated = ~terminated & (self.t >= self.spec.T)
        self._observe(rows, rngs)
        return reward, terminated, truncated


class TaskEnv(gym.Env):
    """One copy of a task card's plant as a Gymnasium environment (see the module)."""

    metadata = {"render_modes": []}

    def __init__(self, plant: str = "cartpole", horizon: int | None = None,
                 render_mode: str | None = None, condition=None):
        self.spec_ = TaskSpec.of(plant, horizon, condition)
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
        x0 = (checked_x0(options["x0"], self.spec_.plant.n) if "x0" in options else None)
        self._loops.reset(self._all, x0, [self.np_random])
        self._live = True
        return self._loops.seen[0].copy(), {}

    def step(self, action):
        if not self._live:
            raise gym.error.ResetNeeded("step() before reset() or after the episode ended "
                                        "(terminated or truncated): call reset()")
        a = checked_action(action, self.action_space.shape)
        reward, term, trunc = self._loops.step(a[None], self._all, [self.np_random])
        self._live = not (term[0] or trunc[0])
        return (self._loops.seen[0].copy(), float(reward[0]), bool(term[0]), bool(trunc[0]),
                {})


class TaskVectorEnv(VectorEnv):
    """``num_envs`` copies of a task card's plant in one simulator (next-step autoreset)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, plant: str = "cartpole", horizon: int | None = None,
                 threads: int | None = None, render_mode: str | None = None, condition=None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or not 1 <= num_envs <= 1_000_000:
            raise ValueError(f"num_envs must be an integer in [1, 1000000], got {num_envs!r}")
        self.spec_ = TaskSpec.of(plant, horizon, condition)
        self.num_envs = int(num_envs)
        n = self.spec_.plant.n
        lo, hi = self.spec_.action_box()
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float64)
        self.single_action_space = gym.spaces.Box(lo, hi, dtype=np.float64)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = render_mode
        self._loops = _Loops(self.spec_, self.num_envs, threads)
        self._rngs: list[np.random.Generator] | None = None
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._reset = False

    def _seed(self, seed) -> None:
        """Copy ``i``'s generator as ``SyncVectorEnv`` seeds its ``i``-th environment:
        ``seed + i`` (or ``seed[i]`` for a list); a fresh one for None on the first reset."""
        from gymnasium.utils import seeding

        if seed is None:
            if self._rngs is None:
                self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
            return
        seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else seed
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset(seed=...) needs one seed or {self.num_envs}, got "
                             f"{len(seeds)}")
        self._rngs = [seeding.np_random(s)[0] for s in seeds]

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        self._seed(seed)
        options = options or {}
        x0 = (checked_x0(options["x0"], self.spec_.plant.n, self.num_envs) if "x0" in options
              else None)
        self._loops.reset(np.arange(self.num_envs), x0, self._rngs)
        self._done[:] = False
        self._reset = True
        return self._loops.seen.copy(), {}

    def restart(self, rows: np.ndarray) -> np.ndarray:
        """Restart copies ``rows`` now, as a single environment's ``reset()`` without options
        (a fresh draw from each copy's generator); returns every copy's observation (for a
        same-step autoreset: :class:`~hybridpg_mj.envs.sb3.SB3VecEnv`)."""
        if not self._reset:
            raise gym.error.ResetNeeded("restart() before reset(): call reset()")
        rows = np.asarray(rows, dtype=np.int64)
        self._loops.reset(rows, None, self._rngs)
        self._done[rows] = False
        return self._loops.seen.copy()

    def step(self, actions):
        """Next-step autoreset, as ``SyncVectorEnv`` over single environments: a copy whose
        episode ended restarts as a single environment's ``reset()`` without options does
        (a fresh draw from its generator) and its action is ignored."""
        if not self._reset:
            raise gym.error.ResetNeeded("step() before reset(): call reset()")
        a = checked_action(actions, self.action_space.shape)
        again = np.flatnonzero(self._done)
        live = np.flatnonzero(~self._done)
        reward, term, trunc = self._loops.step(a, live, self._rngs)
        if again.size:
            self._loops.reset(again, None, self._rngs)
            reward[again], term[again], trunc[again] = 0.0, False, False
        self._done = term | trunc
        return self._loops.seen.copy(), reward, term, trunc, {}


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
