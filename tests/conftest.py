import numpy as np
import pytest

from amsipd.core.world import load_world

# a test that takes one of these fixtures runs the CAN rig (tests/helpers/can_rig.py)
CAN_RIG = {"rig_factory", "bus", "fault_bus", "module_hub"}
# modules whose first tests compile kernels that no warm-up of the Makefile's does (the task
# kinds' rows, the pose outputs): on one worker, so that the two do not compile the same kernels
# at the same time (twice the CPU; on a cold cache each took minutes of a loaded machine) into
# one numba cache (two processes writing one kernel's index)
COMPILING = {"tests/core/test_task.py", "tests/core/test_pose_outputs.py"}


def pytest_collection_modifyitems(config, items):
    """``integration``: a test that runs the daemon, a CAN rig or the unit sandbox (marked by
    hand, or here for the CAN rig's fixtures); ``make test-fast`` leaves them out. Under
    ``pytest -n 2 --dist loadgroup`` (``make test``) the integration tests run one after another
    on one worker (their timing and the daemon's CPU are not shared with another integration
    test) while the other worker takes the unit-level tests, the integration tests marked
    ``alongside`` (no real-time loop: a configuration refused, no daemon, the offline simulator)
    and, one after another, those marked ``untimed`` (a daemon checked by outcomes, not by
    cycle-level timing: exit codes, lines, files, counts with wide margins). A daemon's start
    takes a few CPU-seconds (imports and numba's cache in each of its processes), its run then
    about a fifth of a core (the GA is one generation a frame) wherever its optimizer runs. A
    test whose outcome a starved CPU can change (a rate or an overrun checked; every thread at
    normal priority under the default supervisors, as the kernel-signature probe) stays timed."""
    for item in items:
        if CAN_RIG & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.integration)
        if item.get_closest_marker("integration") and not item.get_closest_marker("alongside"):
            group = "untimed" if item.get_closest_marker("untimed") else "integration"
            item.add_marker(pytest.mark.xdist_group(group))
        elif item.nodeid.split("::")[0] in COMPILING:
            item.add_marker(pytest.mark.xdist_group("task-kernels"))


@pytest.fixture(scope="session")
def planar():
    return load_world("paper-planar4")


@pytest.fixture(scope="session")
def pa10():
    return load_world("paper-pa10")


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)
