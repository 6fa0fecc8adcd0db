"""An rmw_zenoh participant the project did not write (zenoh-ros2-sdk), in a process of its own
(the SDK keeps one session per process): a peer with rmw_zenoh's session defaults (the SDK's
copy of DEFAULT_RMW_ZENOH_SESSION_CONFIG.json5: gossip on, multicast off), connected to the
router at ``--router-port``; only its listen endpoint is set, to an explicit loopback port
(the default would be tcp/localhost:0). Message definitions come from the ROS interface wheels
(``<venv>/share/<package>/msg``), nothing from the network.

It lists the topics with their types (``ros2 topic list -t``), subscribes to ``--topic``
``NAME=TYPE`` for ``--seconds`` and prints one JSON line: the topics, and per subscribed topic
the samples, their count per second, their rate (from the median interval) and the last one's
fields.

    python tests/ros2_driver/participant.py --router-port P --listen-port L --domain 0 \
        --topic /joint_states=sensor_msgs/msg/JointState --seconds 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def _plain(msg) -> dict:
    out = {}
    for k in ("name", "position", "velocity", "data"):
        if hasattr(msg, k):
            v = getattr(msg, k)
            out[k] = [str(x) for x in v] if k == "name" else [float(x) for x in v]
    if hasattr(msg, "pose"):
        p = msg.pose.position
        out["position_xyz"] = [p.x, p.y, p.z]
    if hasattr(msg, "header"):
        out["frame_id"] = msg.header.frame_id
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--router-port", type=int, required=True)
    ap.add_argument("--listen-port", type=int, required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--topic", action="append", default=[])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--wait-topics", type=float, default=10.0,
                    help="list the topics until every --topic is there, at most this long")
    args = ap.parse_args()
    os.environ["ZENOH_CONFIG_OVERRIDE"] = f'listen/endpoints=["tcp/127.0.0.1:{args.listen_port}"]'
    import zenoh_ros2_sdk as sdk

    sdk.get_registry(str(Path(sys.prefix) / "share"))  # the wheels' .msg files
    wanted = dict(t.split("=", 1) for t in args.topic)
    end = time.monotonic() + args.wait_topics
    while True:
        topics = dict(sdk.get_topic_names_and_types(domain_id=args.domain, router_ip="127.0.0.1",
                                                    router_port=args.router_port, timeout=0.5))
        if all(t in topics for t in wanted) or time.monotonic() > end:
            break
        time.sleep(0.2)
    got: dict[str, list] = {t: [] for t in wanted}
    subs = [sdk.ROS2Subscriber(topic=t, msg_type=ty, domain_id=args.domain, router_ip="127.0.0.1",
                               router_port=args.router_port,
                               callback=lambda m, t=t: got[t].append((time.monotonic(), m)))
            for t, ty in wanted.items()]
    time.sleep(args.seconds)
    for s in subs:
        s.close()
    report = {"topics": {k: sorted(v) for k, v in topics.items()}, "received": {}}
    for t, samples in got.items():
        times = sorted(x for x, _ in samples)
        gaps = sorted(b - a for a, b in zip(times, times[1:]))
        rate = 1.0 / gaps[len(gaps) // 2] if gaps and gaps[len(gaps) // 2] > 0 else 0.0
        report["received"][t] = {"n": len(samples), "per_s": len(samples) / args.seconds,
                                 "rate_hz": rate,  # from the median interval
                                 "last": _plain(samples[-1][1]) if samples else None}
    print(json.dumps(report), flush=True)
    sdk.ZenohSession.get_instance().session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
