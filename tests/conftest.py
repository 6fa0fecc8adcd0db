import numpy as np
import pytest

from amsipd.core.world import load_world

# a test that takes one of these fixtures runs the CAN rig (tests/helpers/can_rig.py)
CAN_RIG = {"rig_factory", "bus", "fault_bus", "module_hub"}


def pytest_collection_modifyitems(config, items):
    """``integration``: a test that runs the daemon, a CAN rig or the unit sandbox (marked by
    hand, or here for the CAN rig's fixtures); ``make test-fast`` leaves them out."""
    for item in items:
        if CAN_RIG & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)


@pytest.fixture(scope="session")
def planar():
    return load_world("paper-planar4")


@pytest.fixture(scope="session")
def pa10():
    return load_world("paper-pa10")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
