"""Entry of the optimizer's child process: ``python -m amsipd.runtime.optimizer_process``
(started by :class:`amsipd.runtime.worker.ProcessWorker`, never by hand)."""

import logging
import os
import sys

from .worker import child_main

if __name__ == "__main__":
    code = child_main(sys.argv[1:])
    # leave without the interpreter's finalization: tearing numba, llvmlite and scipy down took
    # longer than the daemon's 0.5 s on a loaded machine, which then killed a child that was
    # leaving by itself (the "did not leave ... killing it" warning at the end of a clean run)
    logging.shutdown()
    sys.stderr.flush()
    os._exit(code)
