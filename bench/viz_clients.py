"""The viewers of bench/bench_viz_daemon.py, in a process of their own (as real viewers are): a
Foxglove client over the SDK's WebSocket protocol (subprotocol ``foxglove.sdk.v1``) that
subscribes to every channel and reads, and one Zenoh session (multicast scouting off, an
explicit loopback endpoint) subscribed to the daemon's telemetry and its ROS 2 topics.

    python bench/viz_clients.py --ws PORT --zenoh PORT --domain D --seconds S

Prints one JSON object: messages per channel (Foxglove) and samples per key (Zenoh).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from amsipd.schema.network import session_config  # noqa: E402


def foxglove_reader(port: int, seconds: float, out: dict) -> None:
    from websockets.sync.client import connect

    end = time.monotonic() + seconds
    ws = None
    while ws is None and time.monotonic() < end:
        try:
            ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"],
                         open_timeout=2, max_size=None)
        except OSError:
            time.sleep(0.2)
    if ws is None:
        out["error"] = "no Foxglove server"
        return
    chans, topic_of, counts = {}, {}, collections.Counter()
    with ws:
        while (left := end - time.monotonic()) > 0:
            try:
                m = ws.recv(timeout=left)
            except TimeoutError:
                break
            except Exception as e:
                out["error"] = str(e)
                break
            if isinstance(m, str):
                msg = json.loads(m)
                if msg.get("op") == "advertise":
                    new = [c for c in msg["channels"] if c["id"] not in chans]
                    subs = []
                    for c in new:
                        chans[c["id"]] = c["topic"]
                        sid = len(topic_of) + 1
                        topic_of[sid] = c["topic"]
                        subs.append({"id": sid, "channelId": c["id"]})
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif m[0] == 0x01:
                counts[topic_of.get(int.from_bytes(m[1:5], "little"), "?")] += 1
    out["foxglove"] = dict(counts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ws", type=int, required=True)
    ap.add_argument("--zenoh", type=int, required=True)
    ap.add_argument("--domain", type=int, default=0)
    ap.add_argument("--seconds", type=float, required=True)
    args = ap.parse_args()
    import zenoh

    out: dict = {}
    counts = collections.Counter()
    lock = threading.Lock()

    def on_sample(s):
        k = str(s.key_expr)
        with lock:
            counts[k.split("/RIHS01_")[0] if "RIHS01_" in k else k] += 1

    session = zenoh.open(session_config("peer", [], [f"tcp/127.0.0.1:{args.zenoh}"]))
    subs = [session.declare_subscriber("amsip/**", on_sample),
            session.declare_subscriber(f"{args.domain}/amsip/**", on_sample)]
    t = threading.Thread(target=foxglove_reader, args=(args.ws, args.seconds, out), daemon=True)
    t.start()
    t.join(args.seconds + 5)
    for s in subs:
        s.undeclare()
    session.close()
    with lock:
        out["zenoh"] = dict(counts)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
