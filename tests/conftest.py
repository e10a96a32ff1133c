import os
import signal

# headless: dm_control must not look for a display (it is only a reference in the tests)
os.environ.setdefault("MUJOCO_GL", "disable")

# a test run started in the background of a shell without job control inherits SIGINT
# ignored, and so would every subprocess; the Ctrl-C tests need Python's handler (after
# exec a subprocess gets the default disposition back, only "ignored" is inherited)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# with pytest-xdist, worker gwN runs on core N (mod the cores): the rollout engine uses the
# cores it may run on, so two workers do not oversubscribe a 2-core machine
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if _worker.startswith("gw") and hasattr(os, "sched_setaffinity"):
    _cores = sorted(os.sched_getaffinity(0))
    if len(_cores) > 1:
        os.sched_setaffinity(0, {_cores[int(_worker[2:]) % len(_cores)]})

# the reference optima K* kept between runs: in a directory of this test session only (shared
# by the xdist workers and the subprocesses they start), never in the user's cache
if "HYBRIDPG_CACHE_DIR" not in os.environ:
    import tempfile

    _run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
    os.environ["HYBRIDPG_CACHE_DIR"] = os.path.join(tempfile.gettempdir(),
                                                    f"hybridpg-test-cache-{_run}")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from hybridpg_mj.plants import make_plant  # noqa: E402


def buildable(card: str) -> bool:
    """Whether task card ``card`` builds here (an extra such as dm_control may be absent)."""
    from hybridpg_mj.plants import TASKS

    try:
        TASKS[card].build()
    except Exception:
        return False
    return True


@pytest.fixture(scope="session")
def cartpole():
    return make_plant("cartpole")


@pytest.fixture(scope="session")
def analytic():
    return make_plant("cartpole-analytic")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _kept_optima():
    """K* kept in this session's cache for experiments run directly (``run_pendulum``...),
    as the command line keeps it in the user's: computed once per model, task and verdict
    (a run from the cache gives the same bytes, tests/files/test_cache.py)."""
    from hybridpg_mj.jobs.memo import optimum_memo

    with optimum_memo():
        yield
