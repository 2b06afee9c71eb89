"""Sensor samples and shares as a participant sees them, after the network's faults.

Both control cores (follower and leader) receive through this class: every message goes through
the participant's own :class:`~formation.faults.FaultInjector` on arrival and becomes visible when
it is due in simulated time. Of several copies of one sender's messages the newest is kept; one
delivered after a newer one is counted as out of order.
"""

from __future__ import annotations

from typing import Any

from ..faults import FaultInjector
from ..messages import NO_STATE, SensorSample, SharedState
from ..scenario import Scenario
from .common import SIZE_BYTES


class Receiver:
    """Sensor samples and shares as a participant sees them, after the network's faults."""

    def __init__(self, scenario: Scenario, robot: int):
        self.robot = robot
        self.physics_hz = scenario.rates.physics_hz
        self.injector = FaultInjector(scenario.network, scenario.seed)
        self.sample: SensorSample | None = None
        self.inputs: dict[int, SharedState] = {}
        self.out_of_order = 0  # delivered after a newer one from the same sender (kept the newer)
        self.events: list[dict[str, Any]] = []

    def receive_sensor(self, sample: SensorSample) -> None:
        self.injector.receive("sensor", self.robot, self.robot, sample.t_s, sample, SIZE_BYTES["sensor"])

    def receive_share(self, share: SharedState) -> None:
        # sent when it was made (``step``); its content may be older (``t_s``, the sample's instant)
        sent = share.step / self.physics_hz
        self.injector.receive("share", share.robot, self.robot, sent, share, SIZE_BYTES["share"])

    def deliver_for_step(self, step: int, deliver_until_s: float | None = None) -> float:
        """Deliver what is due at physics step ``step``; return its instant (s).

        ``deliver_until_s`` (wall clock): messages due by then are delivered too, when it is after the
        step's instant (a sample measured after the instant triggered the step: contract v2, the
        newest sample held); the step's own instant stays the one for ages and commands.
        """
        now = step / self.physics_hz
        self._deliver(now if deliver_until_s is None or deliver_until_s < now else deliver_until_s)
        return now

    def _deliver(self, now_s: float) -> None:
        for channel, sender, msg in self.injector.due(now_s):
            if channel == "sensor":
                if self.sample is None or msg.step > self.sample.step:
                    self.sample = msg
                else:
                    self.out_of_order += 1
            elif msg.hops != NO_STATE:
                held = self.inputs.get(sender)
                if held is None or msg.step > held.step:
                    self.inputs[sender] = msg
                else:
                    self.out_of_order += 1
