"""The viewer process's loop in a thread of the test (the daemon's viewing child without the
daemon): start it on an MCAP file, send it frames, stop it and read back what it sent."""

from __future__ import annotations

import pickle
import socket
import threading
import time

import numpy as np


def viewer(tmp_path):
    """The viewer process's loop (:func:`amsipd.viz.viewer_process.serve`) in a thread, its
    MCAP file in tmp_path; returns (parent socket, thread, settings)."""
    from amsipd.core.world import load_world
    from amsipd.viz.scene import viz_scene
    from amsipd.viz.viewer_process import serve

    world = load_world("paper-planar4")
    parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    t = threading.Thread(target=serve, args=(child,), daemon=True)
    t.start()
    settings = {"scene": "paper-planar4", "joint_names": [f"joint_{k + 1}" for k in range(4)],
                "viz": viz_scene(world.scene), "listen": None,
                "mcap_path": str(tmp_path / "run.mcap"), "compression": "lz4", "name": "test",
                "backlog": 8}
    parent.settimeout(60)
    parent.send(pickle.dumps(("start", settings)))
    assert pickle.loads(parent.recv(1 << 16))[0] == "ready"
    return parent, child, t


def frame_message(k: int) -> bytes:
    q = np.array([1.27, -2.27, 1.24, 2.60]) + 1e-3 * k
    arrays = {"q": q, "qdot": np.zeros(4), "command": np.zeros(4), "t": 0.03 * k, "q_target": q}
    payloads = {"state": {"t": 0.03 * k, "q": q.tolist(), "pad": "x" * 2000}}
    return pickle.dumps(("frame", arrays, payloads, time.time_ns()))


def stop_viewer(parent, child, t) -> list:
    """Stop it; every message it sent, up to its stats."""
    parent.send(pickle.dumps(("stop",)))
    got = []
    while True:
        msg = pickle.loads(parent.recv(64 << 20))
        got.append(msg)
        if msg[0] == "stats":
            break
    t.join(10)
    parent.close()
    child.close()
    return got
