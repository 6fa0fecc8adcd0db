"""The shared-memory seqlock slot: layout, round trip, and a torn-read stress test against a
writer in a tight loop in another process (every record read must be internally consistent)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from amsipd.runtime import shm
from helpers import ROOT

pytestmark = pytest.mark.integration  # the torn-read stress runs a writer process

WIDTH = 64  # float64 fields per record: a copy long enough for a write to land inside it
READS = 100_000


def test_layout_is_written_once_and_records_round_trip():
    dt = shm.record_dtype(("seq", "i8"), ("q", "f8", (7,)), ("flag", "u1"))
    assert dt.itemsize % 8 == 0
    slots = shm.Slots({"a": dt, "b": shm.record_dtype(("x", "f8"))})
    assert slots.offsets == {"a": 0, "b": shm.SEQ_BYTES + dt.itemsize}
    region = shm.SharedRegion(slots.size)
    try:
        a, b = slots.slot(region, "a"), slots.slot(region, "b")
        assert a.read() is None and a.count == 0  # nothing written yet
        rec = np.zeros(1, dt)
        rec[0]["seq"], rec[0]["q"], rec[0]["flag"] = 5, np.arange(7.0), 1
        a.write(rec)
        got = a.read()
        assert got["seq"] == 5 and list(got["q"]) == list(range(7)) and got["flag"] == 1
        assert a.count == 1 and b.read() is None  # slots do not overlap
        a.seq[0] += 1  # a writer that stopped half way: the reader gives up, never waits
        t0 = time.perf_counter()
        assert a.read() is None
        assert time.perf_counter() - t0 < 0.1
    finally:
        region.close()


def _stress(protocol: str, reads: int = READS) -> tuple[int, int, int]:
    """(reads, torn reads, records the writer wrote) with a writer process in a tight loop."""
    dt = shm.record_dtype(("v", "f8", (WIDTH,)))
    slots = shm.Slots({"s": dt})
    region = shm.SharedRegion(slots.size)
    writer = subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "helpers" / "shm_writer.py"), str(region.fd), str(region.size),
         str(WIDTH), protocol, "30"], pass_fds=(region.fd,), stdout=subprocess.PIPE, text=True,
        env=dict(os.environ, PYTHONPATH=str(ROOT)))
    torn = done = 0
    try:
        if protocol == "seqlock":
            slot = slots.slot(region, "s")
            out = np.zeros(1, dt)
            while slot.count < 10:  # the writer has started
                time.sleep(0.01)
            while done < reads:
                r = slot.read(out)
                if r is None:
                    continue
                done += 1
                v = r["v"]
                torn += int(v.min() != v.max())
        else:  # the old reader: compare the sequence seen first with the copy's first element
            res = np.frombuffer(region.map, np.float64, count=1 + WIDTH)
            while res[0] < 10:
                time.sleep(0.01)
            last = 0.0
            while done < reads:
                seq = res[0]
                if seq <= 0 or seq == last:
                    continue
                vals = res.copy()
                if vals[0] != seq:
                    continue
                last = seq
                done += 1
                torn += int(vals[1:].min() != vals[1:].max())
    finally:
        writer.kill()
        out_text = writer.communicate()[0]
        region.close()
    return done, torn, int(out_text or 0)


def test_no_torn_read_in_100000_against_a_writer_in_a_tight_loop():
    reads, torn, _ = _stress("seqlock")
    assert reads == READS
    assert torn == 0, f"{torn} of {reads} reads were torn"


@pytest.mark.slow
def test_the_old_slot_tears_under_the_same_stress():
    """The negative control (``pytest -m slow``): the process worker's slot before the seqlock
    accepts half-old, half-new records under the same writer, so the stress test can fail."""
    reads, torn, _ = _stress("old", READS)
    assert torn > 0, f"no torn read in {reads}: the stress test would not see the old bug"
