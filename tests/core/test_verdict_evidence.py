"""``fell`` needs evidence, and the verdict is a property of the plant, not of ``--seed``.

The transient case is a measured one: the final gain of model-free run 60 of the main job
(seed 0), which the one-ratio rule at 100 s had called ``fell``.  Its ‖x‖_P first rises
(the cart is thrown to y ≈ −0.7 m), then shrinks by about 24 % per 100 s; a written-out
``mj_step`` loop below (not the project's engine) confirms that it converges."""

import dataclasses

import mujoco
import numpy as np
import pytest

from hybridpg_mj.control import linearize
from hybridpg_mj.experiments import pendulum as pend
from hybridpg_mj.plants import make_plant, model_path
from hybridpg_mj.verdict import (
    STABILISING,
    VerdictConfig,
    certify,
    judge,
    plant_local_model,
    remainder_directions,
)

X0 = np.array([0.8, 0.8, 0.2, 0.2])
Q, R = np.eye(4), np.eye(1)
RUN_60 = np.array([[-0.006256874001690477, 14.923289494069337, -2.4250500631432472,
                    3.663117094971144]])


@pytest.fixture(scope="module")
def cartpole():
    plant = make_plant("cartpole")
    A, B = linearize(plant)
    return plant, A, B, plant_local_model(plant, A, B)


def plain_loop_norms(K: np.ndarray, seconds: float, every_s: float) -> np.ndarray:
    """‖x_t‖ every ``every_s`` from a plain MuJoCo loop of models/cartpole.xml under
    ``u = clip(-K x)`` (Euler at the file's step: what the plant simulates)."""
    m = mujoco.MjModel.from_xml_path(str(model_path("cartpole.xml")))
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    d = mujoco.MjData(m)
    qs = [m.jnt_qposadr[m.joint(j).id] for j in ("slider", "hinge")]
    vs = [m.jnt_dofadr[m.joint(j).id] for j in ("slider", "hinge")]
    d.qpos[qs], d.qvel[vs] = X0[:2], X0[2:]
    lo, hi = m.actuator_ctrlrange[0] if m.actuator_ctrllimited[0] else (-np.inf, np.inf)
    every = round(every_s / m.opt.timestep)
    out = []
    for t in range(round(seconds / m.opt.timestep) + 1):
        x = np.concatenate([d.qpos[qs], d.qvel[vs]])
        if t % every == 0:
            out.append(np.linalg.norm(x))
        d.ctrl[0] = np.clip(-(K[0] @ x), lo, hi)
        mujoco.mj_step(m, d)
    return np.array(out)


def test_run_60_is_a_transient_that_converges_and_is_stabilising(cartpole):
    plant, A, B, model = cartpole
    cert = certify(model, np.zeros(1, dtype=int), RUN_60[None])
    assert 0.9998 < cert.rho[0] < 1
    # the precondition: the old one-ratio rule would fail it (‖x_100‖_P > 0.99 ‖x_0‖_P) ...
    j = judge(plant, model, np.zeros(1, dtype=int), RUN_60[None], X0, Q, R, VerdictConfig())
    from hybridpg_mj.rollout import ClosedLoop

    loop = ClosedLoop(plant, RUN_60[None], X0, Q, R)
    loop.run(round(100 / plant.dt))
    assert cert.norm(loop.x)[0] > 0.99 * cert.norm(loop.x0)[0]
    # ... an independent loop shows it converging ...
    norms = plain_loop_norms(RUN_60, 2500.0, 500.0)
    assert norms[-1] < 1e-3 * np.linalg.norm(X0) and np.all(np.diff(norms[1:]) < 0)
    # ... and the verdict does not call it a failure
    assert j.outcome[0] in STABILISING and np.isfinite(j.cost[0])


def test_fell_is_never_decided_on_the_first_chunk(cartpole):
    """Box-like gains of every kind: a ``fell`` call is made at 200 s at the earliest."""
    plant, A, B, model = cartpole
    rng = np.random.default_rng(5)
    K = rng.uniform([-15, 0, -15, 0], [0, 15, 0, 15], (400, 1, 4))
    K = K[certify(model, np.zeros(400, dtype=int), K).rho < 1][:60]
    j = judge(plant, model, np.zeros(len(K), dtype=int), K, X0, Q, R, VerdictConfig())
    fell = j.outcome == "fell"
    assert np.all(j.decided_s[fell] >= 200.0)


def test_a_loop_that_settles_elsewhere_fell(cartpole):
    """The pole turns over and the loop settles far from the equilibrium: ``fell`` (not
    ``slow``), after the transient allowance."""
    plant, A, B, model = cartpole
    K = np.array([[[-0.25, 10.66, -2.09, 5.01]]])
    j = judge(plant, model, np.zeros(1, dtype=int), K, X0, Q, R, VerdictConfig())
    assert j.rho[0] < 1 and j.outcome[0] == "fell" and j.decided_s[0] == 200.0


def test_without_extension_the_endpoint_is_the_evidence(cartpole):
    """``max_horizon_s = horizon_s``: no chunk to compare, x_T against x_0 decides."""
    plant, A, B, model = cartpole
    cfg = VerdictConfig(horizon_s=100.0, max_horizon_s=100.0)
    j = judge(plant, model, np.zeros(2, dtype=int), np.concatenate([RUN_60[None],
              np.array([[[-0.25, 10.66, -2.09, 5.01]]])]), X0, Q, R, cfg)
    assert list(j.outcome) == ["fell", "fell"] and list(j.decided_s) == [100.0, 100.0]


def test_the_remainder_bound_is_a_plant_constant(cartpole):
    """γ(s) uses fixed directions: the same for every call, and equal to an explicit
    measurement with :func:`remainder_directions`; other directions give other numbers
    (so the constant is not vacuous)."""
    plant, A, B, model = cartpole
    again = plant_local_model(plant, A, B)
    explicit = plant_local_model(plant, A, B, remainder_directions())
    other = plant_local_model(plant, A, B, np.random.default_rng(123))
    assert np.array_equal(model.gamma, again.gamma)
    assert np.array_equal(model.gamma, explicit.gamma)
    assert not np.array_equal(model.gamma, other.gamma)


@pytest.mark.slow  # two full pendulum runs; the verdict's fixed directions are its design
def test_the_verdict_does_not_depend_on_the_seed():
    """Two root seeds: identical remainder bounds, and identical verdicts on the same gains."""
    cfg = dataclasses.replace(pend.preset_config("default"), plant="cartpole-analytic",
                              runs=2, search=dataclasses.replace(pend.default_search(), M=1),
                              init_batch=512)
    a = pend.run_pendulum(dataclasses.replace(cfg, seed=1))
    b = pend.run_pendulum(dataclasses.replace(cfg, seed=2))
    assert np.array_equal(a.model.gamma, b.model.gamma)
    plant = pend.build_plant(cfg)
    K = np.concatenate([a.search.K[:, -1], b.search.K[:, -1]])
    ja = judge(plant, a.model, np.zeros(len(K), dtype=int), K, a.task.x0, a.task.Q,
               a.task.R, cfg.verdict)
    jb = judge(plant, b.model, np.zeros(len(K), dtype=int), K, b.task.x0, b.task.Q,
               b.task.R, cfg.verdict)
    assert list(ja.outcome) == list(jb.outcome) and np.array_equal(ja.cost, jb.cost)


def test_cost_and_the_experiments_judge_a_gain_the_same_way(cartpole, capsys):
    """``hybridpg cost`` splits the horizon as the experiments do (the card's verdict)."""
    import json

    from hybridpg_mj.cli import main

    plant, A, B, model = cartpole
    gains = [RUN_60, np.array([[-0.25, 10.66, -2.09, 5.01]]), np.array([[-0.221, 13.316,
                                                                        -4.104, 9.524]])]
    for K in gains:
        assert main(["cost", "--K", json.dumps(K.tolist()), "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        j = judge(plant, model, np.zeros(1, dtype=int), K[None], X0, Q, R, VerdictConfig())
        assert (out["outcome"], out["decided_s"]) == (j.outcome[0], j.decided_s[0])
        assert out["cost"] == (float(j.cost[0]) if np.isfinite(j.cost[0]) else None)
