"""ROS 2 over rmw_zenoh: the wire form byte for byte against values published by rmw_zenoh's
design document (docs/design.md, rmw_zenoh 0.2.10) and by ROS 2's generated code
(rosidl_generator_c ``*__description.c``), the CDR against a decoder that is not ours (rosbags),
and a second Zenoh session that sees the tokens and every sample with its attachment.

No ROS 2 host was available: nothing here runs ``ros2 topic echo``.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

import ros2_zenoh as R
from amsipd.errors import ConfigError
from amsipd.ros2 import topics
from helpers.net import free_port, wait_for

# docs/design.md, "Topic and Service name mapping to Zenoh key expressions" and "Graph Cache"
DOC_STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DOC_ADD_TWO_INTS = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
DOC_CHATTER = f"0/chatter/std_msgs::msg::dds_::String_/{DOC_STRING_HASH}"
DOC_CHATTER_NS = f"0/robot1/chatter/std_msgs::msg::dds_::String_/{DOC_STRING_HASH}"
DOC_LISTENER_NODE = "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DOC_LISTENER_SUB = ("@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
                    f"std_msgs::msg::dds_::String_/{DOC_STRING_HASH}/::,10:,:,:,,")
DOC_TALKER_PUB = ("@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
                  f"std_msgs::msg::dds_::String_/{DOC_STRING_HASH}/::,7:,:,:,,")

# rosidl_generator_c output, ``<pkg>__msg__<Type>__EXPECTED_HASH`` (ROS 2 Jazzy builds)
GENERATED_HASHES = {
    R.JOINT_STATE: "a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    R.POSE_STAMPED: "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    R.HEADER: "f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    R.TIME: "b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
    R.POSE: "d501954e9476cea2996984e812054b68026ae0bfae789d9a10b23daf35cc90fa",
    R.POINT: "6963084842a9b04494d6b2941d11444708d892da2f4b09843b9c43f42a7f6881",
    R.QUATERNION: "8a765f66778c8ff7c8ab94afcc590a2ed5325a1d9a076ffff38fbce36f458684",
}


# -- hashes, key expressions, tokens -------------------------------------------------------------
def test_rihs01_matches_rmw_zenoh_docs_and_generated_code():
    assert R.rihs01(R.STRING) == DOC_STRING_HASH
    for type_name, digest in GENERATED_HASHES.items():
        assert R.rihs01(type_name) == "RIHS01_" + digest, type_name


def test_rihs01_matches_rosbags():
    typestore = pytest.importorskip("rosbags.typesys", reason="rosbags (extra viz) not installed")
    ts = typestore.get_typestore(typestore.Stores.ROS2_JAZZY)
    for type_name in R.TYPE_FIELDS:
        assert R.rihs01(type_name) == ts.hash_rihs01(type_name), type_name


def test_rihs01_changes_with_the_description(monkeypatch):
    fields = dict(R.TYPE_FIELDS)
    fields[R.TIME] = (("sec", R.FIELD_INT32, ""), ("nanosec", R.FIELD_INT32, ""))
    monkeypatch.setattr(R.typehash, "TYPE_FIELDS", fields)  # where rihs01 reads it
    assert R.rihs01(R.TIME) != "RIHS01_" + GENERATED_HASHES[R.TIME]
    assert R.rihs01(R.JOINT_STATE) != "RIHS01_" + GENERATED_HASHES[R.JOINT_STATE]


def test_data_keyexpr_matches_docs():
    assert R.topic_keyexpr(0, "/chatter", R.STRING) == DOC_CHATTER
    assert R.topic_keyexpr(0, "chatter", R.STRING) == DOC_CHATTER
    assert R.topic_keyexpr(0, "/robot1/chatter", R.STRING) == DOC_CHATTER_NS
    assert R.topic_keyexpr(3, topics.joint_states_topic("planar4-sim"), R.JOINT_STATE) == (
        "3/amsip/planar4_sim/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_"
        + GENERATED_HASHES[R.JOINT_STATE])
    assert R.dds_type_name("example_interfaces/srv/AddTwoInts") == (
        "example_interfaces::srv::dds_::AddTwoInts_")


def test_liveliness_tokens_match_docs():
    listener = R.NodeInfo(0, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener")
    talker = R.NodeInfo(0, "8b20917502ee955ac4476e0266340d5c", 0, "talker")
    assert R.node_token(listener) == DOC_LISTENER_NODE
    assert R.entity_token(listener, 10, R.SUBSCRIPTION, "/chatter", R.STRING,
                          R.Qos(depth=10)) == DOC_LISTENER_SUB
    assert R.entity_token(talker, 10, R.PUBLISHER, "/chatter", R.STRING,
                          R.Qos(depth=7)) == DOC_TALKER_PUB


def test_qos_keyexpr_writes_only_what_differs_from_rmw_zenoh_defaults():
    assert R.qos_keyexpr(R.RMW_ZENOH_DEFAULT_QOS) == "::,:,:,:,,"
    assert R.qos_keyexpr(R.Qos(reliability=R.RELIABILITY_BEST_EFFORT,
                               durability=R.DURABILITY_TRANSIENT_LOCAL, depth=1)) == "2:1:,1:,:,:,,"
    assert R.qos_keyexpr(R.Qos(history=R.HISTORY_KEEP_ALL, deadline=(1, 5))) == "::2,10:1,5:,:,,"


def test_names_are_ros_names():
    assert topics.joint_states_topic("pa10-sim") == "/amsip/pa10_sim/joint_states"
    assert topics.hand_pose_topic("7arm") == "/amsip/_7arm/hand_pose"
    with pytest.raises(ConfigError, match="telemetry.ros2"):
        topics.ros_token("a.b")
    with pytest.raises(ValueError):
        R.ros_token("a.b")
    assert R.mangle("/amsip/x/joint_states") == "%amsip%x%joint_states"


def test_gid_layout_low_then_high_little_endian():
    xxhash = pytest.importorskip("xxhash", reason="xxhash (extra viz) not installed")
    # XXH3-128 of the empty input (seed 0) is the xxHash reference value
    # 99aa06d3014798d86001c324468d497f; the GID stores low64 then high64, little-endian
    h = xxhash.xxh3_128_intdigest(b"")
    assert h == 0x99AA06D3014798D86001C324468D497F
    assert R.gid_from_xxh3_128(h) == bytes.fromhex("7f498d4624c30160" "d8984701d306aa99")
    from ros2_zenoh import entity_gid
    assert entity_gid(DOC_TALKER_PUB) == xxhash.xxh3_128_digest(DOC_TALKER_PUB.encode())[::-1]


# -- attachment ----------------------------------------------------------------------------------
def test_attachment_layout_is_design_md_publishers():
    gid = bytes(range(16))
    a = R.encode_attachment(1, 1_700_000_000_123_456_789, gid)
    assert a == (b"\x01" + b"\x00" * 7 + (1_700_000_000_123_456_789).to_bytes(8, "little")
                 + b"\x10" + gid)
    assert R.decode_attachment(a) == (1, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError):
        R.encode_attachment(1, 2, b"short")


def test_attachment_matches_zenoh_ext_serializer():
    zext = pytest.importorskip("zenoh.ext")
    gid = bytes(range(100, 116))
    ours = R.encode_attachment(42, -5, gid)
    # zenoh-cpp's ext::Serializer of (int64, int64, std::array<uint8_t, 16>) is what rmw_zenoh
    # writes; zenoh-python's serializer writes the same wire form for (Int64, Int64, bytes)
    theirs = zext.z_serialize((zext.Int64(42), zext.Int64(-5), gid)).to_bytes()
    assert ours == theirs
    import zenoh
    seq, ts, g = zext.z_deserialize(tuple[zext.Int64, zext.Int64, list[zext.UInt8]],
                                    zenoh.ZBytes(ours))
    assert (int(seq), int(ts), bytes(int(b) for b in g)) == (42, -5, gid)


# -- CDR against rosbags -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def typestore():
    typesys = pytest.importorskip("rosbags.typesys", reason="rosbags (extra viz) not installed")
    return typesys.get_typestore(typesys.Stores.ROS2_JAZZY)


@pytest.mark.parametrize("n,with_velocity", [(4, True), (7, False), (1, True), (0, False)])
def test_joint_state_cdr_decodes_with_rosbags(typestore, n, with_velocity):
    rng = np.random.default_rng(n)
    names = [f"joint_{k + 1}" for k in range(n)]
    q, qd = rng.normal(size=n), rng.normal(size=n) if with_velocity else np.zeros(0)
    stamp = 1_765_432_100_987_654_321
    data = R.cdr_joint_state(stamp, "world", names, q, qd)
    assert data[:4] == R.CDR_LE_HEADER
    msg = typestore.deserialize_cdr(data, R.JOINT_STATE)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp, 10**9)
    assert msg.header.frame_id == "world" and list(msg.name) == names
    np.testing.assert_array_equal(msg.position, q)
    np.testing.assert_array_equal(msg.velocity, qd)
    assert len(msg.effort) == 0
    # and byte for byte what rosbags itself writes
    assert bytes(typestore.serialize_cdr(msg, R.JOINT_STATE)) == data


@pytest.mark.parametrize("position", [[0.5, -0.25], [-0.7, 0.1, 0.7]])
def test_pose_stamped_cdr_decodes_with_rosbags(typestore, position):
    quat = R.planar_orientation(0.3)
    data = R.cdr_pose_stamped(5 * 10**9 + 7, "world", position, quat)
    msg = typestore.deserialize_cdr(data, R.POSE_STAMPED)
    p = msg.pose.position
    assert [p.x, p.y, p.z] == (list(position) + [0.0])[:3]
    o = msg.pose.orientation
    assert [o.x, o.y, o.z, o.w] == list(quat)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 7)
    assert bytes(typestore.serialize_cdr(msg, R.POSE_STAMPED)) == data


# -- a second Zenoh session sees the tokens and every sample -------------------------------------
def test_second_session_sees_tokens_and_every_sample(typestore):
    pytest.importorskip("xxhash", reason="xxhash (extra viz) not installed")
    import zenoh

    from amsipd.ros2.publisher import Ros2Publisher
    from ros2_zenoh import entity_gid
    from amsipd.schema.network import session_config

    ep = f"tcp/127.0.0.1:{free_port()}"
    pub_session = zenoh.open(session_config("peer", [ep], []))
    sub_session = zenoh.open(session_config("peer", [], [ep]))
    lock = threading.Lock()
    tokens: dict[str, str] = {}
    samples: list[tuple[str, bytes, bytes | None]] = []

    def on_token(s):
        with lock:
            tokens[str(s.key_expr)] = str(s.kind)

    def on_sample(s):
        att = s.attachment.to_bytes() if s.attachment is not None else None
        with lock:
            samples.append((str(s.key_expr), s.payload.to_bytes(), att))

    try:
        # rmw_zenoh's graph cache subscribes to @ros2_lv/<domain>/** (liveliness_utils.cpp
        # subscription_token); the data to the topic's key expression
        lsub = sub_session.liveliness().declare_subscriber("@ros2_lv/7/**", on_token, history=True)
        dsub = sub_session.declare_subscriber("7/amsip/**", on_sample)
        names = [f"j{k}" for k in range(1, 5)]
        pub = Ros2Publisher(pub_session, "planar4-sim", names, domain_id=7)
        js, hp, st = pub.topics["joint_states"], pub.topics["hand_pose"], pub.topics["job_state"]
        assert wait_for(lambda: len(tokens) == 4), tokens
        zid = str(pub_session.zid())
        assert tokens == {
            f"@ros2_lv/7/{zid}/0/0/NN/%/%/amsipd": "SampleKind.PUT",
            js.token: "SampleKind.PUT", hp.token: "SampleKind.PUT", st.token: "SampleKind.PUT"}
        assert js.token == (f"@ros2_lv/7/{zid}/0/1/MP/%/%/amsipd/%amsip%planar4_sim%joint_states/"
                            "sensor_msgs::msg::dds_::JointState_/RIHS01_"
                            + GENERATED_HASHES[R.JOINT_STATE] + "/::,10:,:,:,,")
        time.sleep(0.2)  # let the data subscription reach the publisher's session
        count = 40
        sent = []
        for k in range(count):
            q = np.array([0.1 * k, -0.2, 0.3, 0.4])
            stamp = time.time_ns()
            pub.publish(q, q * 2, [0.5 + 0.01 * k, 0.6], stamp_ns=stamp)
            sent.append((q, stamp))
        assert wait_for(lambda: len(samples) == 3 * count), len(samples)
        pub.close()
        assert wait_for(lambda: all(v == "SampleKind.DELETE" for v in tokens.values()))
        by_key = {js.keyexpr: [], hp.keyexpr: [], st.keyexpr: []}
        for key, payload, att in samples:
            by_key[key].append((payload, att))
        for topic, got in ((js, by_key[js.keyexpr]), (hp, by_key[hp.keyexpr]),
                           (st, by_key[st.keyexpr])):
            assert len(got) == count
            gid = entity_gid(topic.token)
            for k, (payload, att) in enumerate(got):
                assert att is not None, "rmw_zenoh subscribers drop samples without attachment"
                seq, stamp, g = R.decode_attachment(att)
                assert (seq, stamp, g) == (k + 1, sent[k][1], gid)
                msg = typestore.deserialize_cdr(payload, topic.type_name)
                if topic is js:
                    np.testing.assert_array_equal(msg.position, sent[k][0])
                    np.testing.assert_array_equal(msg.velocity, 2 * sent[k][0])
                    assert list(msg.name) == names
                elif topic is st:  # the job topic's JSON: idle without a job
                    assert json.loads(msg.data)["state"] == "idle"
                else:
                    assert msg.pose.position.x == pytest.approx(0.5 + 0.01 * k, abs=0)
        assert pub.errors == 0
        lsub.undeclare()
        dsub.undeclare()
    finally:
        pub_session.close()
        sub_session.close()
