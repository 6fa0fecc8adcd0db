"""The python-can-remote hub of the simulated PA10 bus, run the way a bus runs: never waiting for
the controller's CPU. ``python -m drivers.pa10_can.hub --config DAEMON.yaml`` serves a virtual
CAN bus on the port of ``driver.config.bus.channel`` (a ``ws://127.0.0.1:PORT/`` of interface
``remote``), exactly as ``python -m can_remote --interface=virtual --channel=0 -H 127.0.0.1 -p
PORT`` does, with two differences:

- SCHED_FIFO ``--priority`` (default :data:`PRIORITY`, above the daemon's real-time threads:
  its control thread runs at ``realtime.sched_fifo_priority``, 50 in the shipped configs, and
  its inbox, frame and telemetry threads just below). A hub under the normal scheduler, or
  below the daemon, is taken off the CPU while the daemon's threads run and the load of other
  processes queues up: its frames then wait tens of ms on a machine whose CPUs are fine, and the
  driver rightly faults on 3 syncs the servo never answered (drivers/pa10_can/README.md,
  "Measured"). A real CAN bus never waits for anyone's CPU; this is the nearest a process gets.
- the GIL handed over within 0.1 ms (``sys.setswitchinterval``): the hub runs two threads per
  client and each frame wakes one per other client;
- ``--mlock``: its memory locked (mlockall). Off by default: 20 runs with the hub, the simulator
  and the daemon all locked ended early as often as without (drivers/pa10_can/README.md,
  "Measured").

Where SCHED_FIFO is not permitted it says so in one line and runs under the normal scheduler.
Exit 0 on SIGTERM/SIGINT; a bad config exits 2 with one line naming the key.
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import signal
import sys
import threading
import urllib.parse
from pathlib import Path

import yaml

MCL_CURRENT, MCL_FUTURE = 1, 2
PRIORITY = 59  # above the daemon's control thread (realtime.sched_fifo_priority, 50), below the servo (60)
SWITCH_INTERVAL_S = 1e-4


def port_of(config: Path) -> int:
    """The port of ``driver.config.bus.channel`` in a daemon YAML.
    Raises: ValueError naming the key and what is allowed."""
    cfg = yaml.safe_load(config.read_text())
    try:
        bus = cfg["driver"]["config"]["bus"]
    except (KeyError, TypeError):
        raise ValueError("driver.config.bus: missing (allowed: a mapping with interface: remote "
                         "and channel: ws://127.0.0.1:PORT/)") from None
    url = urllib.parse.urlparse(str(bus.get("channel", "")))
    if bus.get("interface") != "remote" or url.scheme != "ws" or url.port is None:
        raise ValueError(f"driver.config.bus: {bus!r} is not a hub's bus (allowed: interface: "
                         "remote, channel: ws://127.0.0.1:PORT/)")
    return url.port


def set_fifo(priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for this process (threads started later inherit it); what went
    wrong where not permitted, else None (0: the normal scheduler, nothing to do)."""
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return None
    except OSError as e:
        return f"SCHED_FIFO {priority} not permitted ({e}): normal scheduler"


def lock_memory() -> str | None:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page of this process is paged out and faulted back
    from the disk later, which stops a thread whatever its priority; what went wrong where not
    permitted, else None."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return None
    return f"mlockall not permitted ({os.strerror(ctypes.get_errno())}): memory stays pageable"


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m drivers.pa10_can.hub",
                                 description=__doc__.splitlines()[0])
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--config", type=Path, help="the daemon YAML: the port of driver.config.bus.channel")
    where.add_argument("--port", type=int, help="the TCP port to serve on")
    ap.add_argument("--host", default="127.0.0.1", help="the address to listen on (default 127.0.0.1)")
    ap.add_argument("--priority", type=int, default=PRIORITY, metavar="N",
                    help=f"SCHED_FIFO priority N (default {PRIORITY}; 0: the normal scheduler)")
    ap.add_argument("--mlock", action="store_true",
                    help="lock the process's memory (mlockall; default: pageable)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        port = args.port if args.port is not None else port_of(args.config)
    except (OSError, ValueError, yaml.YAMLError) as e:
        print(f"pa10 can hub: {args.config}: {e}", file=sys.stderr)
        return 2
    from can_remote.server import RemoteServer

    logging.basicConfig(format="%(asctime)s %(levelname)s %(name)s: %(message)s", level=logging.INFO)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    problems = [x for x in (set_fifo(args.priority), lock_memory() if args.mlock else None) if x]
    server = RemoteServer(args.host, port, interface="virtual", channel="0")
    done = threading.Event()

    def stop(*_):
        if not done.is_set():
            done.set()
            threading.Thread(target=server.shutdown, daemon=True).start()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, stop)
    fifo = args.priority > 0 and not any(x.startswith("SCHED_FIFO") for x in problems)
    locked = args.mlock and not any(x.startswith("mlockall") for x in problems)
    print(f"pa10 can hub: a virtual CAN bus on ws://{args.host}:{port}/"
          + (f", SCHED_FIFO {args.priority}" if fifo else ", normal scheduler")
          + (", memory locked" if locked else ""), file=sys.stderr, flush=True)
    for x in problems:
        print(f"pa10 can hub: {x}", file=sys.stderr, flush=True)
    try:
        server.serve_forever(poll_interval=0.1)
    finally:
        server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
