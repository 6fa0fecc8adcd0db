"""Cost per frame of the viewing stages (p50, p99, max), each on its own, at the frame rate:

    python bench/bench_viz.py [--json] [--frames 660] [--rate 33] [--scene paper-planar4]

- ``arrays``: the frame's arrays from the models (frame origins of both arms, specified points,
  their band codes: :func:`amsipd.viz.scene.viz_frame`);
- ``scene_build``: the SceneUpdate and both JointStates as Foxglove messages;
- ``foxglove_log``: logging them and the four JSON payloads to a live server with one viewer
  connected, subscribed to every channel and reading (a thread of this process);
- ``mcap_log``: the same to an MCAP file (lz4 chunks) and no server;
- ``ros2_publish``: JointState + PoseStamped as CDR with the rmw_zenoh attachment, put on a Zenoh
  session that a second session (a subscriber) is connected to on the loopback.

Frames are paced at ``--rate`` so that the server's and the viewer's threads run as they would
next to the daemon; every 33rd frame re-sends the object and the path (the static entities).
All network traffic stays on 127.0.0.1.
"""

from __future__ import annotations

import argparse
import json
import platform
import socket
import threading
import time

import numpy as np
import reportlib

from amsipd.core.world import load_world
from amsipd.ros2.publisher import Ros2Publisher
from amsipd.viz.foxglove_view import FoxgloveView
from amsipd.viz.scene import viz_frame, viz_scene
from amsipd.schema.network import session_config

STAGES = ("arrays", "scene_build", "foxglove_log", "mcap_log", "ros2_publish")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def payloads(k: int, q) -> dict:
    t = k / 33.0
    return {"index": {"t": t, "actual": {"E": 4.0, "U": -1.0, "S": 3.0},
                      "imaginary": {"E": 5.0, "U": 0.0, "S": 5.0}},
            "optimizer": {"t": t, "generation": k, "best": 5.0, "mean": 4.0,
                          "q_target": list(q), "eval_time_s": 0.004},
            "timing": {"t": t, "period_s": 1 / 33, "lateness_s": 1e-5, "lateness_p99_s": 3e-4,
                       "lateness_max_s": 1e-3, "overruns": 0,
                       "stage_s": {"frame_work": 0.002, "optimizer": 0.004,
                                   "control_work_p99": 4e-4},
                       "control": {"cycles": 10, "overruns": 0, "lateness_p99_s": 2e-4},
                       "frame": {"cycles": k, "overruns": 0}},
            "status": {"t": t, "lifecycle": "active", "faults": [], "message": "running"}}


class Viewer(threading.Thread):
    """A Foxglove client that subscribes to every channel and reads until stopped."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        from websockets.sync.client import connect

        self._conn = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"])
        self.ws = self._conn.__enter__()
        self.received = 0
        self.stop = threading.Event()

    def run(self) -> None:
        subscribed, sub_id = set(), 0
        while not self.stop.is_set():
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            if isinstance(m, str):
                msg = json.loads(m)
                if msg.get("op") == "advertise":
                    subs = []
                    for c in msg["channels"]:
                        if c["id"] not in subscribed:
                            sub_id += 1
                            subscribed.add(c["id"])
                            subs.append({"id": sub_id, "channelId": c["id"]})
                    self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            else:
                self.received += 1

    def close(self) -> None:
        self.stop.set()
        self.join(timeout=2)
        self._conn.__exit__(None, None, None)


def stats(samples_s: list[float]) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "n": int(a.size)}


def bench(scene_name: str, frames: int, rate_hz: float, tmp_mcap: str) -> dict:
    import zenoh

    w = load_world(scene_name)
    arm, scene = w.arm, w.scene
    names = [f"joint_{k + 1}" for k in range(arm.n)]
    rng = np.random.default_rng(1)
    q0 = arm.random_q(rng, 1)[0]
    live = FoxgloveView(names, viz_scene(scene), listen="127.0.0.1:0")
    rec = FoxgloveView(names, viz_scene(scene), listen=None, mcap_path=tmp_mcap,
                       allow_overwrite=True)
    viewer = Viewer(live.port)
    viewer.start()
    ep = f"tcp/127.0.0.1:{free_port()}"
    pub_s = zenoh.open(session_config("peer", [ep], []))
    sub_s = zenoh.open(session_config("peer", [], [ep]))
    got = [0]
    sub = sub_s.declare_subscriber("0/amsip/**", lambda s: got.__setitem__(0, got[0] + 1))
    ros = Ros2Publisher(pub_s, scene_name, names)
    time.sleep(0.5)  # the viewer subscribes, the Zenoh sessions connect
    t_ = {s: [] for s in STAGES}
    period = 1.0 / rate_hz
    next_t = time.perf_counter()
    try:
        for k in range(frames):
            q = q0 + 0.01 * np.sin(0.1 * k + np.arange(arm.n))
            t0 = time.perf_counter()
            f = viz_frame(arm, scene, q, q * 0.1, q * 0.2, k / rate_hz, q_target=q + 0.05)
            t1 = time.perf_counter()
            p = payloads(k, q)
            live.log_frame(f, p)
            t2 = time.perf_counter()
            rec.log_frame(f, p)
            t3 = time.perf_counter()
            ros.publish(q, q * 0.1, f.actual_frames_m[-1])
            t4 = time.perf_counter()
            if k >= 10:  # warm-up
                t_["arrays"].append(t1 - t0)
                t_["scene_build"].append(live.counters.stage_s["build"])
                t_["foxglove_log"].append(live.counters.stage_s["live"])
                t_["mcap_log"].append(rec.counters.stage_s["mcap"])
                t_["ros2_publish"].append(t4 - t3)
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        time.sleep(0.5)
    finally:
        viewer.close()
        live.close()
        rec.close()
        ros.close()
        sub.undeclare()
        pub_s.close()
        sub_s.close()
    errors = live.counters.errors + rec.counters.errors + ros.errors
    out = {s: stats(v) for s, v in t_.items()}
    out["all_ms_p50_sum"] = sum(out[s]["p50_ms"] for s in STAGES)
    out["viewer_messages"] = viewer.received
    out["ros2_samples_received"] = got[0]
    out["errors"] = errors
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON report")
    ap.add_argument("--frames", type=int, default=660, help="frames per scene (20 s at 33 Hz)")
    ap.add_argument("--rate", type=float, default=33.0, help="frame rate (Hz)")
    ap.add_argument("--scene", action="append", help="scene(s); default both paper scenes")
    ap.add_argument("--mcap", default="/tmp/amsipd_bench_viz.mcap", help="scratch MCAP file")
    reportlib.add_argument(ap)
    a = ap.parse_args()
    run = reportlib.start()
    scenes = a.scene or ["paper-planar4", "paper-pa10"]
    report = {"python": platform.python_version(), "frames": a.frames, "rate_hz": a.rate,
              "scenes": {s: bench(s, a.frames, a.rate, a.mcap) for s in scenes}}
    if not a.json:
        print(f"{'scene':14} {'stage':14} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for s, r in report["scenes"].items():
            for st in STAGES:
                x = r[st]
                print(f"{s:14} {st:14} {x['p50_ms']:8.3f} {x['p99_ms']:8.3f} {x['max_ms']:8.3f}")
            print(f"{s:14} viewer got {r['viewer_messages']} messages, ROS 2 subscriber "
                  f"{r['ros2_samples_received']} samples, {r['errors']} errors")
        print()
    report = run.finish(report)
    reportlib.write(report, a.report)
    print(reportlib.dumps(report))


if __name__ == "__main__":
    main()
