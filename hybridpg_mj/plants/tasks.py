"""Task cards: each built-in plant with its control task (``hybridpg plants`` lists them).

A card names the model's source, the initial state ``x0`` (a Dirac distribution), the
weights ``Q = diag(q)``, ``R = diag(r)``, the model-free initial-gain box (explicit, or
the *sign rule*: gain ``k_i`` from ``[0, s]`` if ``K_lin,i ≥ 0`` else ``[−s, 0]``, scale
``s``; or the *relative rule*: ``k_i`` between 0 and ``f · K_lin,i``, used for the 6-state
plants, where fewer than 1 in 10 000 sign-rule gains is even linearly stable), the
evaluation horizon in seconds and a label.  The state is always all of the
model's joints (named by :meth:`Plant.state_names`), measured from its equilibrium.

Assets of dm_control and Gymnasium are read from the installed packages (located with
``importlib.util.find_spec``, never copied); Gymnasium is the optional ``gym`` extra,
dm_control the ``dmc`` extra.
A user MJCF (``--model PATH.xml``) gets :func:`user_card`: x0 = 0.1 on every joint
position, 0 on the velocities; ``Q = I``, ``R = I``; the relative box (between 0 and
2 K_lin per entry, as the built-in 6-state cards); with a preset other than ``paper`` the
search horizon in seconds and ``J = n · p``
(:func:`hybridpg_mj.experiments.task.user_model_search`).
"""

from __future__ import annotations

import functools
import importlib.util
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridpg_mj.errors import InputError
from hybridpg_mj.plants.analytic import CartPoleAnalytic, CartPoleParams
from hybridpg_mj.plants.base import Plant
from hybridpg_mj.plants.model_error import ModelError, edit_mjcf, edit_params
from hybridpg_mj.plants.mujoco_plant import MujocoPlant, model_path


def _for_default(search: dict) -> dict:
    """Settings for the ``default`` preset and ``budget`` (the default at T = 2000)."""
    return {"default": {"search": search}, "budget": {"search": search}}


PAPER_BOX = ((-15.0, 0.0), (0.0, 15.0), (-15.0, 0.0), (0.0, 15.0))
PAPER_X0 = (0.8, 0.8, 0.2, 0.2)


def package_asset(package: str, relative: str, extra: str | None = None) -> Path:
    """Path of ``relative`` inside the installed ``package`` (not imported, not copied)."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        hint = (f"pip install 'hybridpg_mj[{extra}]'" if extra
                else f"pip install {package.replace('_', '-')}")
        raise InputError(f"this plant needs the {package} package ({hint})")
    path = Path(list(spec.submodule_search_locations)[0]) / relative
    if not path.is_file():
        raise InputError(f"{package} is installed but has no {relative}")
    return path


@dataclass(frozen=True)
class MjcfSource:
    """Where a MuJoCo card's model comes from and how it is stepped."""

    locate: Callable[[], Path]
    """The MJCF file."""
    description: str
    """Where it is, for people."""
    frame_skip: int = 1
    """Physics steps per control step."""
    joints: tuple[str, ...] | None = None
    actuators: tuple[str, ...] | None = None

    def build(self, name: str, *, path: str | Path | None = None, dt: float | None = None,
              integrator: str | None = None, model_error: ModelError | None = None,
              keyframe: str | None = None) -> MujocoPlant:
        edit = None if model_error is None or model_error.exact else edit_mjcf(model_error)
        return MujocoPlant(path or self.locate(), self.joints, self.actuators, dt=dt,
                           name=name, keyframe=keyframe, frame_skip=self.frame_skip,
                           integrator=integrator, edit=edit)


@dataclass(frozen=True)
class TaskCard:
    """A plant and its control task."""

    name: str
    label: str
    """Title for figures and listings."""
    source: MjcfSource | None
    """The MJCF model (``None``: the analytic cart-pole)."""
    x0: tuple[float, ...] | None
    """Initial state (deviation from the equilibrium); ``None``: :func:`default_x0`."""
    box: tuple[tuple[float, float], ...] | None = None
    """Explicit model-free box per gain entry; ``None``: the sign rule with ``box_scale``."""
    box_scale: float | None = None
    """Scale ``s`` of the sign rule (``None``: ``max |K_lin|``)."""
    box_relative: float | None = None
    """Factor ``f`` of the relative rule: entry ``i`` from between 0 and ``f K_lin,i``
    (used instead of the sign rule when set)."""
    q: tuple[float, ...] | None = None
    """Diagonal of Q (``None``: ones)."""
    r: tuple[float, ...] | None = None
    """Diagonal of R (``None``: ones)."""
    horizon_s: float = 100.0
    """Evaluation horizon (s) of the cost ``C(K)`` (the config's ``verdict.horizon_s``)."""
    settings: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Preset name -> nested config overrides this plant needs with that preset
    (``{"default": {"search": {"eta": 2e-4}}}``); see :func:`card_overrides`."""
    notes: str = ""
    extra: str | None = None
    """The optional dependency group it needs."""
    tags: tuple[str, ...] = field(default_factory=tuple)
    spread: tuple[float, ...] | None = None
    """Per state, the spread of the card's initial distributions (the box's half-width, the
    Gaussian's standard deviation) under a condition that draws ``x0``
    (:mod:`hybridpg_mj.conditions`); ``None``: a quarter of ``max(|x0|, 0.1)``."""
    wrong: ModelError = ModelError(pole_mass=1.25, pole_length=0.85)
    """The card's wrong model (the ``wrong`` condition): factors on the MJCF's parameters."""
    noise_scale: float = 1.0
    """The card's factor on a condition's noise levels (sensor and process): a light plant
    takes less.  At the cart-poles' 0.05 N·m the double cart-pole's unclipped ``K_lin``
    rollouts diverge within 1.5 s (a plain ``mj_step`` loop agrees, tests/core/test_rollout.py);
    at 0.005 none do.  Its Gymnasium environment clips at ``action_limit`` and so lasts
    longer under the same noise."""
    action_limit: float | None = None
    """A physical force limit (N) for the Gymnasium environment's action box of a plant
    whose actuator does not saturate (the rollout engine does not clip at it; ``None``:
    the actuator's own limits, or an unbounded box)."""

    @property
    def physics_steps(self) -> int:
        """Simulator steps per control step (the MJCF's frame skip; 1 for the analytic
        plant)."""
        return self.source.frame_skip if self.source is not None else 1

    def weights(self, n: int, p: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The diagonals of Q ``(n,)`` and R ``(p,)``: the card's, or ones."""
        return (tuple(self.q) if self.q is not None else (1.0,) * n,
                tuple(self.r) if self.r is not None else (1.0,) * p)

    def default_spread(self, x0) -> tuple[float, ...]:
        """:attr:`spread`, or a quarter of ``max(|x0_i|, 0.1)`` per state."""
        if self.spread is not None:
            return tuple(self.spread)
        return tuple(0.25 * max(abs(float(v)), 0.1) for v in x0)

    def build(self, *, path: str | Path | None = None, dt: float | None = None,
              integrator: str | None = None, model_error: ModelError | None = None,
              keyframe: str | None = None) -> Plant:
        """The plant; with ``model_error`` the *nominal* (wrong) model of it."""
        if self.source is None:
            if path is not None or integrator is not None or keyframe is not None:
                raise InputError(f"{self.name} is not a MuJoCo plant: no MJCF file, "
                                 f"integrator or keyframe applies")
            params = CartPoleParams()
            if model_error is not None and not model_error.exact:
                params = edit_params(params, model_error)
            return CartPoleAnalytic(params, dt=dt or 0.05)
        return self.source.build(self.name, path=path, dt=dt, integrator=integrator,
                                 model_error=model_error, keyframe=keyframe)

    def source_text(self) -> str:
        return "the paper's equations (numpy)" if self.source is None else \
            self.source.description


def card_overrides(card: TaskCard, preset: str) -> dict:
    """The config overrides of ``card`` under ``preset``: its evaluation horizon and its
    settings for that preset (none for ``paper``: the paper's settings stay the paper's)."""
    if preset == "paper":
        return {}
    out: dict = {"verdict": {"horizon_s": card.horizon_s}}
    for key, value in card.settings.get(preset, {}).items():
        out[key] = {**out.get(key, {}), **value} if isinstance(value, Mapping) else value
    return out


def default_x0(plant: Plant) -> tuple[float, ...]:
    """0.1 (m or rad) on every joint position, 0 on the velocities."""
    nq = plant.n // 2
    return tuple([0.1] * nq + [0.0] * (plant.n - nq))


def sign_box(k_lin, scale: float) -> tuple[tuple[float, float], ...]:
    """The sign rule: ``[0, s]`` for a gain entry ``K_lin,i ≥ 0``, else ``[−s, 0]``."""
    return tuple((0.0, float(scale)) if k >= 0 else (-float(scale), 0.0)
                 for k in k_lin.ravel())


def relative_box(k_lin, factor: float) -> tuple[tuple[float, float], ...]:
    """The relative rule: entry ``i`` uniform between 0 and ``factor · K_lin,i``."""
    return tuple((min(0.0, factor * float(k)), max(0.0, factor * float(k)))
                 for k in k_lin.ravel())


def _dmc() -> Path:
    return package_asset("dm_control", "suite/cartpole.xml", extra="dmc")


def _gym(name: str) -> Callable[[], Path]:
    return lambda: package_asset("gymnasium", f"envs/mujoco/assets/{name}", extra="gym")


TASKS: dict[str, TaskCard] = {
    "cartpole": TaskCard(
        "cartpole", "cart-pole (MuJoCo, the paper's parameters)",
        MjcfSource(lambda: model_path("cartpole.xml"), "hybridpg_mj/models/cartpole.xml",
                   joints=("slider", "hinge"), actuators=("force",)),
        x0=PAPER_X0, box=PAPER_BOX, spread=(0.2, 0.2, 0.05, 0.05), action_limit=30.0,
        notes="the paper's x0 and box (Section 4.2); tau = 0.05 s; a box of ±(0.2, 0.2, "
              "0.05, 0.05) around x0 leaves 4.9 % of C(K_lin) to gain"),
    "cartpole-analytic": TaskCard(
        "cartpole-analytic", "cart-pole (the paper's equations, forward Euler)", None,
        x0=PAPER_X0, box=PAPER_BOX, spread=(0.2, 0.2, 0.05, 0.05), action_limit=30.0,
        notes="Magdy et al. 2019 closed form; tau = 0.05 s; a box of ±(0.2, 0.2, 0.05, 0.05) "
              "around x0 leaves 6.2 % to gain"),
    "dmc-cartpole": TaskCard(
        "dmc-cartpole", "dm_control suite cart-pole",
        MjcfSource(_dmc, "dm_control (installed): suite/cartpole.xml", frame_skip=5),
        x0=(0.0, 0.5, 0.0, 0.0), box_scale=15.0, extra="dmc",
        # a cliff (the pole falls) within 0.1 of K_lin and an ill-conditioned valley:
        # η = 3e-3 under a 0.02 trust region for 240 iterations (docs/plants.md)
        settings={"default": {"search": {"eta": 3e-3, "max_step": 0.02, "M": 240}},
                  "budget": {"search": {"eta": 3e-3, "max_step": 0.02}}},
        notes="x0: K_lin saturates the actuator for 6 control steps, the cart stays off "
              "the slider's ends (|y| <= 1.43 m) and C(K_lin) agrees with RK4's to 1e-5; "
              "hinge axis +y; actuator saturates "
              "at ctrl = ±1 (±10 N), slider limited to ±1.8 m; RK4 -> Euler at 0.01 s, "
              "5 steps per control step (tau = 0.05 s)"),
    "dmc-cartpole-wall": TaskCard(
        "dmc-cartpole-wall", "dm_control suite cart-pole, driven onto the slider's end",
        MjcfSource(_dmc, "dm_control (installed): suite/cartpole.xml", frame_skip=5),
        x0=(0.5, 0.5, 0.0, 0.0), box_scale=15.0, extra="dmc",
        # the default's 0.1 trust region steps past the edge where the saturating
        # actuator can still catch the pole (every run fell at iteration 9)
        settings=_for_default({"max_step": 0.02}),
        tags=("stress",),
        notes="a stress case outside the paper's smooth f(x): from this x0 K_lin drives "
              "the cart onto the slider's end (±1.8 m, a contact); the best known K* "
              "(about 0.4 K_lin) lies in another basin than K_lin's; otherwise "
              "dmc-cartpole"),
    "gym-inverted-pendulum": TaskCard(
        "gym-inverted-pendulum", "Gymnasium InvertedPendulum",
        MjcfSource(_gym("inverted_pendulum.xml"),
                   "gymnasium (installed): envs/mujoco/assets/inverted_pendulum.xml",
                   frame_skip=2),
        x0=(0.3, 0.3, 0.0, 0.0), box_scale=15.0, extra="gym",
        # K_lin is within 0.018 % of K*: the default's η = 1e-3 gets 95 % of it in 120
        # iterations, η = 3e-3 all of it (docs/plants.md)
        settings=_for_default({"eta": 3e-3}),
        notes="x0: K_lin converges (from (0.5, 0.5, 0, 0) it falls); pole tilted "
              "1.67 mrad: the equilibrium search finds its upright; ctrl "
              "saturates at ±3 (gear 100); RK4 -> Euler at 0.02 s, frame_skip 2 "
              "(tau = 0.04 s, Gymnasium's)"),
    "gym-inverted-double-pendulum": TaskCard(
        "gym-inverted-double-pendulum", "Gymnasium InvertedDoublePendulum",
        MjcfSource(_gym("inverted_double_pendulum.xml"),
                   "gymnasium (installed): envs/mujoco/assets/inverted_double_pendulum.xml",
                   frame_skip=5),
        x0=(0.05, 0.05, 0.05, 0.0, 0.0, 0.0), box_relative=2.0, extra="gym",
        spread=(0.1,) * 6,
        # gear 500: the cost is ~10x steeper in K than the cart-pole's; η = 1e-3 makes
        # every run climb to rho >= 1.  J = d = 6 is the default's full orthogonal frame
        settings=_for_default({"eta": 3e-4, "J": 6}),
        notes="n = 6; gravity has a 1e-5 x component (the equilibrium search tilts the "
              "poles); ctrl saturates at ±1 (gear 500); RK4 -> Euler at 0.01 s, "
              "frame_skip 5 (tau = 0.05 s, Gymnasium's); a box of ±0.1 per state around x0 "
              "leaves 3.7 % to gain (0.08 % from x0 alone)"),
    "double-cartpole": TaskCard(
        "double-cartpole", "double cart-pole (MuJoCo, ours)",
        MjcfSource(lambda: model_path("double_cartpole.xml"),
                   "hybridpg_mj/models/double_cartpole.xml", frame_skip=5),
        x0=(0.2, 0.1, 0.1, 0.0, 0.0, 0.0), box_relative=2.0,
        spread=(0.1, 0.05, 0.05, 0.05, 0.05, 0.05), action_limit=20.0, noise_scale=0.1,
        notes="n = 6; parameters in the MJCF; Euler at 0.01 s, frame_skip 5 (tau = 0.05 s); "
              "a box of ±(0.1, 0.05, ...) around x0 leaves 3.0 % to gain"),
}
DEFAULT_TASK = "cartpole"


@functools.lru_cache(maxsize=64)
def task_dims(name: str, integrator: str | None = None) -> tuple[int, int, float]:
    """``(n, p, dt)`` of the registered plant ``name`` (built once per process: the checks
    made before any work need the sizes, not a simulator)."""
    plant = task(name).build(integrator=integrator)
    return plant.n, plant.p, plant.dt


def user_card(path: str | Path) -> TaskCard:
    """The card of a user's MJCF file: every joint, the defaults of :func:`default_x0`."""
    path = Path(path)
    source = MjcfSource(lambda: path, str(path))
    return TaskCard(path.stem, f"user model {path.name}", source, x0=None, box_relative=2.0,
                    notes="user MJCF: all hinge/slide joints, all actuators; model-free box "
                          "between 0 and 2 K_lin per entry")


def task(name: str) -> TaskCard:
    """The card of a registered plant; unknown names raise :class:`InputError`."""
    if name not in TASKS:
        raise InputError(f"unknown plant {name!r}; choose one of {', '.join(TASKS)}")
    return TASKS[name]
