"""The MuJoCo cart-pole against the paper's equations."""

import mujoco
import numpy as np
import pytest

from hybridpg_mj.control import linearize
from hybridpg_mj.errors import InputError
from hybridpg_mj.plants import CartPoleParams, MujocoPlant, make_plant, model_path
from hybridpg_mj.plants.analytic import cartpole_acceleration, cartpole_linearization

P = CartPoleParams()


def test_model_parameters_are_the_papers(cartpole):
    m = cartpole.model
    assert m.body("cart").mass[0] == pytest.approx(P.M)
    assert m.body("pole").mass[0] == pytest.approx(P.m)
    assert m.body("pole").ipos[2] == pytest.approx(P.l)
    hinge_axis = m.jnt_axis[m.joint("hinge").id]
    # inertia about the hinge axis (-y): the y component of the diagonal inertia
    assert m.body("pole").inertia[1] == pytest.approx(P.I)
    assert np.allclose(hinge_axis, [0, -1, 0])
    assert m.dof_damping[m.joint("slider").dofadr[0]] == pytest.approx(P.b)
    assert m.opt.gravity[2] == pytest.approx(-P.g)
    assert cartpole.dt == pytest.approx(0.05)
    assert not m.actuator_ctrllimited[0]


def test_mujoco_acceleration_equals_paper_equations(cartpole, rng):
    """mj_forward's qacc is the paper's continuous-time (ÿ, φ̈) at arbitrary states."""
    m, d = cartpole.model, mujoco.MjData(cartpole.model)
    X = rng.uniform(-2, 2, (50, 4))
    F = rng.uniform(-20, 20, 50)
    expected = cartpole_acceleration(P, X, F)
    for x, f, acc in zip(X, F, expected, strict=True):
        d.qpos[cartpole.qpos_ids], d.qvel[cartpole.qvel_ids] = x[:2], x[2:]
        d.ctrl[:] = f
        mujoco.mj_forward(m, d)
        np.testing.assert_allclose(d.qacc[cartpole.qvel_ids], acc, rtol=1e-10, atol=1e-10)


def _semi_implicit_euler(tau: float) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's Euler on the paper's linearisation: damping implicit, q from the new v."""
    A_c, B_c = cartpole_linearization(P)
    den = P.I * (P.M + P.m) + P.M * P.m * P.l**2
    M0 = np.array([[P.M + P.m, -P.m * P.l], [-P.m * P.l, P.I + P.m * P.l**2]])
    D = np.diag([P.b, 0.0])
    G = np.array([[0.0, 0.0], [0.0, P.m * P.g * P.l]])
    S = np.array([[1.0], [0.0]])
    assert np.allclose(np.linalg.solve(M0, G), A_c[2:, :2]) and den > 0
    Minv = np.linalg.inv(M0 + tau * D)
    Av = np.concatenate([tau * Minv @ G, np.eye(2) - tau * Minv @ D], axis=1)  # v+ rows
    Bv = tau * Minv @ S
    Aq = np.concatenate([np.eye(2), np.zeros((2, 2))], axis=1) + tau * Av  # q+ = q + τ v+
    return np.concatenate([Aq, Av]), np.concatenate([tau * Bv, Bv])


def test_transition_fd_equals_discretised_paper_model_at_tau_005(cartpole):
    """At τ = 0.05 mjd_transitionFD equals MuJoCo's Euler applied to the paper's linear
    model, to finite-difference accuracy (1e-7): the only difference from the paper's
    (I + τ A_c, τ B_c) is the integrator, O(τ²) — 0.078 on the φ row here."""
    A, B = linearize(cartpole)
    A_si, B_si = _semi_implicit_euler(0.05)
    np.testing.assert_allclose(A, A_si, atol=1e-7)
    np.testing.assert_allclose(B, B_si, atol=1e-7)
    A_c, B_c = cartpole_linearization(P)
    assert np.abs(A - (np.eye(4) + 0.05 * A_c)).max() > 1e-2  # the integrators do differ


@pytest.mark.parametrize("tau", [1e-3, 1e-4])
def test_transition_fd_small_tau_limit_is_paper_continuous_model(tau):
    """(A_d − I)/τ → A_c and B_d/τ → B_c with error O(τ) (bound 40 τ for ω² ≈ 31)."""
    plant = MujocoPlant(model_path("cartpole.xml"), ("slider", "hinge"), ("force",), dt=tau)
    A, B = linearize(plant, eps=1e-7)
    A_c, B_c = cartpole_linearization(P)
    assert np.abs((A - np.eye(4)) / tau - A_c).max() < 40 * tau
    assert np.abs(B / tau - B_c).max() < 40 * tau


def test_analytic_plant_is_forward_euler_of_paper_equations(analytic, rng):
    X = rng.uniform(-1, 1, (10, 4))
    U = rng.uniform(-5, 5, (10, 1))
    acc = cartpole_acceleration(P, X, U[:, 0])
    expected = X + 0.05 * np.concatenate([X[:, 2:], acc], axis=1)
    np.testing.assert_array_equal(analytic.step(X, U), expected)
    A, B = linearize(analytic)
    A_lin, B_lin = analytic.linear_model()
    np.testing.assert_allclose(A, A_lin, atol=1e-8)
    np.testing.assert_allclose(B, B_lin, atol=1e-8)


def test_plants_differ_by_second_order_per_step(rng):
    """One step of MuJoCo's Euler and the paper's forward Euler differ by O(τ²):
    a tenfold smaller τ shrinks the gap about a hundredfold."""
    from hybridpg_mj.plants import CartPoleAnalytic

    X = rng.uniform(-1, 1, (20, 4))
    U = rng.uniform(-5, 5, (20, 1))
    gaps = []
    for tau in (0.05, 0.005):
        mj = MujocoPlant(model_path("cartpole.xml"), ("slider", "hinge"), ("force",), dt=tau)
        gaps.append(np.abs(mj.step(X, U) - CartPoleAnalytic(P, dt=tau).step(X, U)).max())
    assert 0 < gaps[1] < 0.02 * gaps[0]


def test_state_is_looked_up_by_name(tmp_path):
    """An MJCF whose qpos addresses differ (an unrelated joint declared first) gives the
    same x = [y, φ, ẏ, φ̇] and the same dynamics: nothing relies on a bare index."""
    xml = model_path("cartpole.xml").read_text()
    dummy = ('<body name="spinner" pos="0 2 0"><joint name="spin" type="hinge" axis="0 0 1"/>'
             '<inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>\n    ')
    shifted = tmp_path / "shifted.xml"
    shifted.write_text(xml.replace('<body name="cart"', dummy + '<body name="cart"', 1))
    # the state covers every degree of freedom, so the spinner is in it (last, by name)
    plant = MujocoPlant(shifted, ("slider", "hinge", "spin"), ("force",))
    assert list(plant.qpos_ids) == [1, 2, 0] and list(plant.qvel_ids) == [1, 2, 0]
    base = make_plant("cartpole")
    x = np.array([[0.1, 0.3, -0.2, 0.4]])
    x6 = np.array([[0.1, 0.3, 0.0, -0.2, 0.4, 0.0]])
    np.testing.assert_array_equal(plant.step(x6, np.ones((1, 1)))[:, [0, 1, 3, 4]],
                                  base.step(x, np.ones((1, 1))))


def test_bad_mjcf_is_an_input_error(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(InputError, match="bad.xml"):
        make_plant("cartpole", path=str(bad))
    with pytest.raises(InputError, match="not found"):
        make_plant("cartpole", path=str(tmp_path / "missing.xml"))
    with pytest.raises(InputError, match="unknown plant"):
        make_plant("nope")


def test_state_layout_and_step_agree_with_dm_control(cartpole, rng):
    """dm_control's named indexing is an independent reference for 'joints by name':
    writing x through physics.named and stepping gives our plant's step exactly."""
    dm_mujoco = pytest.importorskip("dm_control.mujoco")

    physics = dm_mujoco.Physics.from_xml_path(str(model_path("cartpole.xml")))
    X = rng.uniform(-1, 1, (5, 4))
    U = rng.uniform(-5, 5, (5, 1))
    expected = cartpole.step(X, U)
    for x, u, x_next in zip(X, U, expected, strict=True):
        with physics.reset_context():
            physics.named.data.qpos["slider"], physics.named.data.qpos["hinge"] = x[0], x[1]
            physics.named.data.qvel["slider"], physics.named.data.qvel["hinge"] = x[2], x[3]
        physics.named.data.ctrl["force"] = u[0]
        physics.step()
        got = [physics.named.data.qpos["slider"][0], physics.named.data.qpos["hinge"][0],
               physics.named.data.qvel["slider"][0], physics.named.data.qvel["hinge"][0]]
        np.testing.assert_array_equal(got, x_next)
