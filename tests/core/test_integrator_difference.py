"""runners/integrator_difference.py: its machinery, and the RK4 -> Euler difference it measures.

The measurement (``python runners/integrator_difference.py``) shows Euler's error against
the original RK4 model to be first order in the physics step ``h``: max |ΔA| and the
closed-loop cost difference shrink ~10x when ``h`` does (τ fixed), so the switch is a
discretisation error, not a different plant.  The bound on dmc-cartpole follows from that.
"""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from hybridpg_mj.control import linearize, lqr
from hybridpg_mj.plants.tasks import TASKS
from hybridpg_mj.rollout import evaluate

SCRIPT = Path(__file__).resolve().parents[2] / "runners" / "integrator_difference.py"


def _runner():
    spec = importlib.util.spec_from_file_location("integrator_difference", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _skip_without_assets(name: str) -> None:
    pytest.importorskip("gymnasium" if name.startswith("gym-") else "dm_control")


@pytest.fixture(scope="module")
def runner():
    return _runner()


@pytest.mark.parametrize("name", ["dmc-cartpole", "gym-inverted-pendulum",
                                  "gym-inverted-double-pendulum"])
def test_own_euler_loop_reproduces_the_project(runner, name):
    """The script's plain-mujoco loop and FD linearisation on the project's Euler model give
    the rollout engine's C(K_lin) and mjd_transitionFD's (A, B): the machinery that then
    runs on the RK4 model measures what the project measures."""
    _skip_without_assets(name)
    plant = TASKS[name].build()
    w = runner.card_weights(name, plant)
    A, B = linearize(plant)
    K = lqr(A, B, w.Q, w.R).K
    C_project = float(evaluate(plant, K[None], w.x0, w.T, w.Q, w.R, threads=1).truncated[0])
    own = runner.StepMap(plant.model, plant, plant.frame_skip)
    loop = own.closed_loop(K, w)
    assert w.T == round(TASKS[name].horizon_s / plant.dt) and loop.X.shape == (w.T + 1, plant.n)
    assert loop.warnings == 0
    assert abs(loop.cost - C_project) <= 1e-9 * C_project
    A_fd, B_fd = own.linearise(1e-6)
    assert np.abs(A_fd - A).max() < 1e-9 and np.abs(B_fd - B).max() < 1e-9


def _card_gain(runner, name: str):
    """The card's Euler plant, task weights, K_lin, physics step h and frame_skip."""
    _skip_without_assets(name)
    plant = TASKS[name].build()
    w = runner.card_weights(name, plant)
    A, B = linearize(plant)
    return plant, w, lqr(A, B, w.Q, w.R).K, float(plant.model.opt.timestep), plant.frame_skip


def test_rk4_cost_of_k_lin_on_dmc_cartpole_wall(runner):
    """K_lin (from the Euler plant) on the original RK4 dmc-cartpole-wall: finite cost, linearly
    stable, and the difference is a first-order discretisation error.

    Bound: Euler's error is O(h) against RK4 (max |ΔA| 3.8e-3 at h = 0.01 s, 3.8e-4 at
    h/10).  The measured cost difference is 5.5 % (K_lin saturates the actuator for the
    first 7 steps and drives the cart onto its ±1.8 m slider limit, where Euler stays 4
    control steps longer); 10 % allows for about twice that, and a 10x finer Euler step
    (τ fixed) must cut it at least 5x (first order predicts 10x; measured 12x).  A larger
    difference, or one that does not shrink with h, means a change in the plant or in
    this comparison, not Euler's known step error.
    """
    plant, w, K, h, fs = _card_gain(runner, "dmc-cartpole-wall")
    rk4 = runner.StepMap(runner.rk4_model(plant, h), plant, fs)
    A_r, B_r = rk4.linearise(1e-6)
    assert runner.spectral_radius(A_r - B_r @ K) < 1
    loop = rk4.closed_loop(K, w)
    C_r = loop.cost
    assert np.isfinite(C_r) and loop.warnings == 0
    C_e = runner.StepMap(plant.model, plant, fs).closed_loop(K, w).cost
    fine = runner.StepMap(runner.euler_model(plant, h / 10), plant, 10 * fs)
    C_fine = fine.closed_loop(K, w).cost
    coarse_gap, fine_gap = abs(C_e - C_r) / C_r, abs(C_fine - C_r) / C_r
    assert coarse_gap < 0.1
    assert fine_gap < coarse_gap / 5


def test_dmc_cartpole_task_does_not_depend_on_the_integrator(runner):
    """The card's x0 was chosen so that the task is the same under RK4 and Euler (no wall
    contact, well inside K_lin's region of attraction): measured 6.8e-6; bound 1e-3."""
    plant, w, K, h, fs = _card_gain(runner, "dmc-cartpole")
    rk4 = runner.StepMap(runner.rk4_model(plant, h), plant, fs).closed_loop(K, w)
    euler = runner.StepMap(plant.model, plant, fs).closed_loop(K, w)
    assert rk4.constrained == 0 and euler.constrained == 0
    assert abs(euler.cost - rk4.cost) < 1e-3 * rk4.cost
