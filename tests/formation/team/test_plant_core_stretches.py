"""PlantCore integrates quiet stretches (nothing but physics can happen) in one go: the same bits and
the same watchdog trips as one physics step at a time."""

from __future__ import annotations

import numpy as np

from formation import scenario as scenario_mod
from formation.messages import WheelCommand
from formation.team import PlantCore


def _commanded_plant() -> PlantCore:
    s = scenario_mod.load("paper-100hz")
    plant = PlantCore(s)
    for k, r in enumerate(plant.robots):
        plant.receive_command(WheelCommand(r, 0, 0.0, np.array([1e-4 * (k + 1), -5e-5 * k])))
    return plant


def test_one_long_advance_equals_single_steps_through_a_watchdog_trip_and_a_disturbance_refill():
    by_stretch, by_step, no_stretch = _commanded_plant(), _commanded_plant(), _commanded_plant()
    no_stretch._quiet = lambda: False  # every step through the general path
    n = 1500  # past the watchdog's timeout (commands stop at step 0) and past one disturbance block
    by_stretch.advance(n)
    for _ in range(n):
        by_step.advance(1)
        no_stretch.advance(1)
    assert by_stretch.watchdog_trips == by_step.watchdog_trips == no_stretch.watchdog_trips
    assert sum(by_stretch.watchdog_trips.values()) == len(by_stretch.robots)  # the trips did happen
    assert by_stretch.events == by_step.events == no_stretch.events
    np.testing.assert_array_equal(by_stretch.states, by_step.states)
    np.testing.assert_array_equal(by_stretch.states, no_stretch.states)
