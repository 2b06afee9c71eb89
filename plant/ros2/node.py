"""A ROS 2 "context" and its nodes over one Zenoh session, laid out as rmw_zenoh does (see :mod:`.rmw`).

This is layout only (keys, tokens, attachments, counters): payloads are bytes here; each user brings
its own CDR codec. Like rmw_zenoh (``rmw_context_impl_s.cpp``), one counter per context numbers the
nodes and their endpoints, a node's token carries its id twice, every endpoint declares its token
and a publisher attaches (sequence number from 1, source timestamp, GID) to every sample.
A received sample without a valid attachment is dropped and counted, as rmw_zenoh drops it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable

import zenoh

from . import rmw

log = logging.getLogger("formation.plant.ros2")

#: Called on a Zenoh thread with the CDR payload and the sample's attachment.
SampleHandler = Callable[[bytes, rmw.Attachment], None]


class Ros2Context:
    """The graph side of one Zenoh session: a ROS domain, the session's id and the entity counter."""

    def __init__(self, session: zenoh.Session, domain_id: int = 0, enclave: str = "/"):
        if not 0 <= int(domain_id) <= 232:
            raise ValueError(f"ROS domain {domain_id}: expected 0..232")
        self.session = session
        self.domain_id = int(domain_id)
        self.enclave = enclave
        self.zid = str(session.info.zid())
        self._next_id = 0
        self._lock = threading.Lock()

    def next_entity_id(self) -> int:
        with self._lock:
            n = self._next_id
            self._next_id += 1
            return n

    def create_node(self, name: str, namespace: str = "/") -> Ros2Node:
        return Ros2Node(self, name, namespace)


class Ros2Node:
    """A node: its ``NN`` token, its publishers and subscriptions."""

    def __init__(self, context: Ros2Context, name: str, namespace: str = "/"):
        self.context = context
        self.name = rmw.validate_node_name(name)
        self.namespace = rmw.normalize_namespace(namespace)
        self.node_id = context.next_entity_id()
        self.token_key = rmw.node_token(
            context.domain_id, context.zid, self.node_id, self.namespace, self.name, context.enclave
        )
        self._token = context.session.liveliness().declare_token(self.token_key)
        self._endpoints: list[Ros2Publisher | Ros2Subscription] = []

    def resolve(self, topic: str) -> str:
        return rmw.fully_qualified_name(self.namespace, topic)

    def _endpoint_token(self, kind: str, entity_id: int, fq: str, ros_type: str, qos: rmw.Qos) -> str:
        c = self.context
        return rmw.endpoint_token(
            kind, c.domain_id, c.zid, self.node_id, entity_id, self.namespace, self.name, fq, ros_type, qos, c.enclave
        )

    def create_publisher(self, topic: str, ros_type: str, qos: rmw.Qos = rmw.DEFAULT_QOS) -> Ros2Publisher:
        pub = Ros2Publisher(self, self.resolve(topic), ros_type, qos)
        self._endpoints.append(pub)
        return pub

    def create_subscription(
        self, topic: str, ros_type: str, handler: SampleHandler, qos: rmw.Qos = rmw.DEFAULT_QOS
    ) -> Ros2Subscription:
        sub = Ros2Subscription(self, self.resolve(topic), ros_type, handler, qos)
        self._endpoints.append(sub)
        return sub

    def close(self) -> None:
        """Undeclare the endpoints and then the node's token (a graph tool sees the node leave)."""
        for ep in reversed(self._endpoints):
            ep.close()
        self._endpoints.clear()
        _undeclare(self._token)


class Ros2Publisher:
    """A topic publisher: the ``MP`` token, and a put with rmw_zenoh's attachment per sample."""

    def __init__(self, node: Ros2Node, fq_topic: str, ros_type: str, qos: rmw.Qos):
        ctx = node.context
        self.topic = fq_topic
        self.ros_type = ros_type
        self.key = rmw.topic_key(ctx.domain_id, fq_topic, ros_type)
        self.token_key = node._endpoint_token(rmw.ENTITY_PUBLISHER, ctx.next_entity_id(), fq_topic, ros_type, qos)
        self.gid = rmw.gid_of(self.token_key)
        reliability = (
            zenoh.Reliability.RELIABLE if qos.reliability == rmw.RELIABILITY_RELIABLE else zenoh.Reliability.BEST_EFFORT
        )
        # rmw_zenoh: congestion control DROP unless RELIABLE + KEEP_ALL; no Encoding is set.
        self._pub = ctx.session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.DROP, reliability=reliability
        )
        self._token = ctx.session.liveliness().declare_token(self.token_key)
        self._lock = threading.Lock()
        self.sequence_number = 1
        self.published = 0

    def publish(self, payload: bytes, source_timestamp_ns: int | None = None) -> None:
        with self._lock:
            seq = self.sequence_number
            self.sequence_number += 1
        ts = time.time_ns() if source_timestamp_ns is None else source_timestamp_ns
        self._pub.put(payload, attachment=rmw.Attachment(seq, ts, self.gid).encode())
        self.published += 1

    def close(self) -> None:
        _undeclare(self._token)
        _undeclare(self._pub)


class Ros2Subscription:
    """A topic subscription: the ``MS`` token and a callback subscriber that never raises into Zenoh.

    ``counters``: ``received`` (handed to the handler), ``no_attachment`` / ``bad_attachment`` (dropped,
    as rmw_zenoh drops them), ``handler_errors`` (the handler raised: counted, logged once per kind).
    """

    def __init__(self, node: Ros2Node, fq_topic: str, ros_type: str, handler: SampleHandler, qos: rmw.Qos):
        ctx = node.context
        self.topic = fq_topic
        self.ros_type = ros_type
        self.key = rmw.topic_key(ctx.domain_id, fq_topic, ros_type)
        self.token_key = node._endpoint_token(rmw.ENTITY_SUBSCRIPTION, ctx.next_entity_id(), fq_topic, ros_type, qos)
        self.counters: Counter[str] = Counter()
        self._handler = handler
        self._logged: set[str] = set()
        self._sub = ctx.session.declare_subscriber(self.key, self._on_sample)
        self._token = ctx.session.liveliness().declare_token(self.token_key)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            if sample.attachment is None:
                self.counters["no_attachment"] += 1
                return
            try:
                att = rmw.Attachment.decode(sample.attachment.to_bytes())
            except rmw.AttachmentError:
                self.counters["bad_attachment"] += 1
                return
            self.counters["received"] += 1
            self._handler(sample.payload.to_bytes(), att)
        except Exception as exc:  # untrusted input must never kill the Zenoh callback thread
            self.counters["handler_errors"] += 1
            kind = type(exc).__name__
            if kind not in self._logged:
                self._logged.add(kind)
                log.warning("%s: handler error %s: %s (further ones only counted)", self.topic, kind, exc)

    def close(self) -> None:
        _undeclare(self._token)
        _undeclare(self._sub)


def _undeclare(entity) -> None:
    try:
        entity.undeclare()
    except zenoh.ZError as exc:  # already undeclared, or the session is closing: nothing left to undo
        log.debug("undeclaring %s failed: %s", type(entity).__name__, exc)
