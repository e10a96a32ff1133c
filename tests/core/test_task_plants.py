"""Task cards and plants beyond one cart-pole: built-in plants from installed packages,
any user MJCF, equilibria away from qpos = 0, saturation, and the clear errors."""

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hybridpg_mj.cli import main
from hybridpg_mj.control import fd_linearize, linearize, lqr
from hybridpg_mj.errors import InputError
from hybridpg_mj.plants import TASKS, MujocoPlant, make_model_plant, make_plant, model_path
from hybridpg_mj.rollout import evaluate
from hybridpg_mj.verdict import judge, plant_local_model

ROOT = Path(__file__).resolve().parents[2]
GYM = ("gym-inverted-pendulum", "gym-inverted-double-pendulum")


def _needs(name):
    if name in GYM:
        pytest.importorskip("gymnasium")
    if name.startswith("dmc-"):
        pytest.importorskip("dm_control")


@pytest.mark.parametrize("name", list(TASKS))
def test_builtin_plant_linearises_and_its_lqr_gain_converges_from_x0(name):
    """Each card: (A, B) at the equilibrium, K_lin stabilising the linearisation, and the
    verdict on the nonlinear plant from the card's x0 is `converged`."""
    _needs(name)
    card = TASKS[name]
    plant = make_plant(name)
    assert plant.n == len(card.x0) and plant.n in (4, 6) and plant.p == 1
    A, B = linearize(plant)
    Q, R = np.eye(plant.n), np.eye(plant.p)
    sol = lqr(A, B, Q, R)
    model = plant_local_model(plant, A, B, np.random.default_rng(0))
    j = judge(plant, model, np.zeros(1, dtype=int), sol.K[None], np.array(card.x0)[None], Q, R)
    assert j.outcome[0] == "converged"
    # the origin is the equilibrium: F(0, 0) = 0
    np.testing.assert_allclose(plant.step(np.zeros((1, plant.n)), np.zeros((1, 1))), 0,
                               atol=1e-9)


@pytest.mark.parametrize("name", ["dmc-cartpole", "dmc-cartpole-wall", *GYM])
def test_third_party_assets_come_from_the_installed_package(name):
    """dm_control's and Gymnasium's MJCF files are read where pip installed them
    (site-packages), never from a copy in this source tree."""
    _needs(name)
    path = make_plant(name).path.resolve()
    package = "dm_control" if name.startswith("dmc-") else "gymnasium"
    parts = path.parts
    assert "site-packages" in parts and parts[parts.index("site-packages") + 1] == package
    for ours in (ROOT / "models", ROOT / "hybridpg_mj"):
        assert ours not in path.parents


def test_own_models_are_in_the_wheel(tmp_path):
    """models/*.xml ship in the wheel as hybridpg_mj/models (so an installed package, not
    the source tree, provides cartpole and double-cartpole)."""
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                          "--no-build-isolation", "-q", "-w", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    if out.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {out.stderr.strip()[:200]}")
    wheel = next(tmp_path.glob("*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("cartpole.xml", "double_cartpole.xml"):
        assert f"hybridpg_mj/models/{f}" in names


def test_rk4_is_switched_with_a_notice_and_frame_skip_is_the_composed_jacobian():
    """dm_control's RK4 becomes Euler (one notice); with frame_skip 5, mjd_transitionFD's
    A^5 and Σ A^i B equal finite differences of the 5-step plant."""
    _needs("dmc-cartpole")
    plant = make_plant("dmc-cartpole")
    assert len(plant.notices) == 1 and "RK4" in plant.notices[0]
    assert plant.describe()["integrator"] == "mjINT_EULER" and plant.frame_skip == 5
    A, B = linearize(plant)
    A_fd, B_fd = fd_linearize(plant, eps=1e-6)
    np.testing.assert_allclose(A, A_fd, atol=1e-6)
    np.testing.assert_allclose(B, B_fd, atol=1e-6)


def test_gym_tilted_pole_equilibrium_is_found():
    """Gymnasium's pole is built 1 mm off-vertical over 0.6 m: its upright is
    φ = −atan(0.001 / 0.6), not 0; x = 0 is that point and stays there."""
    pytest.importorskip("gymnasium")
    plant = make_plant("gym-inverted-pendulum")
    np.testing.assert_allclose(plant.qpos_eq[plant.qpos_ids[1]], -np.arctan(0.001 / 0.6),
                               rtol=1e-3)
    x = np.zeros((1, 4))
    for _ in range(200):
        x = plant.step(x, np.zeros((1, 1)))
    assert np.abs(x).max() < 1e-9


def test_saturation_recorded_input_never_exceeds_ctrlrange():
    """dm_control's actuator saturates at ctrl = ±1: from x0, K_lin commands more, the
    recorded (applied, costed) input is clipped to ±1 and reaches it."""
    _needs("dmc-cartpole")
    plant = make_plant("dmc-cartpole")
    A, B = linearize(plant)
    K = lqr(A, B, np.eye(4), np.eye(1)).K
    x0 = np.array(TASKS["dmc-cartpole"].x0)
    assert np.abs(K @ x0).max() > 1.5  # the commanded input would exceed the range
    res = evaluate(plant, K, x0, 400, np.eye(4), np.eye(1), trajectories=True)
    assert np.abs(res.U).max() <= 1.0 and np.isclose(np.abs(res.U).max(), 1.0)
    assert res.stabilised[0]


def _user_cartpole(tmp_path, dt="0.04"):
    """Our cart-pole with renamed joints and actuator, a +y hinge axis and another step."""
    xml = (model_path("cartpole.xml").read_text()
           .replace('name="slider"', 'name="rail_x"').replace('name="hinge"', 'name="tilt"')
           .replace('joint="slider"', 'joint="rail_x"').replace('name="force"', 'name="push"')
           .replace('axis="0 -1 0"', 'axis="0 1 0"').replace('timestep="0.05"',
                                                            f'timestep="{dt}"'))
    path = tmp_path / "my_cartpole.xml"
    path.write_text(xml)
    return path


def test_user_mjcf_goes_through_linearize_cost_and_pendulum(tmp_path, capsys):
    path = _user_cartpole(tmp_path)
    assert main(["linearize", "--model", str(path), "--json", "--describe"]) == 0
    lin = json.loads(capsys.readouterr().out)
    assert lin["state"] == ["rail_x [m]", "tilt [rad]", "rail_x_dot [m/s]", "tilt_dot [rad/s]"]
    assert lin["dt"] == 0.04 and lin["spectral_radius"] < 1
    K = lin["K_lin"]
    assert K[0][1] < 0  # the +y axis mirrors the sign of the angle gain (ours: +16.8)
    assert main(["cost", "--model", str(path), "--K", json.dumps(K), "--json"]) == 0
    cost = json.loads(capsys.readouterr().out)
    assert cost["stabilised"] and cost["outcome"] == "converged"
    out = tmp_path / "run"
    assert main(["pendulum", "--model", str(path), "--runs", "2", "--iterations", "2",
                 "--set", "init_batch=64", "--set", "task.box_relative=2",
                 "--set", "verdict.horizon_s=30", "--set", "verdict.chunk_s=30",
                 "--set", "verdict.max_horizon_s=60", "--quiet",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["plant"] == path.name and s["task"]["state"][1] == "tilt [rad]"
    assert s["methods"]["hybrid"]["stabilised_rate"] == 1.0
    assert np.allclose(s["k_lin"], K)


def test_four_of_six_states_is_refused():
    """Naming only the slider and the first hinge of a double pendulum would silently
    drop the second pole: refused, naming the missing joint."""
    with pytest.raises(InputError, match=r"give 4 of the model's 6 states; missing: \['hinge2'\]"):
        MujocoPlant(model_path("double_cartpole.xml"), ("slider", "hinge1"))


BAD = {
    "no actuator": ('<mujoco><worldbody><body><joint name="h" type="hinge" axis="0 1 0"/>'
                    '<geom type="capsule" fromto="0 0 0 0 0 1" size="0.05"/></body></worldbody>'
                    '</mujoco>', "no actuator"),
    "free joint": ('<mujoco><worldbody><body><freejoint name="f"/><geom type="sphere" '
                   'size="0.1"/></body></worldbody><actuator><motor joint="f" gear="1 0 0 0 0 0"/>'
                   '</actuator></mujoco>', "'f' is a free joint"),
    "not an equilibrium": ('<mujoco><worldbody><body><joint name="z" type="slide" axis="0 0 1"/>'
                           '<geom type="sphere" size="0.1"/></body><body pos="1 0 0">'
                           '<joint name="x" type="slide" axis="1 0 0"/><geom type="sphere" '
                           'size="0.1"/></body></worldbody><actuator><motor joint="x"/>'
                           '</actuator></mujoco>', "not an equilibrium"),
    "not stabilisable": ('<mujoco><option integrator="Euler"/><worldbody><body><joint name="h" '
                         'type="hinge" axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0 0 1" '
                         'size="0.05"/></body><body pos="2 0 0"><joint name="x" type="slide" '
                         'axis="1 0 0"/><geom type="sphere" size="0.1"/></body></worldbody>'
                         '<actuator><motor joint="x"/></actuator></mujoco>', "not stabilisable"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_models_give_one_clear_line(case, tmp_path, capsys):
    xml, needle = BAD[case]
    path = tmp_path / "bad.xml"
    path.write_text(xml)
    assert main(["linearize", "--model", str(path), "--json"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "notice" not in line]
    assert len(err) == 1 and err[0].startswith("hybridpg: error: ") and needle in err[0]


def test_model_plant_equals_the_card_plant():
    """--model on our own file gives the registered plant's dynamics exactly."""
    a, b = make_model_plant(model_path("cartpole.xml")), make_plant("cartpole")
    x = np.array([[0.1, 0.3, -0.2, 0.4]])
    np.testing.assert_array_equal(a.step(x, np.ones((1, 1))), b.step(x, np.ones((1, 1))))


def test_plants_command_lists_every_card(capsys):
    assert main(["plants", "--json"]) == 0
    cards = json.loads(capsys.readouterr().out)["plants"]
    assert [c["name"] for c in cards] == list(TASKS)
    dc = next(c for c in cards if c["name"] == "double-cartpole")
    assert dc["n"] == 6 and dc["state"][2] == "hinge2 [rad]"


@pytest.mark.parametrize("name", [n for n, c in TASKS.items() if c.source is not None])
def test_skipped_idle_stages_change_no_number(name):
    """A card's plant skips collision detection only if no two geoms can collide, and the
    constraint solver only if nothing can make a constraint (checked here from the model's
    own arrays; a flag the MJCF sets itself is its own); our two models skip both.  The
    closed loop from four states, one of which fails, is bit-identical to the same plant
    with the MJCF's own flags."""
    _needs(name)
    plant = make_plant(name)
    m = plant.model
    D = mujoco.mjtDisableBit
    own = mujoco.MjModel.from_xml_path(str(TASKS[name].source.locate())).opt.disableflags
    added = m.opt.disableflags & ~own & ~int(D.mjDSBL_AUTORESET)
    collide = not own & D.mjDSBL_CONTACT and (m.npair > 0 or any(
        m.geom_contype[i] & m.geom_conaffinity[j]
        for i in range(m.ngeom) for j in range(m.ngeom)))
    constrained = collide or m.neq > 0 or bool(np.any(m.jnt_limited)) or \
        bool(np.any(m.dof_frictionloss))
    assert not (added & D.mjDSBL_CONTACT and collide)
    assert not (added & D.mjDSBL_CONSTRAINT and constrained)
    if name in ("cartpole", "double-cartpole"):
        assert added == D.mjDSBL_CONTACT | D.mjDSBL_CONSTRAINT
    full = make_plant(name)
    full.model.opt.disableflags &= ~added
    A, B = linearize(plant)
    K = np.repeat(lqr(A, B, np.eye(plant.n), np.eye(plant.p)).K[None], 4, axis=0)
    x0 = np.array(TASKS[name].x0)[None] * np.array([1.0, 2.0, 4.0, 40.0])[:, None]
    runs = [evaluate(p, K, x0, 400, np.eye(plant.n), np.eye(plant.p), trajectories=t,
                     threads=1) for p in (plant, full) for t in (False, True)]
    for a, b in ((runs[0], runs[2]), (runs[1], runs[3])):
        np.testing.assert_array_equal(a.truncated, b.truncated)
        np.testing.assert_array_equal(a.diverged, b.diverged)
    np.testing.assert_array_equal(runs[1].X, runs[3].X)
    assert runs[0].diverged.any() or not runs[0].stabilised.all()
