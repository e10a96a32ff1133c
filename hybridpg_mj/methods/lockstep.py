"""Many runs of sequential methods with their rollouts batched.

A method like Nelder–Mead asks for one cost at a time; a run of it alone would drive the
engine one rollout per call.  :func:`run_lockstep` runs each run in its own thread and
gathers their requests: whenever every unfinished run is waiting for a cost, the requests
are evaluated as one batch.  A run's numbers do not depend on which others share its batch
(the engine is exact row by row), so the result is the same as running the runs one by
one; the threads only decide what is batched with what.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Evaluate = Callable[[np.ndarray, np.ndarray], np.ndarray]


def run_lockstep(evaluate: Evaluate, jobs: Sequence[Callable[[Evaluate], Any]],
                 owners: bool = False) -> list[tuple[Any, BaseException | None]]:
    """Run ``jobs[i](evaluate_i)`` concurrently; ``evaluate_i(K: (b, p, n), x0: (b, n))``
    blocks until the batch it joined is done.  Returns ``(value, None)`` or ``(None,
    error)`` per job, in order.  ``owners``: ``evaluate`` is called with ``(K, runs)``,
    the job of every row, and the jobs' second argument is their list of those."""
    cond = threading.Condition()
    pending: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    answers: dict[int, Any] = {}
    alive = len(jobs)
    out: list[tuple[Any, BaseException | None]] = [(None, None)] * len(jobs)

    def proxy(i: int) -> Evaluate:
        def ask(K: np.ndarray, x0) -> np.ndarray:
            with cond:
                pending[i] = (np.asarray(K, float), x0 if owners else np.asarray(x0, float))
                cond.notify_all()
                cond.wait_for(lambda: i in answers)
                answer = answers.pop(i)
            if isinstance(answer, BaseException):
                raise answer
            return answer
        return ask

    def work(i: int) -> None:
        nonlocal alive
        try:
            out[i] = (jobs[i](proxy(i)), None)
        except BaseException as err:  # noqa: BLE001  (the job's failure is its result)
            out[i] = (None, err)
        finally:
            with cond:
                alive -= 1
                cond.notify_all()

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(len(jobs))]
    for t in threads:
        t.start()
    while True:
        with cond:
            cond.wait_for(lambda: len(pending) == alive)
            if alive == 0:
                break
            batch = sorted(pending.items())
            pending.clear()
        sizes = [len(K) for _, (K, _) in batch]
        try:
            second = ([i for i, (_, owner) in batch for i in owner] if owners
                      else np.concatenate([x0 for _, (_, x0) in batch]))
            costs = evaluate(np.concatenate([K for _, (K, _) in batch]), second)
            parts = np.split(np.asarray(costs), np.cumsum(sizes)[:-1])
        except Exception as err:  # noqa: BLE001  (every run of the batch fails with it)
            parts = [err] * len(batch)
        with cond:
            for (i, _), part in zip(batch, parts, strict=True):
                answers[i] = part
            cond.notify_all()
    for t in threads:
        t.join()
    return out
