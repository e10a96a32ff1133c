import os
import signal

# headless: dm_control must not look for a display (it is only a reference in the tests)
os.environ.setdefault("MUJOCO_GL", "disable")

# a test run started in the background of a shell without job control inherits SIGINT
# ignored, and so would every subprocess; the Ctrl-C tests need Python's handler (after
# exec a subprocess gets the default disposition back, only "ignored" is inherited)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import numpy as np
import pytest

from hybridpg_mj.plants import make_plant


@pytest.fixture(scope="session")
def cartpole():
    return make_plant("cartpole")


@pytest.fixture(scope="session")
def analytic():
    return make_plant("cartpole-analytic")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
