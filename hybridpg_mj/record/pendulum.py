"""The pendulum experiment's Rerun recording (``hybridpg pendulum --rerun``).

Entity tree:

* ``config``: every setting and version (markdown JSON);
* ``runs/{method}/{run}/K`` (p·n series), ``cost``, ``grad_norm``, ``samples`` on the
  ``iteration`` timeline; ``runs/{method}/{run}/outcome``: stabilised or why it failed;
* ``summary/{method}/{median,p10,p90}``: C(K_m) / C(K_lin) across runs, per iteration;
* ``cartpole/{lqr,hybrid,model_free}``: 3-D cart-pole (track, cart box, pole) of the
  closed loop from x0 under K_lin and the median final gains, on the ``sim_time``
  timeline at the plant's time step; ``.../x`` and ``.../u`` plot the state and input.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.plants import make_plant
from hybridpg_mj.record.common import finite_or_nan, log_config, open_recording, send_series
from hybridpg_mj.rollout import evaluate

STATE_NAMES = ["y [m]", "phi [rad]", "y_dot [m/s]", "phi_dot [rad/s]"]
POLE_LENGTH = 0.6  # drawn pole: pivot to tip, m (centre of mass at l = 0.3 m)
ANIMATION_STEPS = 400  # 20 s at tau = 0.05 s


def median_run(cost: np.ndarray, sel: np.ndarray) -> int:
    """Index of the run whose final cost is the median of the selected runs (inf last)."""
    idx = np.flatnonzero(sel)
    order = idx[np.argsort(cost[idx], kind="stable")]
    return int(order[(len(order) - 1) // 2])


def _log_runs(rec: rr.RecordingStream, res, records: list[dict]) -> None:
    sr = res.search
    M1 = sr.cost.shape[1]
    it = np.arange(M1)
    p, n = sr.K.shape[2:]
    names = [f"K[{i},{j}]" for i in range(p) for j in range(n)]
    for i, rec_i in enumerate(records):
        base = f"runs/{rec_i['method']}/{i}"
        send_series(rec, f"{base}/K", "iteration", it, sr.K[i].reshape(M1, p * n), names)
        send_series(rec, f"{base}/cost", "iteration", it, finite_or_nan(sr.cost[i]))
        send_series(rec, f"{base}/grad_norm", "iteration", it, finite_or_nan(sr.grad_norm[i]))
        send_series(rec, f"{base}/samples", "iteration", it, sr.samples[i])
        text = ("stabilised" if rec_i["stabilised"]
                else f"FAILED at iteration {rec_i['failed_at']}: {rec_i['failure']}")
        rec.log(f"{base}/outcome", rr.TextDocument(text), static=True)


def _log_summary(rec: rr.RecordingStream, res) -> None:
    sr = res.search
    it = np.arange(sr.cost.shape[1])
    labels = np.array(res.methods)
    for method in dict.fromkeys(res.methods):
        rel = sr.cost[labels == method] / res.c_lin
        for name, q in (("median", 0.5), ("p10", 0.1), ("p90", 0.9)):
            values = np.quantile(rel, q, axis=0, method="inverted_cdf")
            send_series(rec, f"summary/{method}/{name}", "iteration", it, finite_or_nan(values))
    send_series(rec, "summary/k_star", "iteration", it,
                np.full(len(it), res.optimum.cost / res.c_lin))


def _log_cartpole(rec: rr.RecordingStream, label: str, X: np.ndarray, U: np.ndarray,
                  dt: float, offset: float) -> None:
    base = f"cartpole/{label}"
    t = dt * np.arange(len(X))
    rec.log(base, rr.Transform3D(translation=[0.0, offset, 0.0]), static=True)
    rec.log(f"{base}/track", rr.LineStrips3D([[[-3.0, 0.0, 0.0], [3.0, 0.0, 0.0]]],
                                             colors=[[128, 128, 128]]), static=True)
    rec.log(f"{base}/cart/body", rr.Boxes3D(half_sizes=[[0.1, 0.05, 0.04]],
                                            colors=[[50, 100, 200]]), static=True)
    rec.log(f"{base}/cart/pole/rod", rr.LineStrips3D([[[0, 0, 0], [0, 0, POLE_LENGTH]]],
                                                     colors=[[230, 130, 30]], radii=0.015),
            static=True)
    time = [rr.TimeColumn("sim_time", duration=t)]
    trans = np.zeros((len(X), 3))
    trans[:, 0] = X[:, 0]
    rec.send_columns(f"{base}/cart", indexes=time,
                     columns=rr.Transform3D.columns(translation=trans))
    # the hinge axis is -y: a rotation by phi about -y is the quaternion (0, -sin, 0, cos)
    half = X[:, 1] / 2
    quat = np.stack([np.zeros_like(half), -np.sin(half), np.zeros_like(half), np.cos(half)], 1)
    rec.send_columns(f"{base}/cart/pole", indexes=time,
                     columns=rr.Transform3D.columns(quaternion=quat))
    send_series(rec, f"{base}/x", "sim_time", t, X, STATE_NAMES, duration=True)
    send_series(rec, f"{base}/u", "sim_time", t, U, ["F [N]"], duration=True)


def blueprint() -> rrb.Blueprint:
    """Default layout: animation and signals left; learning curves, per-run series (one
    quantity per tab, so the scales do not mix) and the config right.  The time panel
    starts on ``sim_time`` so the animation plays; switch to ``iteration`` for the search."""
    per_run = [
        rrb.TimeSeriesView(origin="runs", contents=f"$origin/{method}/*/{what}",
                           name=f"{what}: {method}")
        for what in ("K", "cost") for method in ("hybrid", "model_free")
    ] + [rrb.TimeSeriesView(origin="runs", contents=f"$origin/*/*/{what}", name=what)
         for what in ("grad_norm", "samples")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="cartpole", name="closed loop from x0 (LQR, hybrid, "
                                  "model-free, front to back)",
                                  contents=["+ $origin/**", "- $origin/*/x", "- $origin/*/u"]),
                rrb.Tabs(*[rrb.TimeSeriesView(origin=f"cartpole/{k}", name=f"x(t), u(t): {k}")
                           for k in ("lqr", "hybrid", "model_free")]),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="summary", name="C(K_m)/C(K_lin): median, 10-90 %"),
                rrb.Tabs(*per_run),
                rrb.TextDocumentView(origin="config", name="config"),
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=False,
    )


def pendulum_recording(res, records: list[dict], path: Path, config: dict | None = None) -> None:
    """Write the whole recording of a finished pendulum experiment to ``path``."""
    cfg = res.config
    rec = open_recording(f"hybridpg_pendulum_{cfg.plant}_{cfg.preset}", path)
    rec.send_blueprint(blueprint())
    log_config(rec, config if config is not None else {"config": cfg})
    _log_runs(rec, res, records)
    _log_summary(rec, res)
    sr = res.search
    labels = np.array(res.methods)
    gains = {"lqr": res.k_lin}
    for method in ("hybrid", "model_free"):
        gains[method] = sr.K[median_run(sr.cost[:, -1], labels == method), -1]
    plant = make_plant(cfg.plant)
    K = np.stack(list(gains.values()))
    roll = evaluate(plant, K, np.array(cfg.x0), ANIMATION_STEPS, np.diag(cfg.q),
                    np.diag(cfg.r), trajectories=True)
    for k, label in enumerate(gains):
        _log_cartpole(rec, label, roll.X[k], roll.U[k], plant.dt, offset=0.5 * k)
    rec.flush()
    rec.disconnect()
