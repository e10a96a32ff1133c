"""Where the units of a sweep run: this machine's cores, or a Ray cluster.

Both backends take the units still to run and yield ``(unit, result)`` as units finish, in
any order; the caller persists each one.  A unit's result depends on its config only, so the
order, the worker count and the backend do not change ``summary.json``.

* ``local`` (default): spawned worker processes (``--workers``, default the machine's cores),
  each running one unit at a time, its rollouts on ``cores / workers`` threads unless its
  config sets ``threads``.  Processes, not threads: the search's Python between engine
  calls holds the GIL, and the synthetic plant is numpy on small arrays (measured in the
  README, "Sweeps").  A worker that dies (``os._exit``, a signal, the OOM killer) fails the
  unit it ran, with the reason, and a new worker takes the next unit; a worker whose parent
  dies (SIGKILL) exits within a second.  ``--local-pool thread`` runs the units in this
  process (one after another with one worker), kept for the comparison.
* ``ray``: one Ray task per unit (``num_cpus`` = its rollout threads, default 1);
  ``--ray-address`` joins a running cluster (every node needs this package installed),
  otherwise a local instance with ``--workers`` CPUs starts and is shut down at the end.
  A task that fails (its worker crashed, a node was lost) fails its unit, with the reason.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

from hybridpg_mj.errors import InputError
from hybridpg_mj.interrupts import exit_description
from hybridpg_mj.jobs.units import Unit, execute_unit, failed_record

RAY_HINT = "--backend ray needs Ray, an optional extra: pip install 'hybridpg_mj[ray]'"


def require_ray():
    try:
        import ray
    except ImportError:
        raise InputError(RAY_HINT) from None
    return ray


def make_backend(name: str, workers: int | None, pool: str, unit_threads: int | None,
                 ray_address: str | None, cache: bool = True):
    """The backend ``name``; ``cache``: units keep and reuse reference optima
    (:mod:`hybridpg_mj.files.cache`)."""
    backend = (RayBackend(workers, unit_threads, ray_address) if name == "ray"
               else LocalBackend(workers, pool, unit_threads))
    backend.cache = cache
    return backend


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _run_one(item: tuple[Unit, int | None, bool]) -> tuple[str, dict]:
    unit, threads, cache = item
    return unit.id, execute_unit(unit.kind, unit.config, threads, cache=cache)


def _run_in_worker(item: tuple[Unit, int | None, bool]) -> tuple[str, dict]:
    """:func:`_run_one` in a worker process: MuJoCo's warnings (one line per failing gain
    on the worker's stdout otherwise) are counted into the unit's timing instead; the
    command prints one notice for the sweep."""
    from hybridpg_mj.plants.mujoco_plant import collected_warnings

    with collected_warnings() as seen:
        uid, result = _run_one(item)
    result["timing"]["mujoco_warnings"] = len(seen)
    return uid, result


def _watch_parent() -> None:
    """In a worker: exit when the parent process is gone (it was killed)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _serve(conn) -> None:
    """A worker process: run the units it is sent, one at a time, until told to stop."""
    _watch_parent()
    while True:
        try:
            item = conn.recv()
        except (EOFError, OSError):
            return
        if item is None:
            return
        conn.send(_run_in_worker(item))


def died(unit: Unit, how: str) -> dict:
    """The record of a unit whose worker died: failed, with the reason."""
    return failed_record(f"its worker process died ({how}) while it ran")


class _Worker:
    """One spawned worker process and the unit it is running (``None``: idle)."""

    def __init__(self, ctx):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.unit: Unit | None = None

    def give(self, item: tuple[Unit, int | None]) -> bool:
        """Send the worker a unit; ``False`` if it is already dead (it never got it)."""
        try:
            self.conn.send(item)
        except OSError:
            return False
        self.unit = item[0]
        return True

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.conn.close()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()


class LocalBackend:
    cache = True

    def __init__(self, workers: int | None, pool: str, unit_threads: int | None):
        self.workers = workers or _cores()
        self.pool = pool
        self.threads = unit_threads or max(1, _cores() // self.workers)

    def describe(self) -> dict:
        return {"workers": self.workers, "local_pool": self.pool, "unit_threads": self.threads}

    def run(self, units: list[Unit]) -> Iterator[tuple[Unit, dict]]:
        by_id = {u.id: u for u in units}
        items = [(u, self.threads, self.cache) for u in units]
        if not units:
            return
        if self.pool == "thread":
            yield from self._threads(items, by_id)
        else:
            yield from self._processes(items)

    def _processes(self, items) -> Iterator[tuple[Unit, dict]]:
        """Units on spawned worker processes (no fork of a threaded MuJoCo process), one at
        a time each.  A worker that dies (``os._exit``, a signal, the OOM killer) fails
        exactly the unit it ran, with the reason; a new worker takes the next unit."""
        import multiprocessing
        from collections import deque
        from multiprocessing.connection import wait

        ctx = multiprocessing.get_context("spawn")
        queue = deque(items)
        pool = [_Worker(ctx) for _ in range(min(self.workers, len(items)))]

        def assign(k: int) -> None:
            """Give worker ``k`` the next unit (a fresh worker if it died idle)."""
            while queue:
                if pool[k].give(queue[0]):
                    queue.popleft()
                    return
                pool[k].kill()
                pool[k] = _Worker(ctx)

        try:
            for k in range(len(pool)):
                assign(k)
            while any(w.unit is not None for w in pool):
                busy = [w for w in pool if w.unit is not None]
                wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
                for k, w in enumerate(pool):
                    if w.unit is None:
                        continue
                    unit, uid = w.unit, None
                    if w.conn.poll():
                        try:
                            uid, result = w.conn.recv()
                        except (EOFError, OSError):
                            uid = None
                    if uid is not None:
                        assert uid == unit.id
                        w.unit = None
                        yield unit, result
                        assign(k)
                    elif not w.proc.is_alive():  # dead: its unit failed, a fresh worker goes on
                        w.kill()
                        yield unit, died(unit, exit_description(w.proc.exitcode))
                        pool[k] = _Worker(ctx) if queue else w
                        pool[k].unit = None
                        assign(k)
            for w in pool:
                w.stop()
            for w in pool:
                w.proc.join(timeout=10)
        finally:
            for w in pool:
                w.kill()

    def _threads(self, items, by_id) -> Iterator[tuple[Unit, dict]]:
        if self.workers == 1:  # in this process, one after another
            for item in items:
                uid, result = _run_one(item)
                yield by_id[uid], result
            return
        from concurrent.futures import ThreadPoolExecutor, as_completed

        ex = ThreadPoolExecutor(self.workers)
        try:
            futures = [ex.submit(_run_one, item) for item in items]
            for f in as_completed(futures):
                uid, result = f.result()
                yield by_id[uid], result
        finally:
            ex.shutdown(wait=False, cancel_futures=True)


class RayBackend:
    cache = True

    def __init__(self, workers: int | None, unit_threads: int | None, address: str | None):
        self.ray = require_ray()
        self.workers = workers
        self.threads = unit_threads or 1
        self.address = address
        self.startup_s = 0.0

    def describe(self) -> dict:
        return {"workers": self.workers, "unit_threads": self.threads,
                "ray_address": self.address, "ray_startup_s": self.startup_s,
                "ray_version": self.ray.__version__}

    def run(self, units: list[Unit]) -> Iterator[tuple[Unit, dict]]:
        if not units:
            return
        ray = self.ray
        started = False
        t0 = time.perf_counter()
        if not ray.is_initialized():
            import logging

            if self.address is not None:
                ray.init(address=self.address, logging_level=logging.ERROR,
                         log_to_driver=False)
            else:
                ray.init(num_cpus=self.workers or _cores(), include_dashboard=False,
                         logging_level=logging.ERROR, log_to_driver=False)
            started = True
        self.startup_s = time.perf_counter() - t0
        try:
            task = ray.remote(num_cpus=self.threads, max_retries=0)(_run_in_worker)
            pending = {task.remote((u, self.threads, self.cache)): u for u in units}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    unit = pending.pop(ref)
                    try:
                        uid, result = ray.get(ref)
                    except Exception as err:  # noqa: BLE001  (a crashed worker, a lost node)
                        reason = " ".join(str(err).split())[:300]
                        yield unit, failed_record(f"its Ray task failed: {type(err).__name__}:"
                                                  f" {reason}")
                        continue
                    assert uid == unit.id
                    yield unit, result
        finally:
            for ref in list(locals().get("pending", {})):
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
