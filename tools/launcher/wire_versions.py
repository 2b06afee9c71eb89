"""The launcher's warning for a robot side that speaks version 1 of the wire contract.

Version 1 messages are accepted (docs/wire-contract.md, "Versions"): their bytes mean what version 2
means. What a version 1 robot side may lack is behaviour: it may not brake when the launcher
disappears, on ``stop`` or at the end of the duration. So the launcher looks at the first sensor
sample of every robot and, for each robot side (``plant``, ``plant/<ids>``) whose samples carry
``v = 1``, says so in one console line and records an event (``wire_v1``) for metrics.json.

Cost: a subscription to the sensor keys until every robot's first sample has been seen (the
launcher's watch loop then undeclares it, :meth:`RobotSideVersions.poll`); before that, each sample
of a robot already seen is dropped after one dictionary look-up.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterable
from typing import Any

import zenoh

from formation.net import wire, wire_checks
from formation.net.wire_schema import SCHEMA_VERSION

EVENT_KIND = "wire_v1"

log = logging.getLogger("formation.launcher")


def robot_of_sensor_key(key: str) -> int | None:
    """The id in ``.../robot/<id>/sensor`` (None for any other key)."""
    parts = wire_checks.key_suffix(key).split("/")
    if len(parts) != 3 or parts[0] != "robot" or parts[2] != "sensor":
        return None
    try:
        return int(parts[1])
    except ValueError:
        return None


class RobotSideVersions:
    """Which schema version each robot side sends, from the first sample of each robot.

    ``say`` prints one line; ``events`` collects one ``wire_v1`` event per robot side that sends
    version 1. Thread-safe: Zenoh's threads call :meth:`on_sample`, the launcher's thread the rest.
    A message that does not decode, or whose sender does not own the key, is ignored here (the
    processes of the team count such messages; the launcher is not one of their receivers).
    """

    def __init__(self, robot_ids: Iterable[int], say: Callable[[str], None]):
        self.pending = set(robot_ids)
        self.say = say
        self.versions: dict[str, int] = {}  # robot-side role -> version of its first sample
        self.events: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._subscriber: Any = None

    def on_sample(self, payload: bytes, key: str) -> None:
        robot = robot_of_sensor_key(key)
        if robot not in self.pending:
            return
        try:
            env, fields = wire.decode(payload, "sensor")
        except wire.WireError:
            return
        if not wire_checks.key_owner_ok(key, env.sender, None) or fields["robot"] != robot:
            return
        with self._lock:
            if robot not in self.pending:
                return
            self.pending.discard(robot)
            first = env.sender not in self.versions
            self.versions.setdefault(env.sender, env.version)
            if not first or env.version >= SCHEMA_VERSION:
                return
            text = (
                f"{env.sender} sends wire contract version {env.version} messages (this team speaks "
                f"{SCHEMA_VERSION}): they are accepted, but a version {env.version} robot side may not brake "
                "its robots when the launcher disappears, on stop or at the end (docs/wire-contract.md, Versions)"
            )
            self.events.append({"t_s": float(fields["t_s"]), "kind": EVENT_KIND, "role": env.sender,
                                "robot": robot, "version": env.version, "text": text})  # fmt: skip
        self.say(f"WARNING: {text}")

    @property
    def done(self) -> bool:
        """Every robot's first sample has been seen."""
        return not self.pending

    def watch(self, bus: Any) -> RobotSideVersions:
        """Subscribe ``bus``'s session to every robot's sensor key (raw samples: decoded here only
        until each robot's first one)."""
        root = bus.keys.root

        def on_sample(sample: Any) -> None:
            self.on_sample(sample.payload.to_bytes(), str(sample.key_expr))

        self._subscriber = bus.session.declare_subscriber(f"{root}/robot/*/sensor", on_sample)
        return self

    def poll(self) -> None:
        """From the launcher's loop: undeclare the subscription once every robot has been seen."""
        if self._subscriber is not None and self.done:
            sub, self._subscriber = self._subscriber, None
            try:
                sub.undeclare()
            except zenoh.ZError as exc:  # a session already closing: nothing left to undeclare
                log.debug("launcher: undeclaring the wire-version subscriber failed: %s", exc)
