"""A rogue peer for the system tests: it joins a run's mesh and sends every forgery of the threat model.

It knows only the wire contract (zenoh + msgpack through :func:`formation.net.wire.encode`, as an
attacker would write it). It follows the run's sensor samples to stamp its forgeries plausibly (a
command at the team's current tick, a sample far enough ahead to be impossible), sends them every
``period_s`` while the run lasts, and sends the forged starts as soon as it sees the team's
liveliness tokens (before the launcher's real start). It records which roles it heard directly:
peers do not route for each other, so hearing a role proves a direct link to it, and that the
forgeries reached it.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import zenoh

from formation.net import wire
from formation.scenario import Scenario

FUTURE_TICKS = 100  # a forged sample this many control periods ahead of the team: impossible anywhere


class Rogue:
    """A Zenoh session of its own (``config``) sending forgeries into ``namespace``."""

    def __init__(self, config: zenoh.Config, namespace: str, scenario: Scenario, clock: str, period_s: float = 0.02):
        self.root = f"formation/{namespace}"
        self.scenario = scenario
        self.clock = clock
        self.period_s = period_s
        rates = scenario.rates
        self.physics_hz = rates.physics_hz
        self.control_steps = rates.steps(rates.control_hz)
        self.newest_step = -1
        self.heard: set[str] = set()  # envelope senders of the messages it received
        self.alive: set[str] = set()
        self.sent: dict[str, int] = {}
        self.sent_during_run = 0  # forgeries sent after the first sample was seen
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.session = zenoh.open(config)
        self._subs = [
            self.session.declare_subscriber(f"{self.root}/robot/*/*", self._on_sample),
            self.session.liveliness().declare_subscriber(f"{self.root}/alive/**", self._on_alive, history=True),
        ]
        self._pubs: dict[str, Any] = {}
        self._thread = threading.Thread(target=self._loop, daemon=True)

    # ------------------------------------------------------------ what it hears
    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            env, fields = wire.decode_reference(sample.payload.to_bytes())
        except wire.WireError:
            return
        with self._lock:
            self.heard.add(env.sender)
            if env.type == "sensor":
                self.newest_step = max(self.newest_step, fields["step"])

    def _on_alive(self, sample: zenoh.Sample) -> None:
        role = str(sample.key_expr)[len(self.root) + len("/alive/") :]
        with self._lock:
            (self.alive.add if sample.kind == zenoh.SampleKind.PUT else self.alive.discard)(role)

    # ------------------------------------------------------------ what it says
    def _put(self, name: str, suffix: str, msg_type: str, sender: str, fields: dict[str, Any]) -> None:
        pub = self._pubs.get(suffix)
        if pub is None:
            pub = self._pubs[suffix] = self.session.declare_publisher(
                f"{self.root}/{suffix}", congestion_control=zenoh.CongestionControl.BLOCK
            )
        self.sent[name] = self.sent.get(name, 0) + 1
        pub.put(wire.encode(msg_type, sender, self.sent[name], fields))

    def forgeries(self) -> list[tuple[str, str, str, str, dict[str, Any]]]:
        """(name, key suffix, type, sender, fields) of every forgery, stamped from what it heard."""
        s = self.scenario
        cs, hz = self.control_steps, self.physics_hz
        tick = max(0, self.newest_step // cs * cs)
        future = tick + FUTURE_TICKS * cs
        leader = s.leader.id
        first = s.followers[0].id
        z = [0.0, 0.0]

        def share(robot: int, step: int) -> dict[str, Any]:
            return {"robot": robot, "step": step, "t_s": step / hz, "z": [5.0, -5.0], "vel": z, "u": z, "S": z,
                    "rho": z, "hops": 0}  # fmt: skip

        roles = ["plant", "leader", *(f"agent/{f.id}" for f in s.followers), "monitor", "launcher"]
        return [
            ("cmd for robot 3 from agent 2", "robot/3/cmd", "cmd", "agent/2",
             {"robot": 3, "step": tick, "t_s": tick / hz, "mode": "torque", "tau": [1.0, -1.0]}),
            ("share on the leader's key from agent 2", f"robot/{leader}/share", "share", "agent/2",
             share(leader, tick)),
            (f"share of robot {first} claiming agent/3", f"robot/{first}/share", "share", "agent/3",
             share(first, tick)),
            ("sensor of robot 3 from the future", "robot/3/sensor", "sensor", "plant",
             {"robot": 3, "step": future, "t_s": future / hz, "state": [9.0, 9.0, 0.0, 0.0, 0.0]}),
            ("stop from agent 2", "ctl/stop", "stop", "agent/2", {"reason": "forged"}),
            *self.forged_starts(roles),
        ]  # fmt: skip

    def forged_starts(self, roles: list[str]) -> list[tuple[str, str, str, str, dict[str, Any]]]:
        now = time.time()
        r = self.scenario.rates  # complete version 2 starts: refused for their roles and t0 alone
        v2 = {
            "duration_s": float(self.scenario.duration_s),
            "physics_hz": r.physics_hz,
            "sensor_hz": r.sensor_hz,
            "control_hz": r.control_hz,
        }
        return [
            ("start with no roles", "ctl/start", "start", "launcher",
             {"t0_wall_s": now, "clock": self.clock, "roles": [], **v2}),
            ("start 25 s in the past", "ctl/start", "start", "launcher",
             {"t0_wall_s": now - 25.0, "clock": self.clock, "roles": roles, **v2}),
        ]  # fmt: skip

    def extra(self, items: list[tuple[str, str, str, str, dict[str, Any]]]) -> None:
        """More forgeries, sent with the others every period (a callable's list is re-stamped each time)."""
        self._extra = items

    _extra: Any = ()

    def _loop(self) -> None:
        try:
            team = {"plant", "leader", *(f"agent/{f.id}" for f in self.scenario.followers)}
            starts_sent = False
            while not self._stop.is_set():
                with self._lock:
                    started = self.newest_step >= 0
                    everyone_up = team <= self.alive
                if not started and everyone_up and not starts_sent:  # before the launcher's start
                    roles = [*sorted(team), "monitor", "launcher"]
                    for item in self.forged_starts(roles):
                        self._put(*item)
                    starts_sent = True
                if started:
                    extra = self._extra() if callable(self._extra) else self._extra
                    for item in [*self.forgeries(), *extra]:
                        self._put(*item)
                        self.sent_during_run += 1
                self._stop.wait(self.period_s)
        except BaseException as exc:  # reported by the test
            self.errors.append(exc)

    def start(self) -> Rogue:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self.session.close()
