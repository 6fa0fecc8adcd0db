import numpy as np
import pytest

from amsipd.core.world import load_world

# a test that takes one of these fixtures runs the CAN rig (tests/helpers/can_rig.py)
CAN_RIG = {"rig_factory", "bus", "fault_bus", "module_hub"}


def pytest_collection_modifyitems(config, items):
    """``integration``: a test that runs the daemon, a CAN rig or the unit sandbox (marked by
    hand, or here for the CAN rig's fixtures); ``make test-fast`` leaves them out. Under
    ``pytest -n 2 --dist loadgroup`` (``make test``) the integration tests run one after another
    on one worker (their timing, /dev/shm and the daemon's CPU are not shared with another
    integration test) while the other worker takes the unit-level tests and the integration
    tests marked ``alongside`` (they share none of those: the offline simulator's)."""
    for item in items:
        if CAN_RIG & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)
        if item.get_closest_marker("integration") and not item.get_closest_marker("alongside"):
            item.add_marker(pytest.mark.xdist_group("integration"))


@pytest.fixture(scope="session")
def planar():
    return load_world("paper-planar4")


@pytest.fixture(scope="session")
def pa10():
    return load_world("paper-pa10")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
