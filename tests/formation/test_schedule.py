"""The timetable: every instant once, in order, as the brute-force definition gives it."""

from __future__ import annotations

import dataclasses

import pytest

from formation import scenario as scenario_mod
from formation.schedule import Schedule


def brute_force(sched: Schedule) -> list[tuple[int, bool, int | None]]:
    out = []
    for step in range(sched.total_steps):
        sensor = step % sched.sensor_steps == 0
        tick = step // sched.control_steps if step % sched.control_steps == 0 else None
        if sensor or tick is not None:
            out.append((step, sensor, tick))
    return out


@pytest.mark.parametrize(
    "sched",
    [
        Schedule(1000, 10, 10, 1, 30),  # sample = tick (paper-100hz's pattern)
        Schedule(1000, 10, 4, 2, 25),  # samples between ticks, a share every 2nd tick
        Schedule(1000, 6, 4, 3, 7),  # neither divides the other
        Schedule(1000, 1, 1, 1, 5),
    ],
)
def test_instants_are_every_sample_and_tick_in_step_order(sched):
    got = [(i.step, i.sensor, i.tick) for i in sched.instants()]
    assert got == brute_force(sched)
    assert sum(i.sensor for i in sched.instants()) == sched.sensor_samples
    assert [i.tick for i in sched.instants() if i.control] == list(range(sched.ticks))
    assert all(sched.is_tick(i.step) == i.control for i in sched.instants())


def test_sensor_instants_from_any_step_and_control_ticks():
    sched = Schedule(1000, 10, 4, 2, 5)
    assert list(sched.sensor_instants()) == list(range(0, 50, 4))
    assert list(sched.sensor_instants(5)) == list(range(8, 50, 4))
    assert list(sched.sensor_instants(8)) == list(range(8, 50, 4))
    assert list(sched.control_ticks()) == [(k, 10 * k) for k in range(5)]
    assert sched.end_sensor_step == 52 and sched.sensor_samples == 13


def test_shares_and_the_share_a_tick_uses():
    sched = Schedule(1000, 10, 10, 2, 6)
    assert [sched.shares_at(k) for k in range(6)] == [True, False, True, False, True, False]
    # the last tick's shares reach nobody; tick 4 is the last share tick that a later tick uses
    assert [k for k in range(6) if sched.share_delivered(k)] == [0, 2, 4]
    assert [sched.expected_share_step(k) for k in range(6)] == [None, 0, 0, 20, 20, 40]
    assert Schedule(1000, 10, 10, 1, 3).share_delivered(2) is False


def test_of_a_scenario():
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0)
    sched = Schedule.of(s)
    assert (sched.physics_hz, sched.control_steps, sched.sensor_steps) == (1000, 10, 10)
    assert sched.ticks == 200 and sched.total_steps == 2000 and sched.samples_are_clock
    assert sched.ticks_per_second == 100 and sched.control_period_s == pytest.approx(0.01)
    slow = dataclasses.replace(s, rates=dataclasses.replace(s.rates, sensor_hz=50))
    assert not Schedule.of(slow).samples_are_clock
