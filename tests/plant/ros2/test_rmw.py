"""The rmw_zenoh layout against published values (rmw_zenoh's docs/design.md, `ros2 topic info -v`
outputs) and against rmw_zenoh's own hash code and Zenoh's own serializer."""

from __future__ import annotations

import struct
import subprocess
import sys

import pytest
import zenoh
import zenoh.ext as zext

from formation.plant.ros2 import rmw

# Published RIHS01 hashes (as `ros2 topic info -v` prints them on Jazzy, and design.md for String).
KNOWN_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}

# design.md's examples (demo_nodes_cpp talker/listener, domain 2 in the tokens).
TALKER_MP = (
    "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
)
LISTENER_MS = (
    "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/std_msgs::msg::dds_::String_/"
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,10:,:,:,,"
)
LISTENER_NN = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"

# GIDs computed by rmw_zenoh's own simplified_xxhash3.cpp (compiled from ros2/rmw_zenoh, low64 then
# high64 as Entity::Entity copies them): the talker's token, a 3-byte string, a 300-byte string.
GOLDEN_GIDS = {
    TALKER_MP: "ac170f31eadcd9ff0cd86d7a17907d1c",
    "abc": "50392f89945faf7885613a73b65ab006",
    "x" * 300: "5435c87d60b4d1a57abcd72aea375212",
}


@pytest.mark.parametrize("ros_type", sorted(KNOWN_HASHES))
def test_type_hashes_match_published_values(ros_type):
    assert rmw.type_hash(ros_type) == KNOWN_HASHES[ros_type]


@pytest.mark.parametrize("ros_type", sorted(KNOWN_HASHES))
def test_rosbags_definitions_give_the_published_hashes(ros_type):
    assert rmw.computed_type_hash(ros_type) == KNOWN_HASHES[ros_type]


def test_the_bridge_pins_its_hashes_and_needs_no_rosbags():
    assert set(rmw.PINNED_TYPE_HASHES) == set(KNOWN_HASHES) - {"std_msgs/msg/String"}
    assert all(KNOWN_HASHES[t] == h for t, h in rmw.PINNED_TYPE_HASHES.items())
    # The bridge's modules imported and its keys built with rosbags unimportable.
    code = (
        "import sys; sys.modules['rosbags'] = None\n"
        "from formation.plant.ros2 import bridge, bridge_ros_side, rmw\n"
        "for t in rmw.PINNED_TYPE_HASHES: rmw.topic_key(0, '/robot3/x', t)\n"
        "assert not [m for m in sys.modules if m.startswith('rosbags.')]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_dds_type_names():
    assert rmw.dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert rmw.dds_type_name("nav_msgs/msg/Odometry") == "nav_msgs::msg::dds_::Odometry_"
    with pytest.raises(rmw.Ros2NameError, match="package/msg/Name"):
        rmw.dds_type_name("Twist")


def test_topic_keys_match_design_md_and_namespaces():
    chatter = rmw.topic_key(0, "/chatter", "std_msgs/msg/String")
    assert chatter == (
        "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    assert rmw.topic_key(0, rmw.fully_qualified_name("/robot1", "chatter"), "std_msgs/msg/String") == (
        "0/robot1/" + chatter[2:]
    )
    assert rmw.topic_key(7, rmw.fully_qualified_name("robot3", "cmd_vel"), "geometry_msgs/msg/Twist") == (
        "7/robot3/cmd_vel/geometry_msgs::msg::dds_::Twist_/" + KNOWN_HASHES["geometry_msgs/msg/Twist"]
    )


def test_fully_qualified_names():
    assert rmw.fully_qualified_name("", "odom") == "/odom"
    assert rmw.fully_qualified_name("/", "odom") == "/odom"
    assert rmw.fully_qualified_name("/a/b/", "odom") == "/a/b/odom"
    assert rmw.fully_qualified_name("/robot3", "/cmd_vel") == "/cmd_vel"  # absolute names ignore the namespace
    for bad_ns, bad_name in (("/robot 3", "odom"), ("/", "odom//x"), ("/", "9odom")):
        with pytest.raises(rmw.Ros2NameError):
            rmw.fully_qualified_name(bad_ns, bad_name)


def test_qos_chunks():
    assert rmw.qos_to_keyexpr(rmw.Qos(depth=10)) == "::,10:,:,:,,"
    assert rmw.qos_to_keyexpr(rmw.Qos(depth=42)) == "::,:,:,:,,"
    assert rmw.qos_to_keyexpr(rmw.Qos(reliability=rmw.RELIABILITY_BEST_EFFORT, depth=5)) == "2::,5:,:,:,,"
    assert rmw.qos_to_keyexpr(rmw.Qos(durability=rmw.DURABILITY_TRANSIENT_LOCAL, depth=1)) == ":1:,1:,:,:,,"


def test_tokens_reproduce_design_md_examples():
    zid_talker, zid_listener = "8b20917502ee955ac4476e0266340d5c", "aac3178e146ba6f1fc6e6a4085e77f21"
    assert rmw.node_token(2, zid_listener, 0, "", "listener") == LISTENER_NN
    assert (
        rmw.endpoint_token(
            "MP", 2, zid_talker, 0, 10, "/", "talker", "/chatter", "std_msgs/msg/String", rmw.Qos(depth=7)
        )
        == TALKER_MP
    )
    assert (
        rmw.endpoint_token("MS", 2, zid_listener, 0, 10, "", "listener", "/chatter", "std_msgs/msg/String")
        == LISTENER_MS
    )


def test_namespaced_tokens_mangle_every_slash_and_parse_back():
    tok = rmw.endpoint_token("MS", 0, "ab12", 3, 5, "/robot3", "turtlebot3_node", "/robot3/cmd_vel",
                             "geometry_msgs/msg/Twist")  # fmt: skip
    assert tok.split("/")[6:10] == ["%", "%robot3", "turtlebot3_node", "%robot3%cmd_vel"]
    t = rmw.parse_token(tok)
    assert (t.kind, t.namespace, t.node_name, t.topic, t.dds_type) == (
        "MS", "/robot3", "turtlebot3_node", "/robot3/cmd_vel", "geometry_msgs::msg::dds_::Twist_"
    )  # fmt: skip
    assert t.type_hash == KNOWN_HASHES["geometry_msgs/msg/Twist"] and t.qos == "::,10:,:,:,,"
    n = rmw.parse_token(rmw.node_token(0, "ab12", 3, "/robot3", "turtlebot3_node"))
    assert (n.kind, n.node_id, n.entity_id, n.namespace, n.topic) == ("NN", "3", "3", "/robot3", None)
    for bad in ("@ros2_lv/0/z/0/0/XX/%/%/n", "other/0/z/0/0/NN/%/%/n", "@ros2_lv/0/z/0/0/MP/%/%/n"):
        with pytest.raises(rmw.TokenError):
            rmw.parse_token(bad)


@pytest.mark.parametrize("text", sorted(GOLDEN_GIDS, key=len))
def test_gid_equals_rmw_zenoh_xxhash3(text):
    assert rmw.gid_of(text).hex() == GOLDEN_GIDS[text]


def test_attachment_is_zenoh_ext_serialization_of_int64_int64_array16():
    gid = bytes(range(16))
    att = rmw.Attachment(sequence_number=1, source_timestamp_ns=1_750_000_000_123_456_789, gid=gid)
    raw = att.encode()
    # zenoh-cpp serializes std::array<uint8_t, 16> as a sequence: what zenoh's own serializer writes.
    expected = zext.z_serialize((zext.Int64(1), zext.Int64(1_750_000_000_123_456_789), gid)).to_bytes()
    assert raw == expected and len(raw) == 33
    assert raw == struct.pack("<qq", 1, 1_750_000_000_123_456_789) + b"\x10" + gid
    assert rmw.Attachment.decode(raw) == att
    decoded = zext.z_deserialize(tuple[zext.Int64, zext.Int64, bytes], zenoh.ZBytes(raw))
    assert decoded == (1, 1_750_000_000_123_456_789, gid)


def test_bad_attachments_are_refused():
    good = rmw.Attachment(5, 6, bytes(16)).encode()
    with pytest.raises(rmw.AttachmentError, match="32 bytes"):
        rmw.Attachment.decode(good[:-1])
    with pytest.raises(rmw.AttachmentError, match="GID length 15"):
        rmw.Attachment.decode(good[:16] + b"\x0f" + bytes(16))
    with pytest.raises(rmw.AttachmentError, match="GID of 4 bytes"):
        rmw.Attachment(1, 2, b"abcd").encode()
