import numpy as np
import pytest

from amsipd.core.world import load_world


@pytest.fixture(scope="session")
def planar():
    return load_world("paper-planar4")


@pytest.fixture(scope="session")
def pa10():
    return load_world("paper-pa10")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
