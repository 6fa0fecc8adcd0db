"""``amsipd-zenoh-router``: a Zenoh router on one loopback endpoint, standing in for rmw_zenohd
(``ros2 run rmw_zenoh_cpp rmw_zenohd``) where no ROS 2 is installed. It is configured as
rmw_zenohd's DEFAULT_RMW_ZENOH_ROUTER_CONFIG.json5 is (router mode, gossip on so that peers
learn of each other, peers brokered when they are not connected to each other), except that it
listens on the given loopback endpoint only and has multicast scouting off.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from .link import DEFAULT_ROUTER, LOOPBACK_FORMS, router_problem, zenoh_config

DRAIN_S = 0.5


def router_config(listen: str):
    """The router's :class:`zenoh.Config` (``listen`` checked by the caller)."""
    conf = zenoh_config("router", listen=[listen], connect=[], gossip=True)
    conf.insert_json5("scouting/gossip/multihop", "false")
    conf.insert_json5("routing/router/peers_failover_brokering", "true")
    return conf


def main(argv: list[str] | None = None) -> int:
    """Run until SIGTERM/SIGINT, then ``--drain-s`` more (exit 0); a bad endpoint exits 2, one
    that cannot open 3."""
    ap = argparse.ArgumentParser(prog="amsipd-zenoh-router", description=__doc__.splitlines()[0])
    ap.add_argument("--listen", default=DEFAULT_ROUTER,
                    help=f"the endpoint to listen on ({LOOPBACK_FORMS}; default {DEFAULT_ROUTER})")
    ap.add_argument("--drain-s", type=float, default=DRAIN_S, metavar="S",
                    help="after SIGTERM, go on routing for S s before closing (default "
                         f"{DRAIN_S:g}): the last zeros of a daemon stopped by the same signal "
                         "(a process group, a shutdown) still reach the robot")
    args = ap.parse_args(argv)
    why = router_problem(args.listen)
    if why is not None:
        print(f"amsipd-zenoh-router: --listen: {why} (allowed: {LOOPBACK_FORMS})", file=sys.stderr)
        return 2
    done = threading.Event()
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: done.set())
    import zenoh

    try:
        session = zenoh.open(router_config(args.listen))
    except Exception as e:  # noqa: BLE001 - one line, no traceback
        print(f"amsipd-zenoh-router: cannot listen on {args.listen}: {e}", file=sys.stderr)
        return 3
    print(f"amsipd-zenoh-router: listening on {args.listen} (zid {session.zid()})",
          file=sys.stderr, flush=True)
    while not done.wait(0.2):
        pass
    time.sleep(max(0.0, args.drain_s))
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
