"""Batched closed-loop rollouts: the cost of ``u = -K x`` over a finite horizon.

This is the hot path.  :class:`ClosedLoop` holds ``b`` closed loops at once: the plant's
simulator advances all of them (MuJoCo: in C, across threads), and the feedback, the
cost and the divergence test are computed for the whole batch in numpy between steps.
It can be advanced in chunks (the verdict in :mod:`hybridpg_mj.verdict` extends the
horizon of the loops it has not decided yet) and only on chosen rows, and its rows can be
reloaded with new gains and states: a :class:`Scheduler` keeps one large batch busy with many
*jobs* (generators that ask for :class:`Advance` of their rows and return a result), so the
policy search's rollouts and the verdicts on its iterates share every simulator call.

The cost is Algorithm 2's ``Σ_{t=0}^{T} (x_tᵀ Q x_t + u_tᵀ R u_t)`` with ``u_t = -K x_t``:
``T + 1`` terms and ``T`` transitions (the samples a rollout costs).  A plant with
``input_limits`` (a saturating actuator) gets ``u_t`` clipped to them, and the cost and
the recorded inputs are those of the clipped, applied input.

A loop has *diverged* when a state leaves ``|x_t,i| ≤ bound · max(1, ‖x_0‖_∞)`` or is not
finite, or when the simulator faulted (MuJoCo resets a simulation whose accelerations
blow up, which would otherwise turn a divergence into a finite cost).  A diverged system
is parked at the origin and no longer stepped, so it cannot blow up the simulator.

:func:`evaluate` is one finite-horizon rollout with the *fixed-window rule*
:class:`Criterion` (``‖x_T‖ ≤ converge_rtol · ‖x_0‖``): the search samples its
``truncated`` sum, and the sensitivity tables compare the verdict with this rule.
Whether a gain is a controller is decided by :func:`hybridpg_mj.verdict.judge`.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridpg_mj.plants import Plant


@dataclass(frozen=True)
class Criterion:
    """The fixed-window rule: stabilised iff bounded and ``‖x_T‖ ≤ converge_rtol ‖x_0‖``."""

    converge_rtol: float = 1e-3
    """``‖x_T‖ ≤ converge_rtol · ‖x_0‖`` is required."""
    bound: float = 1e4
    """A rollout with ``|x_t,i| > bound · max(1, ‖x_0‖_∞)`` has diverged."""


@dataclass(frozen=True)
class RolloutResult:
    """Costs ``(b,)`` (``+inf`` when not stabilised) and outcome flags ``(b,)``."""

    costs: np.ndarray
    stabilised: np.ndarray
    truncated: np.ndarray
    """``(b,)`` the plain sum over t = 0..T (Algorithm 2's Ĉ): finite unless diverged."""
    diverged: np.ndarray
    """Left the bound, went non-finite or faulted in the simulator (a subset of ~stabilised)."""
    samples: int
    """State transitions received from the plant: ``b · T``."""
    X: np.ndarray | None = None
    """``(b, T + 1, n)`` states, when trajectories were asked for."""
    U: np.ndarray | None = None
    """``(b, T + 1, p)`` inputs, when trajectories were asked for."""


def _batch_inputs(
    plant: Plant, K: np.ndarray, x0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    K = np.asarray(K, dtype=float)
    if K.ndim == 2:
        K = K[None]
    if K.ndim != 3 or K.shape[1:] != (plant.p, plant.n):
        raise ValueError(f"K must be (b, {plant.p}, {plant.n}), got {K.shape}")
    x0 = np.asarray(x0, dtype=float)
    if x0.shape[-1] != plant.n or x0.ndim > 2:
        raise ValueError(f"x0 must be ({plant.n},) or (b, {plant.n}), got {x0.shape}")
    b = max(K.shape[0], x0.shape[0] if x0.ndim == 2 else 1)
    return np.broadcast_to(K, (b, plant.p, plant.n)), np.broadcast_to(x0, (b, plant.n))


def _quad_terms(W: np.ndarray):
    """``f(x, acc, where=None)``: add the per-coordinate terms of ``xᵀ W x`` to ``acc: (b, k)``
    (only in the rows where ``where: (b, 1)`` is true), elementwise only."""
    if np.count_nonzero(W - np.diag(np.diag(W))) == 0:
        w = np.diag(W).copy()

        def diagonal(x: np.ndarray, acc: np.ndarray, where: np.ndarray | None = None) -> None:
            tmp = x * x
            tmp *= w
            if where is None:
                acc += tmp
            else:
                np.add(acc, tmp, out=acc, where=where)

        return diagonal
    pairs = [(i, j, W[i, j]) for j in range(W.shape[0]) for i in range(W.shape[0]) if W[i, j]]

    def terms(x: np.ndarray, acc: np.ndarray, where: np.ndarray | None = None) -> None:
        out = np.zeros_like(x)
        for i, j, w in pairs:
            out[:, j] += x[:, i] * w * x[:, j]
        if where is None:
            acc += out
        else:
            np.add(acc, out, out=acc, where=where)

    return terms


class ClosedLoop:
    """``b`` closed loops ``x_{t+1} = F(x_t, -K x_t)`` of one plant, advanced in chunks.

    ``K: (b, p, n)`` (or ``(p, n)``), ``x0: (b, n)`` or ``(n,)``.  Everything per system is
    elementwise (no BLAS, no reductions across a row), so a system's numbers do not depend
    on the batch it is in: batched == one-by-one, exactly.
    """

    def __init__(self, plant: Plant, K: np.ndarray, x0: np.ndarray, Q: np.ndarray,
                 R: np.ndarray, *, threads: int | None = None, bound: float = 1e4):
        K, X0 = _batch_inputs(plant, K, x0)
        self.b, self.n, self.p = K.shape[0], plant.n, plant.p
        self.dt = plant.dt
        """Time step (s) of the plant."""
        self.x0 = np.array(X0)
        self.sim = plant.simulator(self.b, threads)
        self.sim.set_state(X0)
        self._bound_factor = bound
        self._bound = bound * np.maximum(1.0, np.abs(X0).max(axis=1))
        self._q, self._r = _quad_terms(np.asarray(Q, float)), _quad_terms(np.asarray(R, float))
        self._cols = [np.array(K[:, :, j]) for j in range(self.n)]  # (b, p) each
        self.x = np.array(X0)
        """``(b, n)`` current state (zero for parked systems)."""
        self.t = np.zeros(self.b, dtype=np.int64)
        """``(b,)`` transitions simulated so far, per system."""
        self.alive = np.ones(self.b, dtype=bool)
        self.simulated = 0
        """Transitions simulated so far, all rows and loads together."""
        self.calls = 0
        """Simulator steps called so far (each advances the live rows it is given)."""
        self._limits = plant.input_limits  # u is clipped to the applied input's box
        self._acc_x = np.zeros((self.b, self.n))  # Σ_t x_t ⊙ (Q x_t), summed over columns later
        self._acc_u = np.zeros((self.b, self.p))
        self._noisy = np.zeros(self.b, dtype=bool)  # rows whose rollout has noise draws
        self._sensor: np.ndarray | None = None  # (b, steps + 1, n) what the controller adds
        self._process: np.ndarray | None = None  # (b, steps, dofs) generalised forces
        table = getattr(self.sim, "feedback_table", None)
        self._table = table(np.asarray(Q, float), np.asarray(R, float)) if table else None
        """The native feedback's table (MuJoCo plants), or None: the numpy loop."""

    @classmethod
    def empty(cls, plant: Plant, b: int, Q: np.ndarray, R: np.ndarray, *,
              threads: int | None = None, bound: float = 1e4) -> ClosedLoop:
        """``b`` free rows (parked at the origin, never stepped) for :meth:`load`."""
        loop = cls(plant, np.zeros((b, plant.p, plant.n)), np.zeros(plant.n), Q, R,
                   threads=threads, bound=bound)
        loop.alive[:] = False
        return loop

    def load(self, rows: np.ndarray, K: np.ndarray, x0: np.ndarray,
             noise: tuple | None = None) -> None:
        """Start new loops in ``rows: (k,)``: gains ``K: (k, p, n)`` from ``x0: (k, n)``, as a
        fresh :class:`ClosedLoop` of them would (zero cost, ``t = 0``, not diverged).
        ``noise``: ``(sensor (k, T + 1, n) or None, process (k, T, dofs) or None)``: at its
        step ``t`` a row's controller sees ``x_t + sensor[t]`` and the plant gets the
        generalised force ``process[t]`` (the cost is that of the true state)."""
        rows = np.asarray(rows, dtype=np.int64)
        self._load_noise(rows, noise)
        x0 = np.asarray(x0, dtype=float)
        self.sim.set_rows(rows, x0)
        self.x0[rows] = x0
        self.x[rows] = x0
        self._bound[rows] = self._bound_factor * np.maximum(1.0, np.abs(x0).max(axis=1))
        for j in range(self.n):
            self._cols[j][rows] = K[:, :, j]
        self.t[rows] = 0
        self.alive[rows] = True
        self._acc_x[rows] = 0.0
        self._acc_u[rows] = 0.0

    def _load_noise(self, rows: np.ndarray, noise: tuple | None) -> None:
        sensor, process = noise if noise is not None else (None, None)
        self._noisy[rows] = sensor is not None or process is not None
        for name, draws in (("_sensor", sensor), ("_process", process)):
            have = getattr(self, name)
            if draws is None:
                if have is not None:
                    have[rows] = 0.0
                continue
            draws = np.asarray(draws, dtype=float)
            if have is None or have.shape[1] < draws.shape[1]:
                grown = np.zeros((self.b, draws.shape[1], draws.shape[2]))
                if have is not None:
                    grown[:, :have.shape[1]] = have
                setattr(self, name, grown)
                have = grown
            have[rows] = 0.0
            have[rows, :draws.shape[1]] = draws

    def release(self, rows: np.ndarray) -> None:
        """Park ``rows``: they are no longer stepped (free for :meth:`load`)."""
        rows = np.asarray(rows, dtype=np.int64)
        self.alive[rows] = False
        self.sim.park(rows)
        self.x[rows] = 0.0

    @property
    def cost(self) -> np.ndarray:
        """``(b,)`` the sum of the stage costs accumulated so far."""
        return self.cost_of(slice(None))

    def cost_of(self, rows: np.ndarray | slice) -> np.ndarray:
        """``(k,)`` :attr:`cost` of ``rows``."""
        return self._acc_x[rows].sum(axis=1) + self._acc_u[rows].sum(axis=1)

    @property
    def diverged(self) -> np.ndarray:
        """``(b,)`` left the bound, went non-finite, or the simulator faulted."""
        return ~self.alive | self.sim.faulted()

    def run(self, steps: int, rows: np.ndarray | None = None, *,
            accumulate: bool | np.ndarray = True, final_term: bool | np.ndarray = True,
            trajectories: bool = False):
        """Advance the systems ``rows`` (bool ``(b,)``, default all) by ``steps`` transitions.

        With ``accumulate`` (a bool, or bool ``(b,)`` per row) the stage costs of ``x_t,
        u_t`` before each transition are added (and those of the last state where
        ``final_term``, likewise a bool or per row).  ``run(s1, final_term=False)`` then
        ``run(s2)`` adds exactly what ``run(s1 + s2)`` adds.  Returns ``(X, U)``,
        ``(b, steps + 1, ·)`` trajectories (zero in the rows not advanced), when
        ``trajectories``.

        Only the chosen rows are touched: their numbers are gathered into arrays of their
        own for the call (so a call on a few rows of a large loop costs what those rows
        cost) and written back at its end.

        (One loop on purpose: it is the engine's hot path, and the native feedback repeats
        its arithmetic in this order, :mod:`~hybridpg_mj.plants.native_callback`.)
        """
        b, n, p = self.b, self.n, self.p
        sel = (np.arange(b, dtype=np.int32) if rows is None
               else np.flatnonzero(np.asarray(rows, dtype=bool)).astype(np.int32))
        k = sel.size
        adds = np.broadcast_to(np.asarray(accumulate, dtype=bool), (b,))[sel]
        adds_last = adds & np.broadcast_to(np.asarray(final_term, dtype=bool), (b,))[sel]
        noisy = self._noisy[sel]
        if self._table is not None and not trajectories and not noisy.any() and native_ready():
            return self._run_native(steps, sel, adds, adds_last)
        sensor = None if self._sensor is None or not noisy.any() else self._sensor
        process = None if self._process is None or not noisy.any() else self._process
        t0 = self.t[sel].copy()  # each row's step index at the start of the call
        # the chosen rows' own copies, written back at the end
        alive, x, bound = self.alive[sel], self.x[sel], self._bound[sel]
        acc_x, acc_u = self._acc_x[sel], self._acc_u[sel]
        cols = [c[sel] for c in self._cols]
        sim = self.sim
        u, tmp = np.empty((k, p)), np.empty((k, p))
        X_all = np.zeros((k, steps + 1, n)) if trajectories else None
        U_all = np.zeros((k, steps + 1, p)) if trajectories else None
        read = sim.reader(None if k == b else sel)  # their states, after each step
        stepped = 0  # steps since ``live`` last changed (``t`` and the counters, added later)

        def rows_now():
            """What depends on ``alive``: the stepped rows (of the loop, ``None`` for all;
            and of ``sel``), the summed rows (``(k, 1)`` masks, ``None`` for all), the
            bound."""
            live = np.flatnonzero(alive)
            masks = []
            for m in (alive & adds, alive & adds_last):
                masks.append(None if m.all() else m[:, None] if m.any() else False)
            ids = None if live.size == b else sel[live]
            return (ids, live, live.size == k, *masks,
                    bound[live].min() if live.size else np.inf)

        def count() -> None:
            if stepped:
                self.t[sel[live]] += stepped
                self.simulated += live.size * stepped
                self.calls += stepped

        ids, live, everyone, summed, summed_last, bound_min = rows_now()
        with np.errstate(over="ignore", invalid="ignore"):
            try:
                for t in range(steps + 1):
                    seen = x if sensor is None else x + sensor[sel, np.minimum(
                        t0 + t, sensor.shape[1] - 1)] * noisy[:, None]  # what it measures
                    np.multiply(cols[0], seen[:, :1], out=u)
                    for j in range(1, n):
                        np.multiply(cols[j], seen[:, j : j + 1], out=tmp)
                        u += tmp
                    np.negative(u, out=u)
                    if self._limits is not None:
                        np.clip(u, self._limits[0], self._limits[1], out=u)
                    where = summed if t < steps else summed_last
                    if where is not False:  # the rows that are not summed are left as they are
                        self._q(x, acc_x, where)
                        self._r(u, acc_u, where)
                    if trajectories:
                        if not everyone:
                            u[~alive] = 0.0  # a diverged system is parked at the origin, u = 0
                        X_all[:, t], U_all[:, t] = x, u
                    if t == steps:
                        break
                    if live.size == 0:  # nothing left to simulate
                        if trajectories:
                            X_all[:, t + 1 :], U_all[:, t + 1 :] = x[:, None], u[:, None]
                        break
                    if process is not None:  # the step's random generalised forces
                        force = process[sel, np.minimum(t0 + t, process.shape[1] - 1)] \
                            * noisy[:, None]
                        sim.apply_forces(force if everyone else force[live], ids)
                    sim.step_rows(u if everyone else u[live], ids)
                    stepped += 1
                    x = read()  # parked rows read the origin
                    # every row at once: the rows not stepped are parked (0) or within their bound
                    if not np.abs(x).max() <= bound_min:
                        count()
                        stepped = 0
                        ok = np.abs(x).max(axis=1) <= bound  # False for NaN and a blow-up
                        sim.park(sel[alive & ~ok])
                        alive &= ok
                        x[~alive] = 0.0
                        ids, live, everyone, summed, summed_last, bound_min = rows_now()
            finally:  # what was simulated is kept, also when a step raised
                count()
                self.alive[sel], self.x[sel] = alive, x
                self._acc_x[sel], self._acc_u[sel] = acc_x, acc_u
        if not trajectories:
            return None
        if k == b:
            return X_all, U_all
        X_b, U_b = np.zeros((b, steps + 1, n)), np.zeros((b, steps + 1, p))
        X_b[sel], U_b[sel] = X_all, U_all
        return X_b, U_b


    def _run_native(self, steps: int, sel: np.ndarray, adds: np.ndarray,
                    adds_last: np.ndarray) -> None:
        """:meth:`run` with the feedback inside MuJoCo's loop (the simulator's
        ``feedback``): the same arithmetic in the same order, so the same numbers.  The
        call advances the live rows ``steps`` control steps (a row that leaves its bound
        stops there); the last state's bound, its stage cost (``final_term``) and the
        parking of diverged rows are done here, as the numpy loop does them."""
        alive, bound = self.alive[sel], self._bound[sel]
        acc_x, acc_u = self._acc_x[sel], self._acc_u[sel]
        live = np.flatnonzero(alive)
        if steps > 0 and live.size:
            K = np.stack([c[sel[live]] for c in self._cols], axis=2)  # (m, p, n)
            gone, count, ax, au = self.sim.feedback(
                self._table, sel[live], steps, self.x[sel[live]], K, bound[live],
                adds[live], acc_x[live], acc_u[live])
            acc_x[live], acc_u[live] = ax, au
            self.t[sel[live]] += count
            self.simulated += int(count.sum())
            self.calls += steps
            alive[live[gone]] = False
        with np.errstate(over="ignore", invalid="ignore"):
            x = self.sim.state_rows(sel)
            ok = np.abs(x).max(axis=1) <= bound  # the last state: False for NaN too
            newly = alive & ~ok
            alive &= ok
            if (~alive).any():
                self.sim.park(sel[~alive & self.alive[sel]])
                x[~alive] = 0.0
            last = alive & adds_last
            if last.any():  # the final stage cost, the numpy loop's arithmetic
                u = self._cols[0][sel] * x[:, :1]
                for j in range(1, self.n):
                    u += self._cols[j][sel] * x[:, j : j + 1]
                np.negative(u, out=u)
                if self._limits is not None:
                    np.clip(u, self._limits[0], self._limits[1], out=u)
                where = None if last.all() else last[:, None]
                self._q(x, acc_x, where)
                self._r(u, acc_u, where)
        del newly
        self.alive[sel], self.x[sel] = alive, x
        self._acc_x[sel], self._acc_u[sel] = acc_x, acc_u


def native_ready() -> bool:
    """Whether the native feedback runs (:func:`hybridpg_mj.plants.native.status`)."""
    from hybridpg_mj.plants import native

    return native.status() is None


# ----------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Advance:
    """A job's request: advance its loops ``rows`` (indices into the shared loop) by
    ``steps`` transitions, as :meth:`ClosedLoop.run` with these flags would."""

    rows: np.ndarray
    steps: int
    accumulate: bool = True
    final_term: bool = True


Job = Generator[Advance, None, Any]
"""A computation on some rows of a :class:`ClosedLoop`: it yields :class:`Advance` requests
(reading the loop's ``x``, ``cost_of``, ``diverged`` and ``t`` between them) and returns its
result."""


class Scheduler:
    """Many jobs on one :class:`ClosedLoop`, advanced together.

    Each :meth:`tick` advances every pending request by the smallest number of steps any of
    them still needs, in one :meth:`ClosedLoop.run` (so one simulator call per step for all
    of them); a request cut by a tick is continued without the final term, which adds
    exactly what one call would.  A job's rows must not be in another job's requests."""

    def __init__(self, loop: ClosedLoop):
        self.loop = loop
        self._pending: list[list] = []  # [job, request, steps left, on_done]

    def submit(self, job: Job, on_done: Callable[[Any], None]) -> None:
        """Start ``job``; ``on_done(result)`` is called when it returns (perhaps at once)."""
        try:
            req = next(job)
        except StopIteration as stop:
            on_done(stop.value)
            return
        self._pending.append([job, req, req.steps, on_done])

    @property
    def busy(self) -> bool:
        return bool(self._pending)

    def tick(self) -> int:
        """Advance every pending request; finish the jobs that returned.  Returns the steps
        advanced (0 when nothing is pending)."""
        if not self._pending:
            return 0
        steps = min(p[2] for p in self._pending)
        b = self.loop.b
        rows, adds, last = (np.zeros(b, dtype=bool) for _ in range(3))
        for _, req, left, _ in self._pending:
            rows[req.rows] = True
            adds[req.rows] = req.accumulate
            last[req.rows] = req.final_term and left == steps
        self.loop.run(steps, rows, accumulate=adds, final_term=last)
        done, still = [], []
        for entry in self._pending:
            entry[2] -= steps
            if entry[2] > 0:
                still.append(entry)
                continue
            try:
                entry[1] = entry[0].send(None)
                entry[2] = entry[1].steps
                still.append(entry)
            except StopIteration as stop:
                done.append((entry[3], stop.value))
        self._pending = still
        for on_done, value in done:
            on_done(value)
        return steps


def drive(loop: ClosedLoop, job: Job) -> Any:
    """Run one job alone on ``loop``; return its result."""
    engine, result = Scheduler(loop), []
    engine.submit(job, result.append)
    while engine.busy:
        engine.tick()
    return result[0]


def evaluate(
    plant: Plant,
    K: np.ndarray,
    x0: np.ndarray,
    T: int,
    Q: np.ndarray,
    R: np.ndarray,
    *,
    threads: int | None = None,
    trajectories: bool = False,
    criterion: Criterion = Criterion(),
    noise: tuple | None = None,
) -> RolloutResult:
    """Closed-loop cost of ``b`` gains, ``K: (b, p, n)`` from ``x0: (b, n)`` or ``(n,)``,
    judged by the fixed-window rule ``criterion``.

    Memory is ``O(b)`` unless ``trajectories`` is set, then ``O(b T)``.
    """
    if T < 1:
        raise ValueError(f"T must be >= 1, got {T}")
    loop = ClosedLoop(plant, K, x0, Q, R, threads=threads, bound=criterion.bound)
    if noise is not None:  # ``(sensor, process)`` draws of the rows (ClosedLoop.load)
        loop._load_noise(np.arange(loop.b), noise)
    traj = loop.run(T, trajectories=trajectories)
    with np.errstate(over="ignore", invalid="ignore"):
        cost = loop.cost
        diverged = loop.diverged
        converged = (np.linalg.norm(loop.x, axis=1)
                     <= criterion.converge_rtol * np.linalg.norm(loop.x0, axis=1))
    stabilised = ~diverged & converged & np.isfinite(cost)
    X, U = traj if trajectories else (None, None)
    return RolloutResult(
        costs=np.where(stabilised, cost, np.inf),
        stabilised=stabilised,
        truncated=np.where(diverged, np.inf, cost),
        diverged=diverged,
        samples=loop.b * T,
        X=X,
        U=U,
    )
