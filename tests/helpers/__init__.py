"""What the tests share (``import helpers...``: pyproject's pytest ``pythonpath`` puts tests/ and
bench/ on the path, so no test edits sys.path): the repository's paths, free ports and waiting,
the daemon runners with the notify socket and the command-log readers (:mod:`helpers.daemon`),
the CAN rig (:mod:`helpers.can_rig`), the camera scenes (:mod:`helpers.perception_scene`), and
the scripts tests run as processes (shm_writer.py, seccomp_exec.py). What the benches share with
the tests (process trees, /dev/shm, the CAN hub and the rogue node) is in bench/faultlib.py and
bench/canlib.py, importable from both."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "planar4_sim.yaml"  # the shipped simulation most tests run
