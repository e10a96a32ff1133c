"""Runs of a plug-in method in worker processes: the budget counted where the plug-in cannot
reach it, and any failure of the plug-in a failure of its own run only.

Each run of a plug-in (a method registered by another distribution) runs in a spawned
process of its own, with a memory limit (``RLIMIT_AS``).  Its :class:`ProxyOracle` sends
every request for costs to this process over a pipe, and this process keeps the count:
it charges the samples, refuses what exceeds the budget (the proxy raises
:class:`~hybridpg_mj.methods.protocol.BudgetExhausted`) and evaluates the requests of all
waiting runs as one batch of the engine, as :func:`~hybridpg_mj.methods.lockstep.run_lockstep`
does for the built-in methods in threads.  A run fails, with the reason recorded, when its
method

* raises (its message), returns or reports a wrong gain, asks beyond its budget again and
  again;
* thinks (between an answer and its next request, or to its end) longer than the run's
  time limit in all (a deadlock, ``sleep`` forever, a thread pool that waits on itself);
* dies (``os._exit``, a signal, a memory blow-up the limit turns into ``MemoryError``);
* imports a simulator of its own (``mujoco``): the samples it takes there cannot be counted.

The proxy holds copies of the numbers a method may read (``used``, ``budget``, ...):
setting them changes nothing but the proxy.  The benchmark's Ctrl-C or SIGTERM ends every
worker (they ignore SIGINT themselves, so one line is all the user sees).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridpg_mj.interrupts import exit_description
from hybridpg_mj.methods.protocol import (
    MAX_BATCH,
    MAX_REFUSALS,
    BudgetExhausted,
    MethodError,
    checked,
)

SIMULATORS = ("mujoco", "dm_control", "gymnasium.envs.mujoco")
"""Modules whose import in a worker means the plug-in simulates outside the oracle."""


@dataclass(frozen=True)
class Limits:
    """What a plug-in's run may take."""

    time_s: float = 60.0
    """Seconds the method may think in all (the engine's time is not counted)."""
    memory_bytes: int = 4 * 2**30
    """Address space of its worker process."""


class ProxyOracle:
    """The oracle a plug-in's run sees in its worker: the same interface as
    :class:`~hybridpg_mj.methods.protocol.Oracle`, every cost asked of the parent."""

    def __init__(self, conn, p: int, n: int, T: int, budget: int):
        self._conn, self._lock = conn, threading.Lock()
        self.p, self.n, self.T, self.budget = p, n, T, int(budget)
        self.used = 0

    @property
    def remaining(self) -> int:
        return self.budget - self.used

    def cost(self, K: np.ndarray) -> np.ndarray | float:
        K = np.asarray(K, dtype=float)
        single = K.ndim == 2
        with self._lock:  # a method's threads ask one at a time
            self._conn.send(("cost", K[None] if single else K))
            kind, value, used = self._conn.recv()
        self.used = used
        if kind == "budget":
            raise BudgetExhausted(value)
        if kind == "error":
            raise MethodError(value)
        return float(value[0]) if single else value

    def env(self):
        raise MethodError("a plug-in gets no environment: only built-in methods step one")


def _worker(conn, target: str, settings: Any, K0: np.ndarray, rng: np.random.Generator,
            p: int, n: int, T: int, budget: int, memory: int) -> None:
    """A plug-in's run in its own process (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent ends it; one line for the user
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    except (ImportError, ValueError, OSError):
        pass
    try:
        from hybridpg_mj.registry import load

        spec = load(target)
        proxy = ProxyOracle(conn, p, n, T, budget)

        def report(K) -> None:
            conn.send(("report", np.array(K, dtype=float)))

        final = spec.solve(proxy, np.array(K0), settings, rng, report)
        simulators = [m for m in SIMULATORS if m in sys.modules]
        if simulators:
            conn.send(("fail", f"it imported a simulator of its own ({simulators[0]}): the "
                               f"samples it takes there cannot be counted"))
            return
        conn.send(("done", np.array(final, dtype=float)))
    except BaseException as err:  # noqa: BLE001  (the run fails with its reason)
        try:
            conn.send(("fail", f"{type(err).__name__}: {' '.join(str(err).split())}"[:300]))
        except (OSError, ValueError):
            pass
    finally:
        conn.close()


class _Run:
    """This process's side of one worker."""

    def __init__(self, ctx, i: int, target, settings, K0, rng, p, n, T, budget, limits):
        self.i = i
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, daemon=True, args=(
            child, target, settings, K0, rng, p, n, T, budget, limits.memory_bytes))
        self.proc.start()
        child.close()
        self.request: np.ndarray | None = None
        self.used = self.refused = 0
        self.thinking = 0.0
        self.since = time.monotonic()  # thinking since
        self.done = False
        self.error = ""
        self.final: np.ndarray | None = None

    def end(self, error: str = "") -> None:
        self.done, self.error = True, self.error or error
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


def isolated_runs(target: str, settings: Any, K0: np.ndarray, rngs, p: int, n: int, T: int,
                  budget: int, evaluate: Callable[[np.ndarray, list[int]], np.ndarray],
                  limits: Limits = Limits()
                  ) -> tuple[list[list[tuple[int, np.ndarray]]], list[int], list[str]]:
    """Run ``target``'s method on every run, each in a worker: ``evaluate(K: (b, p, n),
    runs: (b,))`` gives the sampled costs of a batch of every waiting run's gains.  Returns
    per run its reports ``[(samples, K)]`` (the start first, the final gain last), the
    samples it was served and its error ('' if none)."""
    import multiprocessing
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")
    r = len(K0)
    reports: list[list[tuple[int, np.ndarray]]] = [[(0, np.array(K0[i]))] for i in range(r)]
    runs = [_Run(ctx, i, target, settings, K0[i], rngs[i], p, n, T, budget, limits)
            for i in range(r)]
    try:
        while True:
            live = [w for w in runs if not w.done]
            if not live:
                break
            thinking = [w for w in live if w.request is None]
            if not thinking:  # every live run waits for its costs: one batch
                _answer(live, evaluate, T)
                continue
            now = time.monotonic()
            left = min(limits.time_s - (w.thinking + now - w.since) for w in thinking)
            ready = wait([w.conn for w in thinking] + [w.proc.sentinel for w in thinking],
                         timeout=max(0.0, left))
            now = time.monotonic()
            for w in thinking:
                if w.conn in ready or w.conn.poll():
                    try:
                        msg = w.conn.recv()
                    except (EOFError, OSError):
                        msg = None
                    if msg is not None:
                        _receive(w, msg, reports, p, n, budget, T, now)
                        continue
                if not w.proc.is_alive() and not w.done:
                    w.end(f"its worker process died ({exit_description(w.proc.exitcode)})")
                elif w.thinking + now - w.since > limits.time_s:
                    w.end(f"it exceeded its time limit of {limits.time_s:g} s")
    finally:
        for w in runs:
            if not w.done:
                w.end("the benchmark was stopped")
    for w in runs:
        if w.final is not None and not w.error:
            reports[w.i].append((w.used, w.final))
    return reports, [w.used for w in runs], [w.error for w in runs]


def _receive(w: _Run, msg, reports, p, n, budget, T, now) -> None:
    kind, value = msg[0], msg[1]
    if kind == "report":
        try:
            reports[w.i].append((w.used, checked(value, p, n)))
        except MethodError as err:
            w.end(str(err))
        return
    if kind == "done":
        try:
            w.final = checked(value, p, n)
        except MethodError as err:
            w.end(str(err))
            return
        w.end()
        return
    if kind == "fail":
        w.end(value)
        return
    w.thinking += now - w.since  # "cost": it waits for the parent from now on
    K = np.asarray(value, dtype=float)
    if K.ndim != 3 or K.shape[1:] != (p, n):
        w.conn.send(("error", f"asked for the cost of gains of shape {K.shape}; gains are "
                              f"(b, {p}, {n})", w.used))
        w.since = now
        return
    if len(K) > MAX_BATCH or not np.all(np.isfinite(K)):
        why = (f"asked for the cost of {len(K):,} gains at once (at most {MAX_BATCH:,})"
               if len(K) > MAX_BATCH else "asked for the cost of a gain that is not finite")
        w.conn.send(("error", why, w.used))
        w.since = now
        return
    if w.used + len(K) * T > budget:
        w.refused += 1
        if w.refused > MAX_REFUSALS:
            w.end(f"asked for samples {w.refused} times beyond its budget of {budget}")
            return
        w.conn.send(("budget", f"{len(K) * T} more samples exceed the budget of {budget} "
                               f"({w.used} used)", w.used))
        w.since = now
        return
    w.request = K


def _answer(live: list[_Run], evaluate, T: int) -> None:
    """Evaluate the requests of every live run as one batch, charge and send them."""
    K = np.concatenate([w.request for w in live])
    owners = [w.i for w in live for _ in range(len(w.request))]
    costs = np.asarray(evaluate(K, owners), dtype=float)
    start = 0
    now = time.monotonic()
    for w in live:
        b = len(w.request)
        w.used += b * T
        try:
            w.conn.send(("costs", costs[start:start + b], w.used))
        except OSError:
            w.end(f"its worker process died ({exit_description(w.proc.exitcode)})")
        start += b
        w.request = None
        w.since = now


def is_plug_in(name: str) -> bool:
    """Whether ``name`` is a method another distribution registered (run isolated)."""
    from hybridpg_mj.methods import BUILT_IN

    return name not in BUILT_IN

