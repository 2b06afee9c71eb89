"""The rmw_zenoh layout of ROS 2 topics on Zenoh: key expressions, type hashes, attachments, liveliness tokens.

Pure functions, no Zenoh session. The layout followed is that of ``rmw_zenoh_cpp`` on the **Jazzy**
branch, release **0.2.5** (2025-06-18), the same on the wire as Jazzy 0.2.4 on (the attachment format
changed in 0.2.4, PR #601 and its backports; earlier releases wrote string keys into the attachment and
are not supported). Humble is not supported: its rmw_zenoh writes ``TypeHashNotSupported`` instead of the
RIHS01 hash in keys and tokens. Rolling/Kilted (0.6.0 on) share the attachment format; not checked.
Files of ros2/rmw_zenoh followed (``rmw_zenoh_cpp/src/detail/``):

- ``liveliness_utils.cpp``: ``TopicInfo::TopicInfo`` (topic key expression, ``strip_slashes``),
  ``Entity::Entity`` (token layout, ``mangle_name``, the GID as XXH3-128 of the token, low 64 bits
  first), ``qos_to_keyexpr``;
- ``attachment_helpers.cpp``: ``AttachmentData::serialize_to_zbytes`` (zenoh-cpp ``ext::Serializer``:
  int64, int64, ``std::array<uint8_t, 16>``, the array as a sequence with a LEB128 length);
- ``rmw_publisher_data.cpp``: the sequence number starts at 1 and the source timestamp is
  ``system_clock`` nanoseconds; ``rmw_node_data.cpp`` / ``rmw_context_impl_s.cpp``: a node's token
  carries its id twice, and nodes and endpoints draw ids from one counter per context;
- ``qos.cpp``: the default profile that ``qos_to_keyexpr`` leaves out (RELIABLE, VOLATILE,
  KEEP_LAST 42, infinite durations, AUTOMATIC liveliness);
- ``type_support_common.cpp``: ``_create_type_name`` (``pkg::msg::dds_::Type_``);
- ``docs/design.md``: the examples (``std_msgs/msg/String``'s hash, the ``listener``/``talker`` tokens).

Type hashes (RIHS01, REP 2011): the four messages of the bridge are pinned (``PINNED_TYPE_HASHES``), any
other is computed with ``rosbags`` from its Jazzy message definitions.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import cache

#: The rmw_zenoh release whose wire layout this module follows.
RMW_ZENOH_RELEASE = "rmw_zenoh_cpp 0.2.5 (ROS 2 Jazzy), the layout of Jazzy >= 0.2.4 (not Humble)"

ADMIN_SPACE = "@ros2_lv"
ENTITY_NODE = "NN"
ENTITY_PUBLISHER = "MP"
ENTITY_SUBSCRIPTION = "MS"
ENTITY_SERVICE = "SS"
ENTITY_CLIENT = "SC"
ENTITY_KINDS = (ENTITY_NODE, ENTITY_PUBLISHER, ENTITY_SUBSCRIPTION, ENTITY_SERVICE, ENTITY_CLIENT)
SLASH_REPLACEMENT = "%"
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE

_NAME_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class Ros2NameError(ValueError):
    """A ROS 2 name (namespace, node or topic) that rmw_zenoh could not map onto a key expression."""


class AttachmentError(ValueError):
    """An attachment that is not rmw_zenoh's 33-byte layout."""


class TokenError(ValueError):
    """A liveliness key expression that is not an rmw_zenoh entity token."""


# ---------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------


def normalize_namespace(namespace: str) -> str:
    """A node namespace as rcl gives it: ``"/"`` for none, else ``"/a/b"`` (no trailing slash)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    if ns != "/":
        for part in ns[1:].split("/"):
            if not _NAME_TOKEN.match(part):
                raise Ros2NameError(f"namespace {namespace!r}: {part!r} is not a valid ROS 2 name token")
    return ns


def validate_node_name(name: str) -> str:
    if not _NAME_TOKEN.match(name):
        raise Ros2NameError(f"node name {name!r}: letters, digits and '_' only, not starting with a digit")
    return name


def fully_qualified_name(namespace: str, name: str) -> str:
    """The fully qualified topic name: ``name`` resolved against ``namespace`` (``"/robot3/cmd_vel"``)."""
    if name.startswith("/"):
        fq = name.rstrip("/")
    else:
        ns = normalize_namespace(namespace)
        fq = (ns.rstrip("/") + "/" + name).rstrip("/")
    parts = fq[1:].split("/")
    if not fq or any(not _NAME_TOKEN.match(p) for p in parts):
        raise Ros2NameError(f"topic {name!r} in namespace {namespace!r}: not a valid ROS 2 name")
    return fq


def mangle(name: str) -> str:
    """rmw_zenoh's ``mangle_name``: every ``/`` becomes ``%`` (so ``"/"`` -> ``"%"``)."""
    return name.replace("/", SLASH_REPLACEMENT)


def demangle(name: str) -> str:
    return name.replace(SLASH_REPLACEMENT, "/")


def dds_type_name(ros_type: str) -> str:
    """``"geometry_msgs/msg/Twist"`` -> ``"geometry_msgs::msg::dds_::Twist_"`` (the DDS name of the CDR type)."""
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(_NAME_TOKEN.match(p) for p in parts):
        raise Ros2NameError(f"type {ros_type!r}: expected package/msg/Name")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


#: RIHS01 hashes of the messages the bridge and the fake robot exchange, pinned so that the bridge needs no
#: message library at run time (the values ``ros2 topic info -v`` prints on Jazzy; the tests check that
#: rosbags' Jazzy definitions give the same).
PINNED_TYPE_HASHES = {
    "geometry_msgs/msg/Twist": "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "geometry_msgs/msg/TwistStamped": "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
}


def type_hash(ros_type: str) -> str:
    """The RIHS01 type hash (``"RIHS01_<64 hex>"``) of a message type: pinned for the bridge's four, else
    computed by rosbags from its Jazzy definitions."""
    pinned = PINNED_TYPE_HASHES.get(ros_type)
    return pinned if pinned is not None else computed_type_hash(ros_type)


@cache
def computed_type_hash(ros_type: str) -> str:
    """The RIHS01 type hash computed by rosbags from its ROS 2 Jazzy message definitions."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise RuntimeError("type hashes need rosbags: pip install 'formation-hil[ros2]'") from exc
    store = get_typestore(Stores.ROS2_JAZZY)
    if ros_type not in store.types:
        raise Ros2NameError(f"type {ros_type!r} is not in rosbags' ROS 2 Jazzy definitions")
    return store.hash_rihs01(ros_type)


def topic_key(domain_id: int, fq_name: str, ros_type: str) -> str:
    """The Zenoh key of a topic: ``<domain>/<fq name without leading slash>/<DDS type>/<type hash>``."""
    return f"{int(domain_id)}/{fq_name.strip('/')}/{dds_type_name(ros_type)}/{type_hash(ros_type)}"


# ---------------------------------------------------------------------------------------------
# QoS in the token (qos_to_keyexpr)
# ---------------------------------------------------------------------------------------------

RELIABILITY_RELIABLE, RELIABILITY_BEST_EFFORT = 1, 2
DURABILITY_TRANSIENT_LOCAL, DURABILITY_VOLATILE = 1, 2
HISTORY_KEEP_LAST, HISTORY_KEEP_ALL = 1, 2
LIVELINESS_AUTOMATIC = 1
DURATION_INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as (sec, nsec)


@dataclass(frozen=True)
class Qos:
    """An endpoint's QoS after rmw_zenoh's ``best_available_qos`` (no SYSTEM_DEFAULT values left)."""

    reliability: int = RELIABILITY_RELIABLE
    durability: int = DURABILITY_VOLATILE
    history: int = HISTORY_KEEP_LAST
    depth: int = 10
    deadline: tuple[int, int] = DURATION_INFINITE
    lifespan: tuple[int, int] = DURATION_INFINITE
    liveliness: int = LIVELINESS_AUTOMATIC
    liveliness_lease: tuple[int, int] = DURATION_INFINITE


#: rmw_zenoh's default profile (qos.cpp): fields equal to it are left empty in the token.
RMW_ZENOH_DEFAULT_QOS = Qos(depth=42)
#: rclcpp's ``QoS(KeepLast(10))``, taken for the TurtleBot3 node's ``cmd_vel`` and ``odom`` (not checked on one).
DEFAULT_QOS = Qos()


def qos_to_keyexpr(qos: Qos) -> str:
    """rmw_zenoh's compact QoS chunk, e.g. ``"::,10:,:,:,,"`` for KEEP_LAST 10 and defaults otherwise."""
    d = RMW_ZENOH_DEFAULT_QOS

    def f(value, default) -> str:
        return "" if value == default else str(value)

    return (
        f"{f(qos.reliability, d.reliability)}:{f(qos.durability, d.durability)}:"
        f"{f(qos.history, d.history)},{f(qos.depth, d.depth)}:"
        f"{f(qos.deadline[0], d.deadline[0])},{f(qos.deadline[1], d.deadline[1])}:"
        f"{f(qos.lifespan[0], d.lifespan[0])},{f(qos.lifespan[1], d.lifespan[1])}:"
        f"{f(qos.liveliness, d.liveliness)},{f(qos.liveliness_lease[0], d.liveliness_lease[0])},"
        f"{f(qos.liveliness_lease[1], d.liveliness_lease[1])}"
    )


# ---------------------------------------------------------------------------------------------
# Liveliness tokens and GIDs
# ---------------------------------------------------------------------------------------------


def node_token(domain_id: int, zid: str, node_id: int, namespace: str, node_name: str, enclave: str = "/") -> str:
    """``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node name>`` (mangled)."""
    ns = normalize_namespace(namespace)
    return "/".join(
        [ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(node_id), ENTITY_NODE, mangle(enclave), mangle(ns),
         mangle(validate_node_name(node_name))]
    )  # fmt: skip


def endpoint_token(
    kind: str,
    domain_id: int,
    zid: str,
    node_id: int,
    entity_id: int,
    namespace: str,
    node_name: str,
    fq_topic: str,
    ros_type: str,
    qos: Qos = DEFAULT_QOS,
    enclave: str = "/",
) -> str:
    """A publisher's (``MP``) or subscription's (``MS``) token: the node's chunks, then the mangled
    fully qualified topic, the DDS type name, the type hash and the QoS chunk."""
    if kind not in (ENTITY_PUBLISHER, ENTITY_SUBSCRIPTION, ENTITY_SERVICE, ENTITY_CLIENT):
        raise TokenError(f"entity kind {kind!r}: expected MP, MS, SS or SC")
    ns = normalize_namespace(namespace)
    return "/".join(
        [ADMIN_SPACE, str(int(domain_id)), zid, str(node_id), str(entity_id), kind, mangle(enclave), mangle(ns),
         mangle(validate_node_name(node_name)), mangle(fq_topic), dds_type_name(ros_type), type_hash(ros_type),
         qos_to_keyexpr(qos)]
    )  # fmt: skip


def gid_of(token_keyexpr: str) -> bytes:
    """The entity's GID as rmw_zenoh computes it: XXH3-128 of the token, low 64 bits then high, little-endian."""
    import xxhash

    h = xxhash.xxh3_128_intdigest(token_keyexpr.encode())
    return struct.pack("<QQ", h & 0xFFFFFFFFFFFFFFFF, h >> 64)


@dataclass(frozen=True)
class EntityToken:
    """A parsed liveliness token (what a ROS 2 graph cache learns from it)."""

    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    dds_type: str | None = None
    type_hash: str | None = None
    qos: str | None = None


def parse_token(keyexpr: str) -> EntityToken:
    """Parse an rmw_zenoh liveliness token as ``Entity::make(keyexpr)`` does (raises TokenError)."""
    parts = keyexpr.split("/")
    if len(parts) < 9 or any(not p for p in parts):
        raise TokenError(f"{keyexpr!r}: expected at least 9 non-empty chunks")
    if parts[0] != ADMIN_SPACE:
        raise TokenError(f"{keyexpr!r}: not under {ADMIN_SPACE}")
    if parts[5] not in ENTITY_KINDS:
        raise TokenError(f"{keyexpr!r}: unknown entity kind {parts[5]!r}")
    try:
        domain = int(parts[1])
    except ValueError:
        raise TokenError(f"{keyexpr!r}: domain {parts[1]!r} is not a number") from None
    fields = dict(
        domain_id=domain, zid=parts[2], node_id=parts[3], entity_id=parts[4], kind=parts[5],
        enclave=demangle(parts[6]), namespace=demangle(parts[7]), node_name=demangle(parts[8]),
    )  # fmt: skip
    if parts[5] != ENTITY_NODE:
        if len(parts) < 13:
            raise TokenError(f"{keyexpr!r}: an endpoint token needs 13 chunks")
        fields.update(topic=demangle(parts[9]), dds_type=parts[10], type_hash=parts[11], qos=parts[12])
    return EntityToken(**fields)


# ---------------------------------------------------------------------------------------------
# Per-sample attachment
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to every sample: the publisher's sequence number (from 1), the source
    timestamp (ns since the UNIX epoch) and the publisher's 16-byte GID."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        """33 bytes: int64 LE, int64 LE, 0x10 (LEB128 length of the GID array), 16 GID bytes."""
        if len(self.gid) != GID_SIZE:
            raise AttachmentError(f"GID of {len(self.gid)} bytes, expected {GID_SIZE}")
        return struct.pack("<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE) + bytes(self.gid)

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        if len(data) != ATTACHMENT_SIZE:
            raise AttachmentError(f"attachment of {len(data)} bytes, expected {ATTACHMENT_SIZE}")
        seq, ts, n = struct.unpack_from("<qqB", data)
        if n != GID_SIZE:
            raise AttachmentError(f"attachment GID length {n}, expected {GID_SIZE}")
        return cls(seq, ts, bytes(data[17:]))
