import os

# headless: dm_control must not look for a display (it is only a reference in the tests)
os.environ.setdefault("MUJOCO_GL", "disable")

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
