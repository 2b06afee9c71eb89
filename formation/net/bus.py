"""The project's Zenoh conventions: key expressions, session configuration, validated subscriptions.

Every key lives under ``formation/<namespace>/`` so two runs (or two teams) never see each other.
The embedded default configuration needs no router: each process is a peer that listens on
``tcp/127.0.0.1:0`` (peers do not route for other peers, so every peer must listen for gossip to
build direct links) and connects to whatever ``--connect`` names. Multicast scouting is off, so
nothing leaves the machine unless the user's configuration says so.
"""

from __future__ import annotations

import json
import logging
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from . import wire
from .admission import Admission, Rejections
from .wire_schema import Reason

log = logging.getLogger("formation.net.bus")

# What a valid message can weigh (bytes): the hot types are a few hundred, a start lists the roles,
# a diag carries counters and recent events. Anything larger is refused before decoding.
MAX_BYTES = {"sensor": 2048, "cmd": 2048, "share": 2048, "clock": 1024, "start": 65536, "stop": 4096}
DEFAULT_MAX_BYTES = 1 << 20
# Every message is a msgpack map: fixmap (0x80-0x8f), map 16 (0xde) or map 32 (0xdf)
MAP_FIRST_BYTES = frozenset([*range(0x80, 0x90), 0xDE, 0xDF])


def _garbage_detail(payload: bytes, expect: str, limit: int) -> str:
    if not payload:
        return "empty payload"
    if len(payload) > limit:
        return f"{len(payload)} bytes, more than any valid {expect} ({limit})"
    return f"not a msgpack map (first byte 0x{payload[0]:02x})"


class Keys:
    """Key expressions of one run namespace (see docs/wire-contract.md)."""

    def __init__(self, namespace: str):
        if not namespace or any(c in namespace for c in "/*$?#"):
            raise ValueError(f"namespace {namespace!r} must be a non-empty key chunk without / * $ ? #")
        self.root = f"formation/{namespace}"

    def sensor(self, robot: int | str) -> str:
        return f"{self.root}/robot/{robot}/sensor"

    def cmd(self, robot: int | str) -> str:
        return f"{self.root}/robot/{robot}/cmd"

    def share(self, robot: int | str) -> str:
        return f"{self.root}/robot/{robot}/share"

    def diag(self, role: str) -> str:
        return f"{self.root}/diag/{role}"

    @property
    def clock(self) -> str:
        return f"{self.root}/clock"

    @property
    def start(self) -> str:
        return f"{self.root}/ctl/start"

    @property
    def stop(self) -> str:
        return f"{self.root}/ctl/stop"

    def alive(self, role: str) -> str:
        return f"{self.root}/alive/{role}"

    @property
    def alive_all(self) -> str:
        return f"{self.root}/alive/**"

    def role_of(self, alive_key: str) -> str:
        return alive_key[len(self.root) + len("/alive/") :]


def make_config(
    listen: Iterable[str] = (), connect: Iterable[str] = (), config_file: Path | None = None
) -> zenoh.Config:
    """Session configuration: the user's JSON5 file if given, else the loopback peer default."""
    if config_file is not None:
        return zenoh.Config.from_file(str(config_file))
    listen = list(listen) or ["tcp/127.0.0.1:0"]
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


class Bus:
    """One process's session: typed publishers, validated subscriptions, readiness tokens.

    Subscription handlers run on Zenoh's threads; they receive ``(envelope, fields)`` of messages
    that passed validation and admission. Rejected messages are counted per reason and sender
    (``rejections``) and logged rate-limited (:class:`~formation.net.admission.Rejections`), never
    raised. A context manager: ``with Bus(...) as bus:``
    closes the session on every exit.
    """

    def __init__(self, role: str, namespace: str, config: zenoh.Config):
        self.role = role
        self.keys = Keys(namespace)
        zenoh.init_log_from_env_or("error")
        self.session = zenoh.open(config)
        self._seq: Counter[str] = Counter()
        self.rejections = Rejections(role)
        self.admission: Admission | None = None  # the run's plausibility checks (set by the shell)
        self._subscribers: list[Any] = []
        self._token = None
        self._closed = False

    # ------------------------------------------------------------ publishing
    def publisher(
        self, key: str, realtime: bool = True, sender: str | None = None
    ) -> Callable[[str, dict[str, Any]], None]:
        """A function ``send(msg_type, fields)`` putting validated-shape messages on ``key``.

        ``sender``: the role named in the envelope (default: this session's); a process hosting
        several agents sends each agent's messages under that agent's role.

        Real-time traffic (sensor, command, share, clock) uses priority REAL_TIME, express (no
        batching) and congestion control BLOCK: nothing is lost on a healthy link (losses are injected
        deliberately by the fault model; see docs/wire-contract.md for why not DROP).
        """
        if realtime:
            pub = self.session.declare_publisher(
                key,
                encoding=zenoh.Encoding(wire.ENCODING),
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
        else:
            pub = self.session.declare_publisher(
                key, encoding=zenoh.Encoding(wire.ENCODING), congestion_control=zenoh.CongestionControl.BLOCK
            )
        sender = sender or self.role

        def send(msg_type: str, fields: dict[str, Any]) -> None:
            self._seq[key] += 1
            pub.put(wire.encode(msg_type, sender, self._seq[key], fields))

        return send

    # ------------------------------------------------------------ subscribing
    def subscribe(self, key: str, expect: str, handler: Callable[[wire.Envelope, dict[str, Any]], None]) -> None:
        """Deliver every valid, admitted message of type ``expect`` on ``key`` to ``handler``
        (see :meth:`receiver`)."""
        receive = self.receiver(key, expect, handler)
        if "*" in key:  # a wildcard: the sample's own key is needed

            def on_sample(sample: zenoh.Sample) -> None:
                receive(sample.payload.to_bytes(), str(sample.key_expr))

        else:

            def on_sample(sample: zenoh.Sample) -> None:
                receive(sample.payload.to_bytes(), key)

        self._subscribers.append(self.session.declare_subscriber(key, on_sample))

    def receiver(
        self, key: str, expect: str, handler: Callable[[wire.Envelope, dict[str, Any]], None]
    ) -> Callable[[bytes, str], None]:
        """``receive(payload, key)``: what a subscription does with each sample, on Zenoh's thread.

        Cheapest refusal first: the size and the first byte (every message is a msgpack map), then
        decoding (:func:`formation.net.wire.decode`), then the run's plausibility checks
        (``admission``, when the process's shell attached one; without it only the ``robot`` field
        is checked against the key), then ``handler``. Every refusal is counted, none raised; the
        text of a refusal is only formatted when it is logged.
        """
        limit = MAX_BYTES.get(expect, DEFAULT_MAX_BYTES)
        count = self.rejections.count

        def receive(payload: bytes, k: str) -> None:
            if not payload or payload[0] not in MAP_FIRST_BYTES or len(payload) > limit:
                count(Reason.GARBAGE, None, lambda: f"{k}: {_garbage_detail(payload, expect, limit)}")
                return
            try:
                env, fields = wire.decode(payload, expect)
                admission = self.admission
                if admission is not None:
                    admission.check(k, expect, env, fields)
                else:
                    # a message about robot N travels on robot/N/...: anything else is rejected
                    robot = fields.get("robot")
                    if robot is not None and f"/robot/{robot}/" not in k:
                        raise wire.WireError(Reason.WRONG_ROBOT, f"message says robot {robot}", env.sender)
            except wire.WireError as exc:
                count(exc.reason, exc.sender, lambda e=exc: f"{k}: {e.detail}")
                return
            try:
                handler(env, fields)
            except Exception as exc:  # a handler bug must not kill Zenoh's thread: counted, logged
                log.debug("%s: handler of %s raised", self.role, k, exc_info=True)
                count(Reason.HANDLER_ERROR, env.sender, f"{k}: {type(exc).__name__}: {exc}")

        return receive

    def reject(self, reason: str, detail: str, sender: str | None = None) -> None:
        """Count (and, rate-limited, log) a message dropped as invalid by the process itself."""
        self.rejections.count(reason, sender, detail)

    @property
    def rejected(self) -> Counter[str]:
        """Rejections so far per reason (live: copy it with ``dict()``)."""
        return self.rejections.by_reason

    def rejected_by_sender(self) -> dict[str, dict[str, int]]:
        """Rejections so far per sender (``?``: not readable) and reason."""
        return self.rejections.senders()

    # ------------------------------------------------------------ readiness
    def declare_alive(self) -> None:
        """Liveliness token ``alive/<role>``: declared after every subscriber, so a peer that sees it
        also knows this process's subscriptions (declarations travel in order on one link)."""
        self._token = self.session.liveliness().declare_token(self.keys.alive(self.role))

    def declare_alive_as(self, role: str) -> None:
        """One more liveliness token, ``alive/<role>`` (a process hosting several agents declares one
        per agent, after their subscriptions); undeclared on close with the subscribers."""
        self._subscribers.append(self.session.liveliness().declare_token(self.keys.alive(role)))

    def watch_alive(self, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(role, alive)`` for every token of the namespace, present ones included."""

        def on_sample(sample: zenoh.Sample) -> None:
            on_change(self.keys.role_of(str(sample.key_expr)), sample.kind == zenoh.SampleKind.PUT)

        self._subscribers.append(
            self.session.liveliness().declare_subscriber(self.keys.alive_all, on_sample, history=True)
        )

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare and close the session (required: an open session hangs the exit). Idempotent."""
        if self._closed:
            return
        self._closed = True
        for what, decl in ([("token", self._token)] if self._token is not None else []) + [
            ("subscriber", s) for s in self._subscribers
        ]:
            try:
                decl.undeclare()
            except zenoh.ZError as exc:  # closing must always reach session.close(); the session ends it anyway
                log.debug("%s: undeclaring a %s failed: %s", self.role, what, exc)
        self._subscribers.clear()
        self._token = None
        self.session.close()
