"""When things happen in a run, in physics steps: the one timetable every participant follows.

Time is counted in physics steps (1/physics_hz s) from the start of the run. Control tick k is at
step k * control_steps; sensor samples every sensor_steps; shares are made at every
``share_every``-th control tick. A follower at tick k uses the latest share made at a tick < k
(shared data is one control period old at best), which is the information pattern of both the
in-process simulation and the networked lockstep run.
"""

from __future__ import annotations

from dataclasses import dataclass

from .scenario import Scenario


@dataclass(frozen=True)
class Schedule:
    physics_hz: int
    control_steps: int
    sensor_steps: int
    share_every: int  # control ticks per share
    ticks: int  # control ticks in the run

    @classmethod
    def of(cls, scenario: Scenario) -> Schedule:
        r = scenario.rates
        return cls(
            r.physics_hz,
            r.steps(r.control_hz),
            r.steps(r.sensor_hz),
            r.control_hz // r.share_hz,
            scenario.control_ticks,
        )

    @property
    def total_steps(self) -> int:
        return self.ticks * self.control_steps

    @property
    def sensor_samples(self) -> int:
        """Samples at steps 0, sensor_steps, ... strictly before the end of the run."""
        return -(-self.total_steps // self.sensor_steps)

    def tick_step(self, k: int) -> int:
        return k * self.control_steps

    def seconds(self, step: int) -> float:
        return step / self.physics_hz

    def latest_sensor_step(self, step: int) -> int:
        """Step of the newest sensor sample taken at or before ``step``."""
        return (step // self.sensor_steps) * self.sensor_steps

    def shares_at(self, k: int) -> bool:
        """Whether control tick ``k`` makes a share."""
        return k % self.share_every == 0

    def expected_share_step(self, k: int) -> int | None:
        """Step of the share a follower uses at tick ``k`` (made at the latest share tick < k)."""
        if k == 0:
            return None
        return ((k - 1) // self.share_every) * self.share_every * self.control_steps
