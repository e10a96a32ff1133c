"""Where the units of a sweep run: this machine's cores, or a Ray cluster.

Both backends take the units still to run and yield ``(unit, result)`` as units finish, in
any order; the caller persists each one.  A unit's result depends on its config only, so the
order, the worker count and the backend do not change ``summary.json``.

* ``local`` (default): a ``multiprocessing`` pool of spawned worker processes (``--workers``,
  default the machine's cores), each unit's rollouts on ``cores / workers`` threads unless its
  config sets ``threads``.  One worker runs the units in this process.  Processes, not
  threads: the search's Python between engine calls holds the GIL, and the synthetic plant is
  numpy on small arrays (measured in the README, "Sweeps").  ``--local-pool thread`` is
  kept for the comparison.  A worker whose parent dies (SIGKILL) exits within a second.
* ``ray``: one Ray task per unit (``num_cpus`` = its rollout threads, default 1);
  ``--ray-address`` joins a running cluster (every node needs this package installed),
  otherwise a local instance with ``--workers`` CPUs starts and is shut down at the end.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

from hybridpg_mj.errors import InputError
from hybridpg_mj.jobs.units import Unit, execute_unit

RAY_HINT = "--backend ray needs Ray, an optional extra: pip install 'hybridpg_mj[ray]'"


def require_ray():
    try:
        import ray
    except ImportError:
        raise InputError(RAY_HINT) from None
    return ray


def make_backend(name: str, workers: int | None, pool: str, unit_threads: int | None,
                 ray_address: str | None):
    if name == "ray":
        return RayBackend(workers, unit_threads, ray_address)
    return LocalBackend(workers, pool, unit_threads)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _run_one(item: tuple[Unit, int | None]) -> tuple[str, dict]:
    unit, threads = item
    return unit.id, execute_unit(unit.kind, unit.config, threads)


def _watch_parent() -> None:
    """Pool initializer: exit when the parent process is gone (it was killed)."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


class LocalBackend:
    def __init__(self, workers: int | None, pool: str, unit_threads: int | None):
        self.workers = workers or _cores()
        self.pool = pool
        self.threads = unit_threads or max(1, _cores() // self.workers)

    def describe(self) -> dict:
        return {"workers": self.workers, "local_pool": self.pool, "unit_threads": self.threads}

    def run(self, units: list[Unit]) -> Iterator[tuple[Unit, dict]]:
        by_id = {u.id: u for u in units}
        items = [(u, self.threads) for u in units]
        if not units:
            return
        if self.workers == 1:
            for item in items:
                uid, result = _run_one(item)
                yield by_id[uid], result
        elif self.pool == "thread":
            yield from self._threads(items, by_id)
        else:
            yield from self._processes(items, by_id)

    def _processes(self, items, by_id) -> Iterator[tuple[Unit, dict]]:
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")  # no fork of a threaded MuJoCo process
        pool = ctx.Pool(min(self.workers, len(items)), initializer=_watch_parent)
        try:
            for uid, result in pool.imap_unordered(_run_one, items, chunksize=1):
                yield by_id[uid], result
            pool.close()
            pool.join()
        finally:
            pool.terminate()

    def _threads(self, items, by_id) -> Iterator[tuple[Unit, dict]]:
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
            task = ray.remote(num_cpus=self.threads, max_retries=0)(_run_one)
            pending = {task.remote((u, self.threads)): u for u in units}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    unit = pending.pop(ref)
                    uid, result = ray.get(ref)
                    assert uid == unit.id
                    yield unit, result
        finally:
            for ref in list(locals().get("pending", {})):
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
