"""The pendulum experiment's Rerun recording (``hybridpg pendulum --rerun``).

Live (:class:`PendulumRecorder` as the search callback) or after the fact
(:func:`pendulum_recording`); both write the same entities:

* ``runs/{method}/cost``, ``grad_norm``, ``samples``, ``K/{i}_{j}`` (one series per run,
  ``run i`` as in ``runs.jsonl``) and ``outcomes/{method}`` on the ``iteration`` and
  ``samples`` timelines, logged as the search goes (see :mod:`hybridpg_mj.record.live`);
  ``runs/{method}/outcome``: a table of each run's outcome class and failure;
* at the end: ``summary/{method}/{median,p10,p90}``: C(K_m)/C(K_lin) across runs, and
  ``summary/k_star``; ``cartpole/{lqr,hybrid,model_free}``: the plant in 3-D, drawn from
  its MJCF's own geoms (``.../geoms/{name}``, posed by ``mj_kinematics``; the analytic
  cart-pole is drawn with ``models/cartpole.xml``), of the closed loop from x0 under K_lin
  and the median final gains on ``sim_time`` at the plant's step, with the top pole tip's
  whole path drawn static (``.../tip_path``, so the 3-D view shows something on any
  timeline); ``.../x`` and ``.../u``: state (named from the model's joints) and input.

The blueprint opens on the ``iteration`` timeline, on a tab with the learning curves and
the K iterates; the 3-D animation is on a second tab (switch the timeline to ``sim_time``
there: a Rerun 0.41 view cannot pick its own timeline, rerun-io/rerun#6828).
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hybridpg_mj.experiments.protocol import config_document
from hybridpg_mj.plants import make_plant
from hybridpg_mj.record.common import finite_or_nan, outcome_of, send_series
from hybridpg_mj.record.live import LiveRecorder
from hybridpg_mj.record.sinks import RerunSinks, TeeStream

METHODS = ("hybrid", "model_free")
METHOD_COLOURS = {"hybrid": [0, 114, 178], "model_free": [240, 228, 66]}  # blue, yellow
ANIMATION_STEPS = 400  # 20 s at tau = 0.05 s


def blueprint(methods: tuple[str, ...] = METHODS) -> rrb.Blueprint:
    """Tab 1 (open, timeline ``iteration``; switch to ``samples`` for Figure 4a's axis):
    learning curves, per-run cost and K iterates, outcome counts, the palette.  Tab 2: the
    closed loop in 3-D with x(t), u(t) (timeline ``sim_time``)."""
    search = rrb.Horizontal(
        rrb.Vertical(
            rrb.TimeSeriesView(origin="summary",
                               name="C(K_m)/C(K_lin): median, 10-90 % of runs, K*"),
            rrb.Tabs(*[rrb.TimeSeriesView(origin=f"runs/{m}", contents="$origin/cost",
                                          name=f"C(K_m) per run: {m}") for m in methods],
                     active_tab=0),
        ),
        rrb.Vertical(
            rrb.Tabs(*[rrb.TimeSeriesView(origin=f"runs/{m}/K", name=f"K_m per run: {m}")
                       for m in methods], active_tab=0),
            rrb.Tabs(
                rrb.TimeSeriesView(origin="outcomes", name="runs per outcome class"),
                *[rrb.TimeSeriesView(origin=f"runs/{m}", contents="$origin/grad_norm",
                                     name=f"|grad|: {m}") for m in methods],
                rrb.TimeSeriesView(origin="runs", contents="$origin/*/samples",
                                   name="samples"),
                rrb.TextDocumentView(origin="legend", name="colours"),
                *[rrb.TextDocumentView(origin=f"runs/{m}/outcome", name=f"outcomes: {m}")
                  for m in methods],
                active_tab=0,
            ),
        ),
        column_shares=[1, 1], name="search (timeline: iteration or samples)",
    )
    closed_loop = rrb.Horizontal(
        rrb.Spatial3DView(origin="cartpole", name="closed loop from x0 (LQR, hybrid, "
                          "model-free, front to back)",
                          contents=["+ $origin/**", "- $origin/*/x", "- $origin/*/u"]),
        rrb.Tabs(*[rrb.TimeSeriesView(origin=f"cartpole/{k}", name=f"x(t), u(t): {k}")
                   for k in ("lqr", *methods)]),
        column_shares=[1, 1], name="closed loop (timeline: sim_time)",
    )
    return rrb.Blueprint(
        rrb.Tabs(search, closed_loop, active_tab=0),
        rrb.TimePanel(timeline="iteration", state="expanded"),
        collapse_panels=False,
    )


class PendulumRecorder(LiveRecorder):
    """The live recording of one pendulum experiment (``2 · runs`` runs, hybrid first)."""

    def __init__(self, sinks: RerunSinks, config: dict, runs: int, *, plant: str,
                 preset: str, verdict: dict | None = None):
        groups = [METHODS[0]] * runs + [METHODS[1]] * runs
        seed = config.get("seed")
        super().__init__(
            sinks, config, application_id=f"hybridpg_pendulum_{plant}_{preset}",
            groups=groups, verdict=verdict, blueprint=blueprint(),
            recording_name=f"pendulum {plant} {preset}, {runs} + {runs} runs"
                           + ("" if seed is None else f", seed {seed}"))

    @classmethod
    def for_config(cls, sinks: RerunSinks, config, verdict: dict | None = None):
        """From a ``PendulumConfig`` (before the run: ``config.json`` comes at ``finish``)."""
        cfg = config_document("pendulum", config)
        return cls(sinks, cfg, config.runs, plant=config.plant or "model", preset=config.preset,
                   verdict=verdict)

    def finish(self, res, records: list[dict], config: dict | None = None) -> None:
        """Log what only the end knows (outcome colours, learning-curve bands, 3-D
        animation), re-send ``config`` (``config.json``) if given, and close."""
        if config is not None:
            self.send_config(config)
        replay(self, res.search, records)
        sr = res.search
        p, n = sr.K.shape[2:]
        self.set_classes([outcome_of(r) for r in records], p, n)
        _log_outcome_tables(self.rec, self.members, records)
        _log_summary(self.rec, res)
        _log_animation(self.rec, res)
        super().finish()


def replay(recorder: LiveRecorder, sr, records: list[dict] | None = None) -> None:
    """Feed the recorder the iterations of a finished search it has not seen yet."""
    M1 = sr.cost.shape[1]
    curves = None
    if records and all("outcome_curve" in r for r in records):
        curves = np.array([r["outcome_curve"] for r in records], dtype=object)
    for m in range(recorder.iterations, M1):
        active = (sr.failed_at < 0) | (m < sr.failed_at)
        it = SimpleNamespace(m=m, K=sr.K[:, m], cost=sr.cost[:, m],
                             grad_norm=sr.grad_norm[:, m], samples=sr.samples[:, m],
                             active=active)
        if curves is not None:
            it.outcome = [str(c) for c in curves[:, m]]
        recorder(it)


def _log_outcome_tables(rec: TeeStream, members: dict, records: list[dict]) -> None:
    for g, idx in members.items():
        rows = []
        for i in idx:
            r = records[i]
            why = "" if r.get("stabilised") else f"at iteration {r['failed_at']}: {r['failure']}"
            rows.append(f"| {r['run']} | {outcome_of(r)} | {why} |")
        text = "| run | outcome | failure |\n|---|---|---|\n" + "\n".join(rows)
        rec.log(f"runs/{g}/outcome", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                static=True)


def _log_summary(rec: TeeStream, res) -> None:
    sr = res.search
    it = np.arange(sr.cost.shape[1])
    labels = np.array(res.methods)
    for method in dict.fromkeys(res.methods):
        sel = labels == method
        rel = sr.cost[sel] / res.c_lin
        samples = {"samples": sr.samples[sel].max(axis=0)}
        colour = METHOD_COLOURS.get(method, [200, 200, 200])
        for name, q in (("median", 0.5), ("p10", 0.1), ("p90", 0.9)):
            values = np.quantile(rel, q, axis=0, method="inverted_cdf")
            path = f"summary/{method}/{name}"
            rec.log(path, rr.SeriesLines(names=[f"{method} {name}"], colors=[colour],
                                         widths=[2.5 if name == "median" else 1.0]),
                    static=True)
            send_series(rec, path, "iteration", it, finite_or_nan(values), extra=samples)
    rec.log("summary/k_star", rr.SeriesLines(names=["C(K*)/C(K_lin)"], colors=[[0, 200, 0]]),
            static=True)
    send_series(rec, "summary/k_star", "iteration", it,
                np.full(len(it), res.optimum.cost / res.c_lin),
                extra={"samples": sr.samples.max(axis=0)})


def _log_animation(rec: TeeStream, res) -> None:
    """The showcase's trajectories (:func:`~hybridpg_mj.experiments.pendulum.showcase`,
    simulated in the experiments' room), drawn side by side."""
    from hybridpg_mj.experiments.pendulum import showcase

    plant, labels, X, U = showcase(res, ANIMATION_STEPS)
    view = view_model(plant)
    spacing = 1.5 * view.extent
    for k, label in enumerate(labels):
        _log_bodies(rec, label, view, X[k], U[k], plant, offset=spacing * k)


class ViewModel:
    """The MJCF a plant is drawn from: its geoms posed by ``mj_kinematics`` at each state.

    ``plant`` is a :class:`~hybridpg_mj.plants.MujocoPlant`, or any plant whose state is
    laid out as ``models/cartpole.xml``'s (the analytic cart-pole)."""

    def __init__(self, mj_plant):
        import mujoco

        self.plant = mj_plant
        self.model = mj_plant.model
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.geoms = [g for g in range(m.ngeom)
                      if int(m.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)]
        mujoco.mj_kinematics(m, self.data)
        pos = self.data.geom_xpos[self.geoms]
        size = m.geom_rbound[self.geoms]
        moving = [g for g in self.geoms if m.geom_bodyid[g] != 0] or self.geoms
        self.extent = float(max(0.3, 2 * m.geom_rbound[moving].max(),
                                np.ptp(self.data.geom_xpos[moving][:, 1]) + 0.2))
        self.world_extent = float(np.abs(pos).max() + size.max())

    def poses(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(T, g, 3)`` positions and ``(T, g, 3, 3)`` rotations of the drawn geoms."""
        import mujoco

        p, m, d = self.plant, self.model, self.data
        pos = np.zeros((len(X), len(self.geoms), 3))
        mat = np.zeros((len(X), len(self.geoms), 3, 3))
        for t, x in enumerate(X):
            d.qpos[:] = p.qpos_eq
            d.qpos[p.qpos_ids] += x[: p.nq]
            mujoco.mj_kinematics(m, d)
            pos[t] = d.geom_xpos[self.geoms]
            mat[t] = d.geom_xmat[self.geoms].reshape(-1, 3, 3)
        return pos, mat


def view_model(plant) -> ViewModel:
    """The drawing of ``plant``: its own MJCF, or ``models/cartpole.xml`` for the analytic
    cart-pole (same state layout)."""
    from hybridpg_mj.plants import MujocoPlant

    return ViewModel(plant if isinstance(plant, MujocoPlant) else make_plant("cartpole"))


def _geom_shape(m, g: int, colour: list[int]):
    import mujoco

    kind, size = int(m.geom_type[g]), m.geom_size[g]
    T = mujoco.mjtGeom
    if kind == int(T.mjGEOM_BOX):
        return rr.Boxes3D(half_sizes=[size], colors=[colour], fill_mode="solid")
    if kind == int(T.mjGEOM_CAPSULE):
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]],
                             translations=[[0, 0, -size[1]]], colors=[colour])
    if kind == int(T.mjGEOM_CYLINDER):
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[colour],
                              fill_mode="solid")
    if kind == int(T.mjGEOM_SPHERE):
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[colour], fill_mode="solid")
    if kind == int(T.mjGEOM_ELLIPSOID):
        return rr.Ellipsoids3D(half_sizes=[size], colors=[colour], fill_mode="solid")
    r = float(m.geom_rbound[g])  # mesh, hfield, ...: its bounding sphere
    return rr.Ellipsoids3D(half_sizes=[[r, r, r]], colors=[colour], fill_mode="wireframe")


def _log_bodies(rec: TeeStream, label: str, view: ViewModel, X: np.ndarray, U: np.ndarray,
                plant, offset: float) -> None:
    """The closed loop ``X`` drawn from the MJCF's own geoms, one entity per geom."""
    base = f"cartpole/{label}"
    X = np.where(np.isfinite(X), X, 0.0)
    t = plant.dt * np.arange(len(X))
    m = view.model
    rec.log(base, rr.Transform3D(translation=[0.0, offset, 0.0]), static=True)
    pos, mat = view.poses(X)
    time = [rr.TimeColumn("sim_time", duration=t)]
    for k, g in enumerate(view.geoms):
        name = m.geom(g).name or f"geom{g}"
        colour = [int(255 * c) for c in m.geom_rgba[g]]
        path = f"{base}/geoms/{name}"
        rec.log(path, _geom_shape(m, g, colour), static=True)
        if m.geom_bodyid[g] == 0:  # the world's geoms do not move
            rec.log(path, rr.Transform3D(translation=pos[0, k], mat3x3=mat[0, k]), static=True)
            continue
        rec.send_columns(path, indexes=time,
                         columns=rr.Transform3D.columns(translation=pos[:, k],
                                                        mat3x3=mat[:, k]))
    # the path of the last moving geom's far end (the tip of the top pole), drawn static
    moving = [k for k, g in enumerate(view.geoms) if m.geom_bodyid[g] != 0]
    if moving:
        k = moving[-1]
        g = view.geoms[k]
        half = m.geom_size[g][1] if int(m.geom_type[g]) in (3, 5) else 0.0
        tip = pos[:, k] + mat[:, k][:, :, 2] * half
        rec.log(f"{base}/tip_path", rr.LineStrips3D([tip], colors=[[230, 130, 30, 110]],
                                                    radii=0.004), static=True)
    send_series(rec, f"{base}/x", "sim_time", t, X, plant.state_names(), duration=True)
    send_series(rec, f"{base}/u", "sim_time", t, U, plant.input_names(), duration=True)


def pendulum_recording(res, records: list[dict], path: Path, config: dict | None = None) -> None:
    """Write the whole recording of a finished pendulum experiment to ``path``."""
    cfg = res.config
    config = config if config is not None else config_document("pendulum", cfg)
    recorder = PendulumRecorder(RerunSinks(file=Path(path)), config, cfg.runs,
                                plant=cfg.plant or "model", preset=cfg.preset)
    recorder.finish(res, records, config)
