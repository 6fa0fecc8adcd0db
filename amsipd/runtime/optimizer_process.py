"""Entry of the optimizer's child process: ``python -m amsipd.runtime.optimizer_process``
(started by :class:`amsipd.runtime.worker.ProcessWorker`, never by hand)."""

import sys

from .child import leave
from .worker import child_main

if __name__ == "__main__":
    leave(child_main(sys.argv[1:]))
