"""When things happen in a run, in physics steps: the one timetable every participant follows.

Time is counted in physics steps (1/physics_hz s) from the start of the run. Control tick k is at
step k * control_steps; sensor samples every sensor_steps; shares are made at every
``share_every``-th control tick. A follower at tick k uses the latest share made at a tick < k
(shared data is one control period old at best), which is the information pattern of both the
in-process simulation and the networked lockstep run.

Loops ask the schedule instead of re-deriving it: :meth:`Schedule.instants` yields every instant
at which something happens (a sensor sample, a control tick or both), in step order;
:meth:`Schedule.sensor_instants` and :meth:`Schedule.control_ticks` yield one kind alone.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from .scenario import Rates, Scenario


@dataclass(frozen=True)
class Instant:
    """One instant of the timetable: physics step ``step``; ``sensor`` when a sample is taken then,
    ``tick`` the control tick's number when the controllers step then (None otherwise)."""

    step: int
    sensor: bool
    tick: int | None

    @property
    def control(self) -> bool:
        return self.tick is not None


@dataclass(frozen=True)
class Schedule:
    physics_hz: int
    control_steps: int
    sensor_steps: int
    share_every: int  # control ticks per share
    ticks: int  # control ticks in the run

    @classmethod
    def of(cls, scenario: Scenario) -> Schedule:
        return cls.of_rates(scenario.rates, scenario.control_ticks)

    @classmethod
    def of_rates(cls, r: Rates, ticks: int) -> Schedule:
        """The timetable of rates ``r`` over ``ticks`` control ticks (a robot side rebuilds it from a
        version 2 ``start``, whose rates rule)."""
        return cls(r.physics_hz, r.steps(r.control_hz), r.steps(r.sensor_hz), r.control_hz // r.share_hz, ticks)

    @property
    def total_steps(self) -> int:
        return self.ticks * self.control_steps

    @property
    def sensor_samples(self) -> int:
        """Samples at steps 0, sensor_steps, ... strictly before the end of the run."""
        return -(-self.total_steps // self.sensor_steps)

    @property
    def end_sensor_step(self) -> int:
        """The step after the last sensor sample's (where a sample-by-sample reader is done)."""
        return self.sensor_samples * self.sensor_steps

    @property
    def samples_are_clock(self) -> bool:
        """Whether a sample is taken at every control instant (then the samples mark the ticks)."""
        return self.control_steps % self.sensor_steps == 0

    @property
    def ticks_per_second(self) -> int:
        """Control ticks per simulated second."""
        return self.physics_hz // self.control_steps

    @property
    def control_period_s(self) -> float:
        return self.control_steps / self.physics_hz

    @property
    def sensor_period_s(self) -> float:
        return self.sensor_steps / self.physics_hz

    def tick_step(self, k: int) -> int:
        return k * self.control_steps

    def tick_of(self, step: int) -> int:
        """The control tick at or before ``step``."""
        return step // self.control_steps

    def is_tick(self, step: int) -> bool:
        """Whether ``step`` is a control instant."""
        return step % self.control_steps == 0

    def seconds(self, step: int) -> float:
        return step / self.physics_hz

    def latest_sensor_step(self, step: int) -> int:
        """Step of the newest sensor sample taken at or before ``step``."""
        return (step // self.sensor_steps) * self.sensor_steps

    def shares_at(self, k: int) -> bool:
        """Whether control tick ``k`` makes a share."""
        return k % self.share_every == 0

    def share_delivered(self, k: int) -> bool:
        """Whether the shares of tick ``k`` reach anyone: they are made and a later tick uses them."""
        return self.shares_at(k) and k < self.ticks - 1

    def expected_share_step(self, k: int) -> int | None:
        """Step of the share a follower uses at tick ``k`` (made at the latest share tick < k)."""
        if k == 0:
            return None
        return ((k - 1) // self.share_every) * self.share_every * self.control_steps

    # ------------------------------------------------------------ iterating
    def sensor_instants(self, start: int = 0) -> Iterator[int]:
        """Steps of the sensor samples at or after ``start``, before the end of the run."""
        first = -(-start // self.sensor_steps) * self.sensor_steps
        return iter(range(first, self.total_steps, self.sensor_steps))

    def control_ticks(self) -> Iterator[tuple[int, int]]:
        """(tick, step) of every control tick of the run."""
        return ((k, k * self.control_steps) for k in range(self.ticks))

    def instants(self) -> Iterator[Instant]:
        """Every instant at which a sample is taken or a tick happens, in step order (a sample and a
        tick at the same step are one instant: the sample first, then the tick)."""
        sensor = self.sensor_steps
        control = self.control_steps
        total = self.total_steps
        next_sensor = next_control = 0
        while True:
            step = min(next_sensor, next_control)
            if step >= total:
                return
            is_sensor = step == next_sensor
            tick = step // control if step == next_control else None
            if is_sensor:
                next_sensor += sensor
            if tick is not None:
                next_control += control
            yield Instant(step, is_sensor, tick)
