"""Issue 12's acceptance against a running daemon (``amsipd run`` in a subprocess, the shipped
simulation config with Foxglove, ROS 2 and the run's MCAP turned on, on free loopback ports):

- a client speaking the SDK's WebSocket protocol (subprotocol ``foxglove.sdk.v1``, the
  ``websockets`` package) gets the advertised channels, subscribes to all and gets the 3D scene
  and the joint states at 33 +- 2 Hz for 10 s;
- ``amsipd record`` for 10 s to MCAP and JSONL at once: every channel with its count and schema,
  and ``amsipd plot`` of the MCAP draws the same data as of the JSONL;
- ROS 2: a second Zenoh session sees the liveliness tokens and every sample with its attachment;
- ``amsipd run --out DIR`` leaves ``DIR/run.mcap``.

Every Zenoh session: multicast scouting off, explicit tcp/127.0.0.1 endpoints. No ROS 2 host was
available: nothing here runs ``ros2 topic echo``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.integration  # every test here runs the daemon or its unit

pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")
sync_client = pytest.importorskip("websockets.sync.client", reason="websockets (extra viz)")
mcap_reader = pytest.importorskip("mcap.reader", reason="mcap (extra viz) not installed")

import ros2_zenoh as R  # noqa: E402
from amsipd.ros2 import topics  # noqa: E402
from amsipd.schema import viz as V  # noqa: E402
from amsipd.schema.network import session_config  # noqa: E402
from helpers import ROOT
from helpers.net import free_port, wait_for

CONFIG = ROOT / "config" / "planar4_sim.yaml"
SUBPROTOCOL = "foxglove.sdk.v1"
RATE_HZ, TOL_HZ, WINDOW_S = 33.0, 2.0, 5.0  # 33 +- 2 Hz over 5 s: 155-175 samples
MCAP_TOPICS = {V.SCENE: "foxglove.SceneUpdate", V.JOINT_STATES: "foxglove.JointStates",
               V.JOINT_COMMAND: "foxglove.JointStates", V.STATE: "amsipd.state",
               V.INDEX: "amsipd.index", V.OPTIMIZER: "amsipd.optimizer",
               V.TIMING: "amsipd.timing", V.STATUS: "amsipd.status", V.JOB: "amsipd.job"}


def protobuf_class(name: str, fds_bytes: bytes):
    """A message class from an MCAP protobuf schema (a FileDescriptorSet), by Google's runtime."""
    pytest.importorskip("google.protobuf", reason="protobuf not installed")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(fds_bytes).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


class Daemon:
    def __init__(self, out: Path):
        self.zenoh_port, self.ws_port, self.out = free_port(), free_port(), out
        self.domain = 5
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.pop("NOTIFY_SOCKET", None)
        cmd = [sys.executable, "-m", "amsipd.cli", "run", "--config", str(CONFIG),
               "--set", f"telemetry.listen=[tcp/127.0.0.1:{self.zenoh_port}]",
               "--set", "telemetry.foxglove.enabled=true",
               "--set", f"telemetry.foxglove.listen=127.0.0.1:{self.ws_port}",
               "--set", "telemetry.ros2.enabled=true",
               "--set", f"telemetry.ros2.domain_id={self.domain}",
               "--set", "telemetry.ros2.router=null",  # no rmw_zenohd here: the test connects
               "--set", "realtime.sched_fifo_priority=0",
               "--duration", "120", "--out", str(out)]
        self.log = open(out.parent / "daemon.log", "w+")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     text=True, cwd=ROOT)

    def text(self) -> str:
        self.log.flush()
        return (self.out.parent / "daemon.log").read_text()

    def ready(self) -> bool:
        return "ready:" in self.text() or self.proc.poll() is not None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(5)
        finally:
            self.log.close()


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("viewing") / "run")
    try:
        assert wait_for(d.ready, 180), d.text()[-3000:]
        assert d.proc.poll() is None, d.text()[-3000:]
        d.t_ready = time.monotonic()  # about READY: the module's tests keep it up some 15 s
        yield d
    finally:
        d.stop()


def _channels(msgs: list[dict]) -> dict[str, dict]:
    return {c["topic"]: c for m in msgs if m.get("op") == "advertise" for c in m["channels"]}


def test_foxglove_client_gets_scene_and_joints_at_33_hz(daemon):
    with sync_client.connect(f"ws://127.0.0.1:{daemon.ws_port}", subprotocols=[SUBPROTOCOL],
                             open_timeout=10, max_size=None) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        msgs, end = [], time.monotonic() + 10
        while not set(_channels(msgs)) >= set(MCAP_TOPICS) | {V.LOG, V.IMAGE}:
            m = ws.recv(timeout=max(0.01, end - time.monotonic()))
            if isinstance(m, str):
                msgs.append(json.loads(m))
        chans = _channels(msgs)
        assert msgs[0]["op"] == "serverInfo"
        for topic, schema in MCAP_TOPICS.items():
            assert chans[topic]["schemaName"] == schema, topic
        topic_of = {i + 1: t for i, t in enumerate(sorted(chans))}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sid, "channelId": chans[t]["id"]} for sid, t in topic_of.items()]}))
        counts = {t: 0 for t in chans}
        # the first data message starts the window: the subscription is in effect by then
        first = None
        while first is None:
            m = ws.recv(timeout=5)
            if isinstance(m, bytes) and m[0] == 0x01:
                first = time.monotonic()
        end = first + WINDOW_S
        while (left := end - time.monotonic()) > 0:
            try:
                m = ws.recv(timeout=left)
            except TimeoutError:
                break
            if isinstance(m, bytes) and m[0] == 0x01:
                sid = int.from_bytes(m[1:5], "little")
                counts[topic_of[sid]] += 1
    lo, hi = (RATE_HZ - TOL_HZ) * WINDOW_S, (RATE_HZ + TOL_HZ) * WINDOW_S
    for topic in (V.SCENE, V.JOINT_STATES):
        assert lo <= counts[topic] <= hi, (topic, counts[topic] / WINDOW_S, counts)
    for topic in (V.JOINT_COMMAND, V.STATE, V.INDEX, V.TIMING, V.STATUS, V.OPTIMIZER):
        assert counts[topic] > 0.5 * lo, (topic, counts)


def test_a_recording_to_mcap_and_jsonl_plots_the_same(daemon, tmp_path):
    from amsipd.clients.plot import plot
    from amsipd.clients.record import record

    mcap, jsonl = tmp_path / "x.mcap", tmp_path / "x.jsonl"
    t0 = time.monotonic()
    n = record(connect=f"tcp/127.0.0.1:{daemon.zenoh_port}", robot="planar4-sim",
               out=[mcap, jsonl], duration_s=WINDOW_S)
    took_s = time.monotonic() - t0  # the window, and what came while record chose the daemon
    assert n > 0
    lines = [json.loads(line) for line in jsonl.read_text().splitlines()]
    per_topic: dict[str, int] = {}
    for rec in lines:
        topic = rec["key"].split("/", 2)[2]
        if not topic.startswith("alive/"):
            per_topic[topic] = per_topic.get(topic, 0) + 1
    with open(mcap, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(MCAP_TOPICS)
        counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in topics.items()}
        for topic, schema_name in MCAP_TOPICS.items():
            assert summary.schemas[topics[topic].schema_id].name == schema_name, topic
        assert {c.compression for c in summary.chunk_indexes} == {"lz4"}
    lo, hi = (RATE_HZ - TOL_HZ) * WINDOW_S, (RATE_HZ + TOL_HZ) * took_s
    for topic in (V.SCENE, V.JOINT_STATES, V.JOINT_COMMAND, V.STATE):
        # one frame per state sample, and every one of them
        assert counts[topic] == per_topic["state"], (topic, counts, per_topic)
        assert lo <= counts[topic] <= hi, (topic, counts)
    for topic in ("index", "optimizer", "timing", "status"):
        assert counts[f"/amsip/{topic}"] == per_topic[topic], (topic, counts, per_topic)
    a, b = {}, {}
    fa = plot(mcap, tmp_path / "from_mcap", series=a)
    fb = plot(jsonl, tmp_path / "from_jsonl", series=b)
    assert [p.name for p in fa] == [p.name for p in fb] == \
        ["fig_index.png", "fig_timing.png", "fig_state.png"]
    assert set(a) == set(b) and len(a) == 7  # 4 index, 2 timing, 1 state
    for k in a:
        assert len(a[k]) == len(b[k])
        for x, y in zip(a[k], b[k]):
            np.testing.assert_array_equal(x, y, err_msg=str(k))


def test_ros2_second_session_sees_tokens_and_every_sample(daemon):
    import zenoh
    from rosbags.typesys import Stores, get_typestore

    from ros2_zenoh import entity_gid

    typestore = get_typestore(Stores.ROS2_JAZZY)
    session = zenoh.open(session_config("peer", [], [f"tcp/127.0.0.1:{daemon.zenoh_port}"]))
    lock = threading.Lock()
    tokens: set[str] = set()
    samples: list[tuple[str, bytes, bytes | None]] = []

    def on_token(s):
        with lock:
            tokens.add(str(s.key_expr))

    def on_sample(s):
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            samples.append((str(s.key_expr), s.payload.to_bytes(), att))

    try:
        lsub = session.liveliness().declare_subscriber(f"@ros2_lv/{daemon.domain}/**", on_token,
                                                       history=True)
        dsub = session.declare_subscriber(f"{daemon.domain}/amsip/**", on_sample)
        assert wait_for(lambda: len(tokens) >= 5, 10), tokens
        node = [t for t in tokens if "/NN/" in t]
        pubs = [t for t in tokens if "/MP/" in t]
        # joint_states, hand_pose, job_state; the Path subscription
        assert len(node) == 1 and node[0].endswith("/%/%/amsipd") and len(pubs) == 3
        assert [t for t in tokens if "/MS/" in t and "%path/nav_msgs" in t]
        time.sleep(3.0)
        dsub.undeclare()
        lsub.undeclare()
        with lock:
            got = list(samples)
    finally:
        session.close()
    js_key = R.topic_keyexpr(daemon.domain, topics.joint_states_topic("planar4-sim"), R.JOINT_STATE)
    hp_key = R.topic_keyexpr(daemon.domain, topics.hand_pose_topic("planar4-sim"), R.POSE_STAMPED)
    gid_of = {js_key: entity_gid(next(t for t in pubs if "joint_states" in t)),
              hp_key: entity_gid(next(t for t in pubs if "hand_pose" in t))}
    q_at: dict[int, np.ndarray] = {}  # the joint states by stamp: the hand pose's has the same
    turned = 0
    for key, type_name in ((js_key, R.JOINT_STATE), (hp_key, R.POSE_STAMPED)):
        mine = [(p, a) for k, p, a in got if k == key]
        assert len(mine) >= 0.5 * 3.0 * RATE_HZ, (key, len(mine))
        seqs = []
        for payload, att in mine:
            assert att is not None, "rmw_zenoh subscribers drop samples without the attachment"
            seq, stamp_ns, gid = R.decode_attachment(att)
            assert gid == gid_of[key] and abs(stamp_ns - time.time_ns()) < 60e9
            seqs.append(seq)
            msg = typestore.deserialize_cdr(payload, type_name)
            if type_name == R.JOINT_STATE:
                assert len(msg.position) == 4 and len(msg.name) == 4
                q_at[stamp_ns] = np.asarray(msg.position)
            elif stamp_ns in q_at:  # the TCP's orientation: a planar hand turns about z by sum(q)
                o = msg.pose.orientation
                half = float(np.sum(q_at[stamp_ns])) / 2
                np.testing.assert_allclose([o.x, o.y, abs(o.z), abs(o.w)],
                                           [0, 0, abs(np.sin(half)), abs(np.cos(half))], atol=1e-9)
                turned += 1
        # every sample: consecutive sequence numbers, none lost
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), seqs[:10]
    assert turned >= 0.5 * 3.0 * RATE_HZ, turned


def test_run_out_leaves_run_mcap(daemon):
    """Last in the module: stops the daemon and reads what it left."""
    up_s = time.monotonic() - daemon.t_ready
    code = daemon.stop()
    assert code == 0, daemon.text()[-3000:]
    path = daemon.out / "run.mcap"
    with open(path, "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in topics.items()}
    assert set(MCAP_TOPICS) | {V.LOG} <= set(topics), sorted(topics)
    # the whole run at the frame rate (the module's tests were 20 s and are now about 15 s: the
    # count follows how long it ran, 10% given for the stop)
    assert up_s > 5 and counts[V.SCENE] >= 0.9 * up_s * RATE_HZ, (counts[V.SCENE], up_s)
    assert counts[V.LOG] >= 1  # the daemon's own log lines ("ready: ...")
    assert (daemon.out / "summary.json").is_file()


# --------------------------------------------------------------------------- in process
def in_process(tmp_path, *sets: str, duration_s: float = 3.0, config: Path = CONFIG):
    from amsipd.runtime.service import Service
    from amsipd.runtime.telemetry import NullTelemetry
    from amsipd.schema.daemon import load_daemon_config

    sets = ["optimizer.isolation=thread", "realtime.sched_fifo_priority=0", *sets]
    cfg = load_daemon_config(config, list(sets))
    return Service(cfg, config, list(sets), duration_s=duration_s, install_signals=False,
                   telemetry_factory=lambda c, e: NullTelemetry(),
                   mcap_path=str(tmp_path / "run.mcap"))


def test_a_stuck_viewer_loses_views_never_frames(tmp_path, monkeypatch):
    """The viewing stage stalls for 0.5 s per frame: the frame loop keeps its rate (no overrun),
    the views that came meanwhile are dropped, the arm runs to the end."""
    from amsipd.runtime.viewing import ViewingStage

    monkeypatch.setattr(ViewingStage, "step", lambda self, v: time.sleep(0.5))
    svc = in_process(tmp_path)
    assert svc.run() == 0
    frames = svc.frame_stats.summary()
    assert frames["overruns"] == 0 and frames["cycles"] >= 2.5 * RATE_HZ
    assert svc.viewing.dropped >= 0.8 * frames["cycles"] and svc.viewing.taken <= 10


def test_a_failing_viewer_never_raises_into_the_frame_loop(tmp_path, monkeypatch, caplog):
    """Every call of the viewing stage raises: the stage ends with an error line, the frame loop
    and the arm go on, the daemon exits 0."""
    from amsipd.runtime import viewing

    def boom(*a, **k):
        raise RuntimeError("broken viewer")

    monkeypatch.setattr(viewing, "hand", boom)  # warm-up and every ROS 2 publish
    monkeypatch.setattr(viewing.ViewingStage, "_send", boom)  # every frame to the viewer
    svc = in_process(tmp_path)
    assert svc.run() == 0
    assert svc.frames.error is None and svc.fault is None
    assert svc.viewing.error == "RuntimeError: broken viewer"
    assert "viewing stopped: RuntimeError: broken viewer" in caplog.text
    assert svc.frame_stats.summary()["overruns"] == 0


@pytest.mark.untimed  # the GA in this process; the MCAP's image and annotations, at least 10 images of some 49
def test_camera_image_with_the_surface_in_the_run_mcap(tmp_path):
    """With the camera pipeline (planar4_camera.yaml): the frame the camera thread grabbed as a
    JPEG (downscaled) with the extracted surface as image annotations, in the run's MCAP."""
    import cv2

    svc = in_process(tmp_path, "telemetry.foxglove.image_every_n_frames=2", duration_s=3.0,
                     config=ROOT / "config" / "planar4_camera.yaml")
    assert svc.run() == 0
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert summary.schemas[topics[V.IMAGE].schema_id].name == "foxglove.CompressedImage"
        assert summary.schemas[topics[V.IMAGE_SURFACE].schema_id].name == "foxglove.ImageAnnotations"
        n_img = summary.statistics.channel_message_counts[topics[V.IMAGE].id]
        assert n_img >= 10
        data = next(m.data for _, _, m in reader.iter_messages(topics=[V.IMAGE]))
        ann = next(m.data for _, _, m in reader.iter_messages(topics=[V.IMAGE_SURFACE]))
        schemas = {t: summary.schemas[topics[t].schema_id] for t in (V.IMAGE, V.IMAGE_SURFACE)}
    Image, Ann = (protobuf_class(schemas[t].name, schemas[t].data) for t in (V.IMAGE, V.IMAGE_SURFACE))
    img = Image.FromString(data)
    assert img.format == "jpeg"
    pixels = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert pixels.shape[1] == 320  # downscaled from 640
    lines = Ann.FromString(ann).points
    assert lines and all(len(pl.points) >= 2 for pl in lines)
    xy = np.array([[p.x, p.y] for pl in lines for p in pl.points])
    assert (xy >= -1).all() and (xy[:, 0] <= 321).all() and (xy[:, 1] <= pixels.shape[0] + 1).all()


@pytest.mark.alongside  # no daemon: the configuration loaded and refused
@pytest.mark.parametrize("sets, field, allowed", [
    (["telemetry.foxglove.listen=0.0.0.0:8765"], "telemetry.foxglove.listen", "127.0.0.1:PORT"),
    (["telemetry.foxglove.listen=192.168.1.2:8765"], "telemetry.foxglove.listen", "127.0.0.1:PORT"),
    (["telemetry.ros2.router=tcp/0.0.0.0:7447"], "telemetry.ros2.router", "tcp/127.0.0.1:PORT"),
    (["telemetry.ros2.enabled=true"], "telemetry.listen.0", "another port"),
    (["telemetry.ros2.enabled=true", "telemetry.enabled=false"], "telemetry.ros2.enabled",
     "telemetry.enabled = true"),
    (["telemetry.ros2.domain_id=300"], "telemetry.ros2.domain_id", "232"),
    (["telemetry.mcap.compression=zstd"], "telemetry.mcap.compression", "lz4"),
])
def test_bad_viewing_config_names_file_field_and_allowed(sets, field, allowed):
    from amsipd.errors import ConfigError
    from amsipd.schema.daemon import load_daemon_config

    with pytest.raises(ConfigError) as e:
        load_daemon_config(CONFIG, sets)
    (line,) = e.value.problems
    assert line.startswith(str(CONFIG)) and f": {field}: " in line and allowed in line, line


@pytest.mark.alongside  # no daemon: the shipped configurations loaded
def test_shipped_configs_keep_the_viewing_off():
    from amsipd.schema.daemon import load_daemon_config

    for name in ("planar4_sim", "planar4_camera", "planar4_obstacle", "pa10_sim"):
        t = load_daemon_config(ROOT / "config" / f"{name}.yaml", []).telemetry
        assert not (t.foxglove.enabled or t.ros2.enabled or t.mcap.path), name
        assert t.foxglove.listen == "127.0.0.1:8765"


def test_with_ros2_on_a_client_session_of_the_router_carries_the_topics():
    """telemetry.ros2.router: the ROS 2 stage opens a client session of rmw_zenohd there (here
    amsipd-zenoh-router's configuration on a free loopback port stands in for it), which holds the
    node's tokens; the telemetry session itself stays on its own endpoint and does not connect
    to the router (a peer with gossip off is never reached by rmw_zenoh's nodes:
    tests/ros2_driver/test_participant.py)."""
    import zenoh

    from amsipd.ros2.publisher import Ros2Publisher
    from amsipd.runtime.telemetry import open_telemetry
    from amsipd.schema.daemon import load_daemon_config
    from drivers.ros2_control.router import router_config

    router_port, own_port = free_port(), free_port()
    router = zenoh.open(router_config(f"tcp/127.0.0.1:{router_port}"))
    seen: list[str] = []
    try:
        # two subscriptions: a wildcard never matches a chunk that starts with @
        subs = [router.liveliness().declare_subscriber(k, lambda s: seen.append(
            str(s.key_expr)), history=True) for k in ("@ros2_lv/**", "amsip/**")]
        cfg = load_daemon_config(CONFIG, [f"telemetry.listen=[tcp/127.0.0.1:{own_port}]",
                                          "telemetry.ros2.enabled=true",
                                          f"telemetry.ros2.router=tcp/127.0.0.1:{router_port}"])
        tel = open_telemetry(cfg, {})
        pub = Ros2Publisher(tel.session, cfg.robot_id, ["j1"], router=cfg.telemetry.ros2.router)
        try:
            assert wait_for(lambda: any(k.startswith("@ros2_lv/0/") and k.endswith("/NN/%/%/amsipd")
                                        for k in seen), 10), seen
            assert str(pub.session.zid()) != str(tel.session.zid())
            time.sleep(0.3)
            assert not any(k.startswith("amsip/") for k in seen), seen  # telemetry not here
        finally:
            pub.close()
            tel.close()
        for sub in subs:
            sub.undeclare()
    finally:
        router.close()
