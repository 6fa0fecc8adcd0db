"""A writer in a tight loop for the torn-read stress test (tests/daemon/test_shm.py), in its own process:
``python tests/helpers/shm_writer.py FD SIZE WIDTH PROTOCOL SECONDS``. Record k holds k in every field.

PROTOCOL "seqlock" writes through :class:`amsipd.runtime.shm.Slot`; "old" is the protocol of the
process worker before the seqlock (sequence -1 while writing, then the sequence number, with the
reader checking the first element of its own copy), kept here as the negative control.
"""

import sys
import time

import numpy as np

from amsipd.runtime import shm


def main() -> None:
    fd, size, width, protocol, seconds = (int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]),
                                          sys.argv[4], float(sys.argv[5]))
    region = shm.SharedRegion.attach(fd, size)
    t_end = time.monotonic() + seconds
    k = 0
    if protocol == "seqlock":
        slot = shm.Slots({"s": shm.record_dtype(("v", "f8", (width,)))}).slot(region, "s")
        rec = np.zeros(1, slot.dtype)
        while time.monotonic() < t_end:
            k += 1
            rec[0]["v"] = k
            slot.write(rec)
    else:
        res = np.frombuffer(region.map, np.float64, count=1 + width)
        while time.monotonic() < t_end:
            k += 1
            res[0] = -1.0  # the old writer: "writing"
            res[1:] = k
            res[0] = k
    print(k)


if __name__ == "__main__":
    main()
