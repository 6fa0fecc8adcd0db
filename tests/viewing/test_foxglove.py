"""The Foxglove view: a client speaking the SDK's WebSocket protocol (subprotocol
``foxglove.sdk.v1``, JSON control messages, binary message data: opcode 0x01, u32 subscription id,
u64 log time, payload; foxglove-sdk ``rust/foxglove/src/websocket/handshake.rs`` and
``protocol/v1/server/message_data.rs``) receives every advertised channel and the messages, which
decode with the advertised schemas (protobuf by Google's decoder); an MCAP file read back with the
``mcap`` package has every channel with the expected count and schema."""

from __future__ import annotations

import base64
import json
import logging
import socket
import struct
import threading
import time

import numpy as np
import pytest

from amsipd.errors import ConfigError
from amsipd.schema import viz as V

pytest.importorskip("foxglove", reason="foxglove-sdk (extra viz) not installed")

from amsipd.core.bands import band_codes, band_value, polygon_sdist_points  # noqa: E402
from amsipd.viz.foxglove_view import FoxgloveView, band_rgba  # noqa: E402
from amsipd.schema.job import idle_status  # noqa: E402
from amsipd.viz.scene import VizScene, polygon_band_outlines, viz_frame, viz_scene  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"
ALL_TOPICS = {V.SCENE: "foxglove.SceneUpdate", V.JOINT_STATES: "foxglove.JointStates",
              V.JOINT_COMMAND: "foxglove.JointStates", V.LOG: "foxglove.Log",
              V.STATE: "amsipd.state",
              V.INDEX: "amsipd.index", V.OPTIMIZER: "amsipd.optimizer",
              V.TIMING: "amsipd.timing", V.STATUS: "amsipd.status", V.JOB: "amsipd.job"}


def payloads(k: int, n: int) -> dict[str, dict]:
    """One frame's telemetry payloads in the form of amsipd.runtime.payloads.frame_payloads."""
    t = k / 33.0
    return {
        "state": {"t": t, "q": [0.0] * n, "hand": [1.0, 2.0]},
        "index": {"t": t, "actual": {"E": 4.0 + k, "U": -1.0, "S": 3.0 + k},
                  "imaginary": {"E": 5.0, "U": 0.0, "S": 5.0}},
        "optimizer": {"t": t, "generation": k, "best": 5.0, "mean": 4.0, "reachable": 0.9,
                      "q_target": [0.1] * n, "eval_time_s": 0.004, "workpiece_version": 1},
        "timing": {"t": t, "period_s": 1 / 33, "lateness_s": 1e-5 * k, "lateness_p99_s": 3e-4,
                   "lateness_max_s": 1e-3, "overruns": 0,
                   "stage_s": {"frame_work": 0.002, "optimizer": None, "control_work_p99": 4e-4},
                   "control": {"cycles": 10, "overruns": 0, "lateness_p99_s": 2e-4},
                   "frame": {"cycles": k, "overruns": 0}},
        "status": {"t": t, "lifecycle": "active", "faults": [], "message": "running",
                   "gains": {"K_p": 30.0}, "workpiece_version": 1},
        "job": idle_status(),
    }


@pytest.fixture(scope="module")
def planar_frames(planar):
    arm, scene = planar.arm, planar.scene
    rng = np.random.default_rng(3)
    q0 = np.array([1.274, -2.269, 1.240, 2.603])
    out = []
    for k in range(8):
        q = q0 + rng.normal(scale=0.05, size=4)
        out.append(viz_frame(arm, scene, q, rng.normal(size=4), rng.normal(size=4), k / 33.0,
                             q_target=q + 0.1))
    return out


def joint_names(n: int) -> list[str]:
    return [f"joint_{k + 1}" for k in range(n)]


def protobuf_class(schema_name: str, schema_b64: str):
    """The message class of an advertised protobuf schema (a FileDescriptorSet), by Google's
    protobuf runtime: a decoder that is not foxglove-sdk's."""
    pb = pytest.importorskip("google.protobuf", reason="protobuf not installed")
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    del pb
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


# -- configuration -------------------------------------------------------------------------------
@pytest.mark.parametrize("listen", ["0.0.0.0:8765", "192.168.1.10:8765", "[::]:8765",
                                    "127.0.0.1", "ws://127.0.0.1:8765"])
def test_listen_off_the_loopback_is_a_config_error(planar, listen):
    with pytest.raises(ConfigError, match="telemetry.foxglove.listen"):
        FoxgloveView(joint_names(4), viz_scene(planar.scene), listen=listen)


def test_zstd_is_refused(planar, tmp_path):
    with pytest.raises(ConfigError, match="mcap_compression"):
        FoxgloveView(joint_names(4), viz_scene(planar.scene), listen=None,
                     mcap_path=str(tmp_path / "x.mcap"), mcap_compression="zstd")


# -- geometry ------------------------------------------------------------------------------------
def test_band_codes_follow_eq_9_bands(planar):
    d = np.array([-0.01, 0.0, 0.099, 0.1, 0.25, 0.31, 5.0])
    assert band_codes(d, 0.1, 3).tolist() == [0, 1, 1, 2, 3, 4, 4]
    # the same bands as the index's own kernel, boundaries included
    sc = planar.scene
    rng = np.random.default_rng(9)
    d = np.r_[rng.uniform(-0.1, 0.5, 500), np.arange(-1, 6) * sc.dh_m]
    value = {0: sc.v0, **{k + 1: v for k, v in enumerate(sc.v)}, len(sc.v) + 1: 0.0}
    for di, code in zip(d, band_codes(d, sc.dh_m, len(sc.v)).tolist()):
        assert band_value(di, False, sc.v0, sc.v, sc.dh_m) == value[code], di
    assert band_rgba(0, 3) != band_rgba(1, 3) != band_rgba(3, 3) != band_rgba(4, 3)


def test_band_outlines_lie_at_k_dh(planar):
    poly, dh, nk = planar.scene.polygon_m, 0.1, 3
    outlines = polygon_band_outlines(poly, dh, nk)
    assert len(outlines) == nk
    for k, segs in enumerate(outlines, start=1):
        assert segs.shape[1:] == (2, 2) and len(segs) > 50
        d = polygon_sdist_points(poly, segs.reshape(-1, 2))
        # linear interpolation on cells of dh / 5: within a small fraction of a cell
        assert np.abs(d - k * dh).max() < 0.01 * dh


# -- live server ---------------------------------------------------------------------------------
def _recv_json_until(ws, done, timeout_s=5.0) -> list[dict]:
    out, end = [], time.monotonic() + timeout_s
    while not done(out):
        left = end - time.monotonic()
        if left <= 0:
            raise AssertionError(f"server messages so far: {out}")
        m = ws.recv(timeout=left)
        if isinstance(m, str):
            out.append(json.loads(m))
    return out


def _channels(msgs: list[dict]) -> dict[str, dict]:
    return {c["topic"]: c for m in msgs if m["op"] == "advertise" for c in m["channels"]}


def test_websocket_client_gets_every_channel_and_decodes_them(planar, planar_frames):
    sync_client = pytest.importorskip("websockets.sync.client",
                                      reason="websockets (extra viz) not installed")
    arm, scene = planar.arm, planar.scene
    names = joint_names(arm.n)
    # a backlog that holds the whole burst: this test counts every message
    view = FoxgloveView(names, viz_scene(scene), listen="127.0.0.1:0", name="amsipd-test",
                        backlog=1024)
    log = logging.getLogger("amsipd.test.foxglove")
    log.addHandler(view.log_queue)
    log.setLevel(logging.INFO)
    try:
        assert view.port and view.port != 8765
        with sync_client.connect(f"ws://127.0.0.1:{view.port}", subprotocols=[SUBPROTOCOL],
                                 open_timeout=5) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            msgs = _recv_json_until(ws, lambda ms: set(_channels(ms)) >= set(ALL_TOPICS))
            assert msgs[0]["op"] == "serverInfo" and msgs[0]["name"] == "amsipd-test"
            chans = _channels(msgs)
            for topic, schema_name in ALL_TOPICS.items():
                assert chans[topic]["schemaName"] == schema_name, topic
            for topic, schema in V.JSON_SCHEMAS.items():
                assert chans[topic]["encoding"] == "json"
                assert chans[topic]["schemaEncoding"] == "jsonschema"
                assert json.loads(chans[topic]["schema"]) == schema
            sub_of = {i + 1: chans[t]["id"] for i, t in enumerate(sorted(ALL_TOPICS))}
            topic_of = {i: t for i, t in zip(sub_of, sorted(ALL_TOPICS))}
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": sid, "channelId": cid} for sid, cid in sub_of.items()]}))
            time.sleep(0.3)  # the subscription reaches the server before the first frame
            n_frames = 40
            for k in range(n_frames):
                if k % 10 == 0:
                    log.info("frame %d", k)
                view.log_frame(planar_frames[k % len(planar_frames)], payloads(k, arm.n))
            got: dict[str, list[tuple[int, bytes]]] = {t: [] for t in ALL_TOPICS}
            end = time.monotonic() + 5
            while any(len(v) < (4 if t == V.LOG else n_frames) for t, v in got.items()):
                m = ws.recv(timeout=max(0.01, end - time.monotonic()))
                if isinstance(m, bytes):
                    assert m[0] == 0x01  # message data
                    sid, log_time = struct.unpack_from("<IQ", m, 1)
                    got[topic_of[sid]].append((log_time, m[13:]))
        assert view.counters.errors == 0, view.counters.last_error
    finally:
        log.removeHandler(view.log_queue)
        view.close()
    # JSON channels: what was logged, in order
    for k, (_, data) in enumerate(got[V.INDEX]):
        assert json.loads(data) == payloads(k, arm.n)["index"]
    assert [json.loads(d)["generation"] for _, d in got[V.OPTIMIZER]] == list(range(n_frames))
    assert json.loads(got[V.TIMING][3][1])["lateness_s"] == pytest.approx(3e-5)
    # protobuf channels, decoded with the advertised schemas
    Scene = protobuf_class("foxglove.SceneUpdate", chans[V.SCENE]["schema"])
    Joints = protobuf_class("foxglove.JointStates", chans[V.JOINT_STATES]["schema"])
    Log = protobuf_class("foxglove.Log", chans[V.LOG]["schema"])
    first = Scene.FromString(got[V.SCENE][0][1])
    ents = {e.id: e for e in first.entities}
    assert set(ents) == {"object", "path", "arm/actual", "arm/imaginary", "targets", "points", "tool"}
    later = Scene.FromString(got[V.SCENE][1][1])  # the static entities are not in every frame
    assert {e.id for e in later.entities} == {"arm/actual", "arm/imaginary", "targets", "points",
                                              "tool"}
    f0 = planar_frames[0]
    line = ents["arm/actual"].lines[0]
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in line.points],
                               np.c_[f0.actual_frames_m, np.zeros(arm.n + 1)])
    spheres = ents["points"].spheres
    assert len(spheres) == len(f0.points_m)
    for s, c in zip(spheres, f0.point_bands.tolist()):
        assert (s.color.r, s.color.g, s.color.b) == pytest.approx(band_rgba(c, len(scene.v))[:3])
    assert len(ents["object"].lines) == 1 + len(scene.v)  # the outline and one line per band
    js = Joints.FromString(got[V.JOINT_STATES][0][1])
    assert [j.name for j in js.joints] == names
    np.testing.assert_allclose([j.position for j in js.joints], f0.q_rad)
    cmd = Joints.FromString(got[V.JOINT_COMMAND][0][1])
    np.testing.assert_allclose([j.velocity for j in cmd.joints], f0.command_rad_s)
    np.testing.assert_allclose([j.position for j in cmd.joints], f0.q_target_rad)
    logs = [Log.FromString(d) for _, d in got[V.LOG]]
    assert [m.message for m in logs] == ["frame 0", "frame 10", "frame 20", "frame 30"]
    assert {m.name for m in logs} == {"amsipd.test.foxglove"}


def test_slow_viewer_loses_messages_not_frames(planar, planar_frames):
    sync_client = pytest.importorskip("websockets.sync.client",
                                      reason="websockets (extra viz) not installed")
    view = FoxgloveView(joint_names(4), viz_scene(planar.scene), listen="127.0.0.1:0", backlog=16)
    try:
        with sync_client.connect(f"ws://127.0.0.1:{view.port}", subprotocols=[SUBPROTOCOL],
                                 max_queue=4, open_timeout=5) as ws:
            chans = _channels(_recv_json_until(ws, lambda ms: V.INDEX in _channels(ms)
                                               and V.SCENE in _channels(ms)))
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": chans[V.INDEX]["id"]},
                {"id": 2, "channelId": chans[V.SCENE]["id"]}]}))
            time.sleep(0.3)
            n_frames, worst = 1500, 0.0
            for k in range(n_frames):  # the client reads nothing meanwhile
                t0 = time.perf_counter()
                view.log_frame(planar_frames[k % len(planar_frames)], payloads(k, 4))
                worst = max(worst, time.perf_counter() - t0)
            seen = []
            try:
                while True:
                    m = ws.recv(timeout=1.0)
                    if isinstance(m, bytes) and struct.unpack_from("<I", m, 1)[0] == 1:
                        seen.append(json.loads(m[13:])["actual"]["S"] - 3.0)
            except TimeoutError:
                pass
    finally:
        view.close()
    assert view.counters.errors == 0
    # a viewer that blocked the frame would hold it for its socket's timeout (seconds); the
    # bound is a frame's 30 ms plus the machine's own stall (bench/probe.py)
    assert worst < 0.15, f"a frame took {worst * 1e3:.1f} ms with a stalled viewer"
    assert seen and seen[-1] == n_frames - 1  # the newest frame arrives
    assert len(seen) < n_frames  # and older ones were dropped for the slow viewer
    assert seen == sorted(seen)


# -- MCAP ----------------------------------------------------------------------------------------
def test_mcap_has_every_channel_with_count_and_schema(planar, planar_frames, tmp_path):
    reader_mod = pytest.importorskip("mcap.reader", reason="mcap (extra viz) not installed")
    pytest.importorskip("lz4", reason="lz4 (extra viz) not installed")
    path = tmp_path / "run.mcap"
    view = FoxgloveView(joint_names(4), viz_scene(planar.scene), listen=None,
                        mcap_path=str(path))
    log = logging.getLogger("amsipd.test.mcap")
    log.addHandler(view.log_queue)
    try:
        n_frames = 50
        for k in range(n_frames):
            if k in (0, 17, 49):
                log.warning("line %d", k)
            view.log_frame(planar_frames[k % len(planar_frames)], payloads(k, 4))
    finally:
        log.removeHandler(view.log_queue)
        view.close()
    with open(path, "rb") as f:
        reader = reader_mod.make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(ALL_TOPICS)
        counts = {t: summary.statistics.channel_message_counts[c.id] for t, c in topics.items()}
        expected = {t: n_frames for t in ALL_TOPICS} | {V.LOG: 3}
        assert counts == expected
        for topic, schema_name in ALL_TOPICS.items():
            schema = summary.schemas[topics[topic].schema_id]
            assert schema.name == schema_name
            if topic in V.JSON_SCHEMAS:
                assert (topics[topic].message_encoding, schema.encoding) == ("json", "jsonschema")
                assert json.loads(schema.data) == V.JSON_SCHEMAS[topic]
            else:
                assert (topics[topic].message_encoding, schema.encoding) == ("protobuf",
                                                                             "protobuf")
        assert {c.compression for c in summary.chunk_indexes} == {"lz4"}
        index = [json.loads(m.data) for _, ch, m in reader.iter_messages(topics=[V.INDEX])]
    assert [p["actual"]["S"] for p in index] == [3.0 + k for k in range(n_frames)]


def test_pa10_scene_is_3d_with_boxes_and_bands(pa10):
    arm, scene = pa10.arm, pa10.scene
    vs = viz_scene(scene)
    assert vs.boxes_m is not None and vs.polygon_m is None
    view = FoxgloveView(joint_names(arm.n), vs, listen=None)
    try:
        import foxglove.messages as M

        update = M.SceneUpdate(entities=view.msgs.static_entities(vs, None))
        schema = M.SceneUpdate.get_schema()
        Scene = protobuf_class(schema.name, base64.b64encode(bytes(schema.data)))
        obj = {e.id: e for e in Scene.FromString(update.encode()).entities}["object"]
        assert len(obj.cubes) == len(scene.boxes_m) * (len(scene.v) + 1)
        q = np.zeros(arm.n)
        f = viz_frame(arm, scene, q, q, q, 0.0)
        assert f.actual_frames_m.shape == (arm.n + 1, 3) and f.imaginary_frames_m is None
        view.log_frame(f, None)  # no server, no file: nothing is built
        assert view.counters.errors == 0 and (view.counters.frames, view.counters.skipped) == (0, 1)
        assert len(view.msgs.frame_entities(f, len(scene.v), None)) == 4  # arm, targets, points, tool
    finally:
        view.close()


def test_log_lines_from_other_threads_are_queued_not_sent(planar, planar_frames, tmp_path):
    view = FoxgloveView(joint_names(4), viz_scene(planar.scene), listen=None,
                        mcap_path=str(tmp_path / "x.mcap"))
    log = logging.getLogger("amsipd.test.threads")
    log.addHandler(view.log_queue)
    try:
        t = threading.Thread(target=lambda: [log.warning("from a thread %d", i) for i in range(5)])
        t.start()
        t.join()
        assert len(view.log_queue.records) == 5 and view.counters.log_lines == 0
        view.log_frame(planar_frames[0])
        assert len(view.log_queue.records) == 0 and view.counters.log_lines == 5
    finally:
        log.removeHandler(view.log_queue)
        view.close()


def test_port_taken_is_an_amsip_error(planar):
    from amsipd.errors import AmsipError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(AmsipError, match="foxglove: cannot start"):
            FoxgloveView(joint_names(4), viz_scene(planar.scene), listen=f"127.0.0.1:{port}")


def test_vizscene_needs_one_object():
    with pytest.raises(ValueError):
        VizScene(path_m=np.zeros((2, 2)), dh_m=0.1, nk=3)


# -- layout --------------------------------------------------------------------------------------
def test_layout_opens_on_the_3d_view_and_plots_fields_that_exist():
    """config/foxglove/amsipd-layout.json is in the Foxglove app's export format (configById and a
    split tree of panel ids, as foxglove-sdk's example layouts): every plotted path names a field
    of our JSON schemas, so the layout cannot drift from the wire format."""
    from helpers import ROOT

    path = ROOT / "config" / "foxglove" / "amsipd-layout.json"
    layout = json.loads(path.read_text())
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert set(node) >= {"first", "second", "direction"}
        return leaves(node["first"]) + leaves(node["second"])

    panels = leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    assert panels[0].startswith("3D!")
    assert set(layout["configById"][panels[0]]["topics"]) == {V.SCENE}
    plotted = {}
    for pid in panels[1:]:
        assert pid.startswith("Plot!")
        for series in layout["configById"][pid]["paths"]:
            topic, *fields = series["value"].split(".")
            props = V.JSON_SCHEMAS[topic]["properties"]
            for f in fields[:-1]:
                props = props[f]["properties"]
            assert fields[-1] in props, series["value"]
            plotted.setdefault(pid, []).append(series["value"])
    values = [v for vs in plotted.values() for v in vs]
    assert "/amsip/index.actual.S" in values and "/amsip/index.actual.E" in values
    assert "/amsip/timing.lateness_s" in values


def test_the_tool_frame_is_drawn_at_the_tcp_along_its_axes(pa10):
    """Foxglove's tool frame: three lines from the TCP (the last frame origin) along the columns
    of its rotation (x red, y green, z blue); with a path orientation also the desired frame at
    r_d(t)."""
    import dataclasses

    from amsipd.core.model import HandPath
    from amsipd.core.rotations import rpy_matrix
    from amsipd.core.task import tcp_pose
    from amsipd.schema.robot_scene import PathConfig
    from amsipd.viz.foxglove_view import AXIS_RGBA, TOOL_AXIS_FRACTION

    import foxglove.messages as M

    schema = M.SceneUpdate.get_schema()
    Scene = protobuf_class(schema.name, base64.b64encode(bytes(schema.data)))

    def decoded(entities) -> dict:
        return {e.id: e for e in Scene.FromString(M.SceneUpdate(entities=entities).encode()).entities}

    arm, scene = pa10.arm, pa10.scene
    vs = viz_scene(scene)
    view = FoxgloveView(joint_names(arm.n), vs, listen=None)
    try:
        q = np.array([0.3, -0.5, 0.2, 1.1, -0.4, 0.6, 0.1])
        f = viz_frame(arm, scene, q, q, q, 1.0)
        p, R = tcp_pose(arm, q)
        np.testing.assert_allclose(f.actual_frames_m[-1], p, atol=1e-12)
        ents = decoded(view.msgs.frame_entities(f, len(scene.v), None))
        assert "tool/desired" not in ents  # paper-pa10's path has no orientation
        length = TOOL_AXIS_FRACTION * np.sum(np.linalg.norm(np.diff(f.actual_frames_m, axis=0), axis=1))
        lines = ents["tool"].lines
        assert len(lines) == 3
        for k, line in enumerate(lines):
            ends = np.array([[pt.x, pt.y, pt.z] for pt in line.points])
            np.testing.assert_allclose(ends, [p, p + length * R[:, k]], atol=1e-12)
            assert (line.color.r, line.color.g, line.color.b) == pytest.approx(AXIS_RGBA[k][:3])
        cfg = scene.path  # the same line with a held orientation: the desired frame at r_d(t)
        held = HandPath.from_config(PathConfig.model_validate(
            {"kind": "line", "start_m": cfg.vertices_m[0].tolist(),
             "velocity_m_s": ((cfg.vertices_m[1] - cfg.vertices_m[0]) / cfg.duration_s).tolist(),
             "duration_s": cfg.duration_s, "orientation": {"rpy_deg": [180, 0, 30]}}))
        f = viz_frame(arm, dataclasses.replace(scene, path=held), q, q, q, 1.0)
        ents = decoded(view.msgs.frame_entities(f, len(scene.v), None))
        z = ents["tool/desired"].lines[2]
        ends = np.array([[pt.x, pt.y, pt.z] for pt in z.points])
        R_d = rpy_matrix(np.radians([180, 0, 30]))
        np.testing.assert_allclose(ends, [f.rd_t_m, f.rd_t_m + length * R_d[:, 2]], atol=1e-12)
    finally:
        view.close()
