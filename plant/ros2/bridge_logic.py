"""The ROS 2 bridge's team-side rules, as pure objects (no Zenoh, no clock of their own: every call
takes the wall time it applies to, in s since the Unix epoch).

- :func:`stamp`: a measurement instant -> the sample's ``(step, t_s)`` (wire contract v2: ``t_s`` the
  true instant relative to ``t0_wall_s``, ``step = floor(t_s * physics_hz)``);
- :class:`SampleGate`: which odometry samples become ``sensor`` messages (after the start, before the
  end, newer than the last, at most one per sensor period);
- :class:`CommandHold`: a robot's newest velocity command (zero-order hold, older ones ignored, torque
  commands refused) and whether it is stale;
- :class:`OdomWatch`: whether a robot's odometry stopped;
- :class:`BrakeLatch`: the run-level reason to brake (stop, team loss, end, signal), latched for good;
- :class:`LatencyMatch`: which published sample a command answers (for the loop-latency figures).
"""

from __future__ import annotations

import math
from collections import Counter, OrderedDict
from dataclasses import dataclass

from formation.net.wire_checks import step_at

#: what :meth:`CommandHold.offer` says about a command
APPLIED, OLDER, TORQUE_REFUSED = "applied", "older", "torque_refused"


def stamp(measured_wall_s: float, t0_wall_s: float, physics_hz: int) -> tuple[int, float] | None:
    """``(step, t_s)`` of a sample measured at ``measured_wall_s``; None before the start instant."""
    t_s = measured_wall_s - t0_wall_s
    if not math.isfinite(t_s) or t_s < 0.0:
        return None
    return step_at(t_s, physics_hz), t_s


class SampleGate:
    """Decides which odometry samples of one robot go out as ``sensor`` messages.

    A sample goes out when it was measured in ``[t0, end)``, is newer than the last one sent, and falls
    in a later sensor period (``floor(t_s * sensor_hz)``) than the last one sent: odometry faster than
    ``sensor_hz`` is thinned to that rate, slower odometry goes out as it comes."""

    def __init__(self, physics_hz: int, sensor_hz: int, end_step: int):
        self.physics_hz = physics_hz
        self.sensor_hz = sensor_hz
        self.end_step = end_step
        self.last_t_s: float | None = None
        self.last_bin = -1
        self.counters: Counter[str] = Counter()

    def admit(self, measured_wall_s: float, t0_wall_s: float) -> tuple[int, float] | None:
        """``(step, t_s)`` to publish, or None (the reason is counted)."""
        stamped = stamp(measured_wall_s, t0_wall_s, self.physics_hz)
        if stamped is None:
            self.counters["before_start"] += 1
            return None
        step, t_s = stamped
        if step >= self.end_step:
            self.counters["after_end"] += 1
            return None
        if self.last_t_s is not None and t_s <= self.last_t_s:
            self.counters["not_newer"] += 1
            return None
        period_bin = math.floor(t_s * self.sensor_hz)
        if period_bin <= self.last_bin:
            self.counters["thinned"] += 1
            return None
        self.last_t_s, self.last_bin = t_s, period_bin
        return step, t_s


@dataclass
class VelocitySetpoint:
    v_mps: float
    omega_radps: float
    step: int  # the control tick it was made at
    t_s: float  # step / physics_hz


class CommandHold:
    """One robot's newest velocity command, held until a newer one (by step) or until it is stale.

    ``timeout_s``: a command whose tick (``t0 + t_s``) lies more than this in the past is stale: the
    robot brakes (the contract's watchdog, ``[plant] command_timeout_ms``)."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.current: VelocitySetpoint | None = None
        self.counters: Counter[str] = Counter()
        self._was_stale = True  # no command yet: at rest, not a trip

    def offer(self, fields: dict) -> str:
        """Take a validated ``cmd`` message's fields; returns APPLIED, OLDER or TORQUE_REFUSED."""
        if fields["mode"] != "velocity":
            self.counters["torque_refused"] += 1
            return TORQUE_REFUSED
        if self.current is not None and fields["step"] <= self.current.step:
            self.counters["older"] += 1
            return OLDER
        v, omega = float(fields["v_mps"]), float(fields["omega_radps"])
        self.current = VelocitySetpoint(v, omega, fields["step"], fields["t_s"])
        self.counters["applied"] += 1
        return APPLIED

    def age_s(self, now_wall_s: float, t0_wall_s: float) -> float | None:
        return None if self.current is None else now_wall_s - (t0_wall_s + self.current.t_s)

    def setpoint(self, now_wall_s: float, t0_wall_s: float) -> tuple[float, float] | None:
        """The (v, omega) to send now, or None: brake (no command yet, or the newest is stale).

        Counts ``watchdog_trips``: each time a robot that had a fresh command loses it."""
        age = self.age_s(now_wall_s, t0_wall_s)
        stale = age is None or age > self.timeout_s
        if stale and not self._was_stale:
            self.counters["watchdog_trips"] += 1
        self._was_stale = stale
        if stale:
            return None
        return self.current.v_mps, self.current.omega_radps

    def is_stale_on_arrival(self, fields: dict, now_wall_s: float, t0_wall_s: float) -> bool:
        """A command already older than the timeout when it arrives (counted as ``commands_stale``)."""
        return now_wall_s - (t0_wall_s + fields["t_s"]) > self.timeout_s


class OdomWatch:
    """Whether one robot's odometry stopped: no sample received for ``timeout_s`` (wall time of arrival).

    ``update(now)`` returns "silent" on the transition to silence, "back" when samples return, else None."""

    def __init__(self, timeout_s: float, since_wall_s: float):
        self.timeout_s = timeout_s
        self.last_arrival_s = since_wall_s  # the run's start: a robot that never sends goes silent too
        self.silent = False
        self.silences = 0

    def arrived(self, now_wall_s: float) -> None:
        self.last_arrival_s = max(self.last_arrival_s, now_wall_s)

    def update(self, now_wall_s: float) -> str | None:
        silent = now_wall_s - self.last_arrival_s > self.timeout_s
        if silent == self.silent:
            return None
        self.silent = silent
        if silent:
            self.silences += 1
            return "silent"
        return "back"


class BrakeLatch:
    """The first reason to bring every robot to rest for the rest of the run (never released)."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.since_wall_s: float | None = None

    def trip(self, reason: str, now_wall_s: float) -> bool:
        """Latch ``reason`` (True the first time; later reasons are ignored)."""
        if self.reason is not None:
            return False
        self.reason, self.since_wall_s = reason, now_wall_s
        return True

    @property
    def tripped(self) -> bool:
        return self.reason is not None


class LatencyMatch:
    """Published samples of one robot, to find which one a command answers.

    A controller runs tick ``K`` as soon as it holds a sample with ``step >= K`` (contract v2), so the
    command of tick ``K`` answers the first sample published with ``step >= K``, if that sample went out
    before the command arrived (otherwise the controller ran on its deadline, without it: no figure)."""

    def __init__(self, keep: int = 512):
        self.keep = keep
        self._sent: OrderedDict[int, tuple[float, float]] = OrderedDict()  # step -> (measured, published)

    def published(self, step: int, measured_wall_s: float, published_wall_s: float) -> None:
        self._sent[step] = (measured_wall_s, published_wall_s)
        while len(self._sent) > self.keep:
            self._sent.popitem(last=False)

    def answered(self, cmd_step: int, arrived_wall_s: float) -> tuple[float, float] | None:
        """``(measured, published)`` wall times of the sample the command of ``cmd_step`` answers."""
        for step, (measured, published) in self._sent.items():  # in publication order, steps increasing
            if step >= cmd_step:
                return (measured, published) if published <= arrived_wall_s else None
        return None
