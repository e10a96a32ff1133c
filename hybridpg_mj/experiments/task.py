"""What every experiment on a plant shares: the search presets, the task (x0, Q, R, the
model-free box) resolved from the plant's card and the config's overrides, the plant
itself, the linear model K_lin comes from, the model-free starting gains, and the plant
flags.  Used by the pendulum (Figure 4) and the mismatch experiments.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridpg_mj.conditions import (
    ConditionConfig,
    Initial,
    evaluation_set,
    initial_of,
)
from hybridpg_mj.control import LQRError, identify_least_squares, lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.experiments.common import MAX_ENV_STEPS
from hybridpg_mj.experiments.protocol import Shortcut, identifier
from hybridpg_mj.plants import ModelError, Plant, TaskCard, task, user_card
from hybridpg_mj.plants.tasks import default_x0, relative_box, sign_box
from hybridpg_mj.search import Problem, SearchConfig
from hybridpg_mj.search.presets import (  # noqa: F401  (the presets, by their old names)
    PRESETS,
    budget_search,
    default_search,
    natural_finite_search,
    natural_search,
    paper_search,
    plain_search,
)
from hybridpg_mj.verdict import MAX_HORIZON_S, VerdictConfig

LINEAR_MODELS = ("fd", "lstsq", "nominal")


@dataclass(frozen=True)
class TaskConfig:
    """Overrides of the plant's task card (``null``: the card's value; ``hybridpg plants``)."""

    x0: tuple[float, ...] | None = None
    """The Dirac initial distribution's state, the deviation from the equilibrium, in the
    order of the plant's state names (cartpole: [y, φ, ẏ, φ̇] in m, rad, m/s, rad/s)."""
    q: tuple[float, ...] | None = None
    """Diagonal of Q (card: ones)."""
    r: tuple[float, ...] | None = None
    """Diagonal of R (card: ones)."""
    box: tuple[tuple[float, float], ...] | None = None
    """Model-free initial gains: uniform per gain entry (p·n intervals)."""
    box_scale: float | None = None
    """Scale s of the sign rule: entry i from [0, s] if K_lin,i ≥ 0 else [−s, 0] (used when
    ``box`` is null and the card has no explicit box, or when this is set)."""
    box_relative: float | None = None
    """Factor f of the relative rule: entry i between 0 and f · K_lin,i (when set and
    ``box``, ``box_scale`` are null)."""
    keyframe: str | None = None
    """MuJoCo plants: the keyframe whose qpos is the equilibrium guess (null: the one named
    "equilibrium" if the model has it, else qpos0)."""
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    """The initial distribution around ``x0``, the model ``K_lin`` comes from and the
    rollouts' noise (a name: ``paper``, ``spread``, ``spread+noisy``, ...;
    :mod:`hybridpg_mj.conditions`); ``hybridpg pendulum`` only."""

    def validate(self) -> None:
        self.condition.validate()
        for name in ("x0", "q", "r"):
            v = getattr(self, name)
            if v is not None and not all(math.isfinite(e) for e in v):
                raise InputError(f"task.{name} has non-finite entries: {list(v)}")
        if self.x0 is not None and not any(self.x0):
            raise InputError("task.x0 is the equilibrium (all zeros): there is nothing to "
                             "control")
        if (self.q is not None and min(self.q, default=0) < 0) or (
                self.r is not None and min(self.r, default=1) <= 0):
            raise InputError("task.q must be >= 0 and task.r > 0 (diagonals of Q and R)")
        for lo, hi in self.box or ():
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise InputError(f"task.box interval [{lo}, {hi}] is empty or not finite")
        for name in ("box_scale", "box_relative"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise InputError(f"task.{name} must be finite and > 0, got {v}")


@dataclass(frozen=True)
class SysIdConfig:
    """Least-squares identification (``linear_model = "lstsq"``)."""

    samples: int = 200
    """One-step transitions near the equilibrium (counted in each hybrid run's samples)."""
    scale: float = 1e-3
    """Standard deviation of the excitation: states and inputs ``N(0, scale²)``."""
    noise: float = 0.0
    """Standard deviation of Gaussian noise added to each measured next state."""

    def validate(self) -> None:
        if not 1 <= self.samples <= 10_000_000:
            raise InputError(f"sysid.samples must be in [1, 1e7], got {self.samples}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"sysid.scale must be finite and > 0, got {self.scale}")
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise InputError(f"sysid.noise must be finite and >= 0, got {self.noise}")


def plant_card(config) -> TaskCard:
    """The task card of a config's plant (a user MJCF's generic card for ``model``)."""
    return user_card(config.model) if config.model else task(config.plant)


def plant_settings(config) -> dict:
    """The config overrides the config's plant needs under its preset (its task card's
    :func:`~hybridpg_mj.plants.tasks.card_overrides`; none for an unknown plant, which
    ``validate`` reports)."""
    from hybridpg_mj.plants import TASKS
    from hybridpg_mj.plants.tasks import card_overrides

    if config.model is None and config.plant not in TASKS:
        return {}
    out = card_overrides(plant_card(config), config.preset)
    if config.model is not None and config.preset in PRESETS and config.preset != "paper":
        out["search"] = {**user_model_search(config), **out.get("search", {})}
    return out


PRESET_STEP_S = 0.05
"""The step (s) of the cart-pole the presets' horizons ``T`` were chosen on."""


def user_model_search(config) -> dict:
    """Search settings a user MJCF model gets from its size (``--model``): the preset's
    horizon in seconds (``T`` steps of the cart-pole's 0.05 s, whatever the model's step)
    and, for a preset that draws a full orthogonal frame, ``J = n · p`` directions."""
    preset = PRESETS[config.preset]()
    out: dict = {"horizon_s": preset.T * PRESET_STEP_S}
    if preset.orthogonal:
        plant = plant_card(config).build(integrator=config.integrator)
        out["J"] = plant.n * plant.p
    return out


def build_plant(config, model_error: ModelError | None = None) -> Plant:
    """The true plant of a config (with ``model_error``: the nominal model of it)."""
    return plant_card(config).build(integrator=config.integrator, model_error=model_error,
                                    keyframe=config.task.keyframe)


@dataclass(frozen=True)
class Task:
    """The task a run solved: the card with the config's overrides, resolved."""

    x0: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    box: tuple[tuple[float, float], ...]
    state: list[str]
    label: str

    def record(self) -> dict:
        return {"label": self.label, "state": self.state, "x0": self.x0,
                "q": np.diag(self.Q), "r": np.diag(self.R), "box": [list(b) for b in self.box]}


def resolve_task(config, plant: Plant, A: np.ndarray, B: np.ndarray
                 ) -> tuple[Task, np.ndarray]:
    """x0, Q, R, box of ``config`` on ``plant`` and ``K_fd``, the LQR gain of the true
    plant's linearisation ``(A, B)`` (the box rule uses its signs, so that the model-free
    starts do not depend on the linear model of the hybrid)."""
    card, t = plant_card(config), config.task
    x0 = t.x0 if t.x0 is not None else (card.x0 if card.x0 is not None
                                        else default_x0(plant))
    card_q, card_r = card.weights(plant.n, plant.p)
    q = t.q if t.q is not None else card_q
    r = t.r if t.r is not None else card_r
    name = config.model or config.plant
    for key, v, k in (("x0", x0, plant.n), ("q", q, plant.n), ("r", r, plant.p)):
        if len(v) != k:
            raise InputError(f"task.{key} has {len(v)} entries; plant {name} has n = "
                             f"{plant.n}, p = {plant.p} (state: {', '.join(plant.state_names())})")
    k_fd = lqr_gain(A, B, np.diag(q), np.diag(r), f"plant {name}")
    if t.box is not None:
        box = tuple(tuple(b) for b in t.box)
    elif t.box_scale is not None:
        box = sign_box(k_fd, t.box_scale)
    elif t.box_relative is not None:
        box = relative_box(k_fd, t.box_relative)
    elif card.box is not None:
        box = card.box
    elif card.box_relative is not None:
        box = relative_box(k_fd, card.box_relative)
    else:
        box = sign_box(k_fd, card.box_scale or float(np.abs(k_fd).max()))
    if len(box) != plant.n * plant.p:
        raise InputError(f"task.box has {len(box)} intervals; K has p·n = {plant.n * plant.p}"
                         f" entries")
    return Task(x0=np.array(x0, float), Q=np.diag(q), R=np.diag(r), box=box,
                state=plant.state_names(), label=card.label), k_fd


def sample_box_gains(
    problem: Problem, box, count: int, rng: np.random.Generator, batch: int, max_draws: int,
    *, judge_all: bool = True,
) -> tuple[np.ndarray, int, int]:
    """``count`` gains ``(count, p, n)`` from ``box`` judged ``converged`` from the problem's x0.

    Candidates are drawn ``batch`` at a time; returns the first ``count`` accepted, the
    number drawn and the number accepted (acceptance rate = accepted / drawn).  Without
    ``judge_all`` a batch's candidates are judged in their order only until ``count`` are
    found: the same gains for less simulation, but the acceptance counts are then those
    of the candidates judged.
    """
    lo, hi = np.array(box, dtype=float).T
    p, n = problem.R.shape[0], problem.Q.shape[0]
    found: list[np.ndarray] = []
    draws = accepted = 0
    while accepted < count:
        if draws >= max_draws:
            raise InputError(f"only {accepted} of {count} box gains stabilised in {draws} draws"
                             f" (set task.box or task.box_scale)")
        K = rng.uniform(lo, hi, (batch, len(lo))).reshape(batch, p, n)
        draws += batch
        # ρ(A − B K) ≥ 1 is "unstable" whatever the rollout shows: judge only the others
        # (the same verdicts; a saturating plant keeps unstable loops bounded for the
        # whole horizon, which would cost 100 s of simulation each)
        A, B = problem.model.A[0], problem.model.B[0]
        stable = np.abs(np.linalg.eigvals(A[None] - B[None] @ K)).max(axis=1) < 1
        idx = np.flatnonzero(stable)
        chunk = max(8, 2 * (count - accepted))  # doubled after each chunk: few calls
        while idx.size:
            take = idx if judge_all else idx[:chunk]
            idx, chunk = idx[take.size:], 2 * chunk
            ok = problem.judge(np.zeros(take.size, dtype=int), K[take]).outcome == "converged"
            found.append(K[take[ok]])
            accepted += int(ok.sum())
            if accepted >= count:
                break
    return np.concatenate(found)[:count], draws, accepted


def linear_model(config, plant: Plant, A_true: np.ndarray,
                 B_true: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``(A, B, samples)``: the linear model K_lin comes from, and the plant samples it cost."""
    from hybridpg_mj.control import linearize as lin

    if config.linear_model == "fd":
        return A_true, B_true, 0
    if config.linear_model == "lstsq":
        s = config.sysid
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(2,)))
        A, B = identify_least_squares(plant, rng, samples=s.samples, scale=s.scale,
                                      noise=s.noise)
        return A, B, s.samples
    A, B = lin(build_plant(config, config.model_error))
    return A, B, 0


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, what: str):
    """The LQR gain, or an :class:`InputError` saying which model is not stabilisable."""
    try:
        return lqr(A, B, Q, R).K
    except LQRError as err:
        raise InputError(f"{what}: {err}") from None


def _plants() -> list[str]:
    from hybridpg_mj.plants import PLANTS

    return list(PLANTS)


def _integrators() -> list[str]:
    from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

    return list(INTEGRATORS)


PLANT_SHORTCUTS = (
    Shortcut("--plant", "plant", "registered plant (hybridpg plants)", choices=_plants),
    Shortcut("--model", "model", "a user MJCF file (overrides --plant)", file=True),
    Shortcut("--integrator", "integrator", "integrator used instead of RK4 (default: Euler)",
             choices=_integrators),
)
"""The plant flags of every experiment on a plant."""


LINEAR_MODEL = Shortcut("--linear-model", "linear_model",
                        "(A, B) for K_lin: finite differences, least squares, or a wrong "
                        "(nominal) model", choices=lambda: list(LINEAR_MODELS))


MAX_X0 = 1e3
"""The largest ``|x0_i|`` (m, rad, m/s, rad/s) a run may start from: far beyond any card's,
well within what a double-precision simulation and its quadratic cost can hold."""


@functools.lru_cache(maxsize=64)
def _dims(plant: str | None, model: str | None, stamp: tuple, integrator: str | None,
          keyframe: str | None) -> tuple[int, int, float]:
    card = user_card(model) if model else task(plant)
    p = card.build(integrator=integrator, keyframe=keyframe)
    return p.n, p.p, p.dt


def plant_dims(config) -> tuple[int, int, float]:
    """``(n, p, dt)`` of a config's plant, built once per process (and file version)."""
    stamp: tuple = ()
    if config.model:
        try:
            st = Path(config.model).stat()
        except OSError as err:
            raise InputError(f"model {config.model}: {err.strerror or err}") from None
        stamp = (st.st_mtime_ns, st.st_size)
    return _dims(config.plant, config.model, stamp, config.integrator, config.task.keyframe)


def check_search(search: SearchConfig, n: int, p: int, dt: float, key: str = "search",
                 where: str = "") -> None:
    """The search settings that need the plant: a full frame has at most ``d = n p``
    directions, and the rollout horizon is at least one step (``key``: where the settings
    are in the config; ``where``: what the message starts with)."""
    if search.orthogonal and search.J > n * p:
        raise InputError(f"{where}{key}.J = {search.J} orthogonal directions, but K has "
                         f"only d = p n = {n * p} entries (set {key}.J <= {n * p} or "
                         f"{key}.orthogonal = false)")
    if search.horizon_s is not None and round(search.horizon_s / dt) < 1:
        raise InputError(f"{where}{key}.horizon_s = {search.horizon_s:g} s is shorter than "
                         f"one control step of {dt:g} s")
    T = search.T if search.horizon_s is None else round(search.horizon_s / dt)
    if T * dt > MAX_HORIZON_S:
        raise InputError(f"{where}{key}: a rollout of {T:,} steps is {T * dt:.3g} s of "
                         f"simulated time, longer than any horizon may be ({MAX_HORIZON_S:g} s)")


def check_verdict(verdict: VerdictConfig, dt: float) -> None:
    """Every horizon of the verdict at least one control step of ``dt`` s."""
    for name in ("horizon_s", "chunk_s"):
        value = getattr(verdict, name)
        if value < dt:
            raise InputError(f"verdict.{name} = {value:g} s is shorter than one control step "
                             f"of {dt:g} s")


def check_task(t: TaskConfig, n: int, p: int, where: str) -> None:
    """The task overrides' sizes against the plant's, and an x0 the plant can simulate."""
    for key, v, k in (("x0", t.x0, n), ("q", t.q, n), ("r", t.r, p)):
        if v is not None and len(v) != k:
            raise InputError(f"task.{key} has {len(v)} entries; {where} has n = {n}, p = {p}")
    if t.box is not None and len(t.box) != n * p:
        raise InputError(f"task.box has {len(t.box)} intervals; K has p·n = {n * p} entries")
    if t.x0 is not None and max(abs(v) for v in t.x0) > MAX_X0:
        raise InputError(f"task.x0 has an entry of {max(abs(v) for v in t.x0):.3g}, beyond what "
                         f"a run can start from (|x0_i| <= {MAX_X0:g})")


def plant_preflight(config) -> None:
    """The checks of a plant experiment's config that need its plant's sizes and step (a run
    and ``--print-config`` alike): the task's sizes, the search and the verdict."""
    n, p, dt = plant_dims(config)
    check_task(config.task, n, p, f"plant {config.model or config.plant}")
    check_search(config.search, n, p, dt)
    check_verdict(config.verdict, dt)


@dataclass(frozen=True)
class Conditioned:
    """A task under a condition (:mod:`~hybridpg_mj.conditions`)."""

    initial: Initial
    """The distribution the rollouts' ``x0`` are drawn from."""
    states: np.ndarray
    """``(m, n)`` the evaluation set (the verdict's and ``C(K)``'s states)."""
    A: np.ndarray
    B: np.ndarray
    """The condition's linear model (``K_lin``'s, and the model-informed methods')."""
    samples: int
    """Plant samples the model cost (``identified``), counted in each hybrid run."""
    model: dict
    """What the model is, for the results."""


IDENTIFICATION_KEY = 8
"""``SeedSequence(0, spawn_key=(8,))``: an ``identified`` model's excitation and noise (a
property of the task and its condition, the same for every method and seed)."""


def condition_task(cond: ConditionConfig, card: TaskCard, plant: Plant, x0: np.ndarray,
                   A_true: np.ndarray, B_true: np.ndarray,
                   integrator: str | None = None) -> Conditioned:
    """Resolve ``cond`` on a task whose card, plant, ``x0`` and true linearisation these are."""
    initial = initial_of(cond, x0, np.array(card.default_spread(x0)))
    states = evaluation_set(initial, cond.initial.states)
    m = cond.model
    if m.kind == "exact":
        return Conditioned(initial, states, A_true, B_true, 0, {"kind": "exact"})
    if m.kind == "identified":
        rng = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(IDENTIFICATION_KEY,)))
        A, B = identify_least_squares(plant, rng, samples=m.samples, scale=m.scale,
                                      noise=m.noise)
        return Conditioned(initial, states, A, B, m.samples,
                           {"kind": "identified", "samples": m.samples, "scale": m.scale,
                            "noise": m.noise})
    from hybridpg_mj.control import linearize as lin

    errors = m.errors if m.errors is not None else card.wrong
    A, B = lin(card.build(integrator=integrator, model_error=errors))
    return Conditioned(initial, states, A, B, 0,
                       {"kind": "wrong", "errors": dataclasses.asdict(errors)})


def plant_name(config) -> str:
    """The plant part of a default output name: the registered plant, or the user MJCF
    file's stem made a plain name."""
    if config.model:
        return re.sub(r"[^A-Za-z0-9_.+-]", "_", Path(config.model).stem).lstrip(".") or "model"
    return identifier(config.plant, "plant")


def plant_notices(config) -> list[str]:
    """What the user should know about the plant before the run (integrator switched)."""
    return list(build_plant(config).notices)


def search_for(search: SearchConfig, plant: Plant) -> SearchConfig:
    """The search settings on ``plant``: ``T`` from ``search.horizon_s`` and its step."""
    try:
        return search.for_step(plant.dt)
    except ValueError as err:
        raise InputError(f"search.{err}") from None


def pin_model(config):
    """``config`` with ``model_sha256`` set to the sha256 of its user MJCF file (``model``)
    and no registered ``plant`` (the model is the plant);
    an :class:`InputError` if the config already names another hash (the file changed since
    the run that wrote it)."""
    import hashlib

    if getattr(config, "model", None) is None:
        return config
    try:
        digest = hashlib.sha256(Path(config.model).read_bytes()).hexdigest()
    except OSError as err:
        raise InputError(f"model {config.model}: {err.strerror or err}") from None
    if config.model_sha256 is not None and config.model_sha256 != digest:
        raise InputError(f"model {config.model} has sha256 {digest[:12]}..., not the "
                         f"{config.model_sha256[:12]}... of model_sha256: the file changed")
    return dataclasses.replace(config, model_sha256=digest, plant=None)


@dataclass(frozen=True)
class PlantRunConfig:
    """The settings every experiment on a plant shares (the base of ``PendulumConfig`` and
    ``MismatchConfig``; saved whole in ``config.json``)."""

    plant: str | None = "cartpole"
    """Registered plant (a task card, ``hybridpg plants``); null when ``model`` is set (the run
    writes it so in ``config.json``)."""
    model: str | None = None
    """A user MJCF file (every hinge/slide joint is state): overrides ``plant``."""
    model_sha256: str | None = None
    """sha256 of ``model``, set by the run (``config.json`` pins the file: a run from it
    refuses a file that changed)."""
    integrator: str | None = None
    """Integrator used instead of RK4 (Euler, implicit, implicitfast; null: Euler)."""
    preset: str = "default"
    """Name of the search preset the settings came from."""
    search: SearchConfig = field(default_factory=lambda: default_search())
    """Search hyperparameters, the same for every method."""
    runs: int = 50
    """Runs per method."""
    seed: int = 0
    """Root of every generator (``numpy.random.SeedSequence``)."""
    task: TaskConfig = TaskConfig()
    """x0, Q, R and the model-free box (null fields: the plant's task card)."""
    sysid: SysIdConfig = SysIdConfig()
    """The least-squares identification (``lstsq`` linear models)."""
    init_batch: int = 4096
    """Candidate model-free gains drawn per batch."""
    max_init_draws: int = 4_000_000
    """Give up when this many candidates gave too few stabilising gains."""
    threads: int | None = None
    """Rollout threads (None: the cores the process may run on)."""
    verdict: VerdictConfig = VerdictConfig()
    """How a gain is judged; ``C(K)`` is the sum over ``verdict.horizon_s``."""
    k_star_scales: tuple[float, ...] = (1.0, 0.5, 0.7, 1.4, 2.0)
    """K* is the lowest BFGS minimum from ``s · K_lin`` over these ``s`` (the true
    plant's K_lin; starts with an infinite cost are skipped; the starts after the first
    only if BFGS from it stopped short, or ``k_star_always``), then from the best final
    gain of the runs if that is lower (``summary.k_star_start`` says which)."""
    k_star_always: bool = False
    """Try every start of ``k_star_scales`` even when BFGS from the first converged."""
    max_env_steps: float = MAX_ENV_STEPS
    """Refuse, before any work, a config whose estimated env-steps exceed this (about 9 h at
    600 k steps/s); raise it to run a larger one."""

    def validate_plant_run(self) -> None:
        """Raise :class:`InputError` naming the first bad shared setting."""
        from hybridpg_mj.experiments.common import check_run_settings
        from hybridpg_mj.experiments.protocol import MAX_THREADS
        from hybridpg_mj.plants import PLANTS
        from hybridpg_mj.plants.mujoco_plant import INTEGRATORS

        check_run_settings(self.runs, self.seed, self.search)
        self.verdict.validate()
        if self.model is None and self.plant not in PLANTS:
            raise InputError(f"plant must be one of {', '.join(PLANTS)}, got {self.plant!r}")
        if self.integrator is not None and self.integrator not in INTEGRATORS:
            raise InputError(f"integrator must be one of {', '.join(INTEGRATORS)}, got "
                             f"{self.integrator!r}")
        self.task.validate()
        self.sysid.validate()
        if not 1 <= self.init_batch <= 1_000_000:
            raise InputError(f"init_batch must be in [1, 1e6], got {self.init_batch}")
        if not 1 <= self.max_init_draws <= 1_000_000_000:
            raise InputError(f"max_init_draws must be in [1, 1e9], got {self.max_init_draws}")
        if not self.k_star_scales or not all(
                math.isfinite(s) and s > 0 for s in self.k_star_scales):
            raise InputError(f"k_star_scales must be finite and > 0 (and not empty), got "
                             f"{list(self.k_star_scales)}")
        if self.threads is not None and not 1 <= self.threads <= MAX_THREADS:
            raise InputError(f"threads must be in [1, {MAX_THREADS}], got {self.threads}")
