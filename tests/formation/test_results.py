"""RunRecord's storage: rows in preallocated arrays, the same arrays as stacking the rows."""

from __future__ import annotations

import numpy as np

from formation import scenario as scenario_mod
from formation.results import Rows, RunRecord
from formation.schedule import Schedule


def test_rows_grow_past_their_capacity_and_keep_every_row_in_order():
    rows = Rows((2, 3), capacity=2)
    want = [np.full((2, 3), k, dtype=float) for k in range(9)]
    for w in want:
        rows.append(w)
    assert len(rows) == 9 and len(rows.data) >= 9
    np.testing.assert_array_equal(rows.array(), np.stack(want))


def _fill(record: RunRecord, s, rng, samples: int) -> tuple[list, list]:
    n_r, n_f = len(s.robot_ids), len(s.followers)
    states, u = [], []
    for k in range(samples):
        st = rng.normal(size=(n_r, 5))
        record.add_ground_truth(k / 100, st)
        states.append(st)
        uk = [tuple(rng.normal(size=2)) for _ in range(n_f)]  # as ControlStep.u may be: tuples of floats
        record.add_control(k / 100, rng.normal(size=(n_r, 2)), uk, np.zeros((n_f, 2)), np.ones((n_f, 2)))
        u.append(uk)
    return states, u


def test_the_record_holds_the_rows_it_was_given_bit_for_bit():
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=0.5)
    rng = np.random.default_rng(3)
    record = RunRecord.empty(s)
    states, u = _fill(record, s, rng, Schedule.of(s).sensor_samples)
    assert record.so_far("states").shape == (len(states), len(s.robot_ids), 5)
    record.finish()
    assert record.states.tobytes() == np.asarray(states, dtype=float).tobytes()
    assert record.u.tobytes() == np.asarray(u, dtype=float).tobytes()
    assert record.t.tolist() == [k / 100 for k in range(len(states))]
    assert record.errors.shape == (len(states), len(s.followers), 2)


def test_a_record_with_more_rows_than_its_schedule_keeps_them_all():
    # a wall-clock monitor may file more instants than the schedule (e.g. held samples at the end)
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=0.05)
    record = RunRecord.empty(s)
    n = 3 * Schedule.of(s).sensor_samples
    states, _ = _fill(record, s, np.random.default_rng(4), n)
    record.finish()
    assert len(record.t) == n and np.array_equal(record.states, np.asarray(states))


def test_an_empty_record_finishes_with_empty_arrays_of_the_right_shape():
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=0.05)
    record = RunRecord.empty(s).finish()
    assert record.states.shape == (0, len(s.robot_ids), 5) and record.u.shape == (0, len(s.followers), 2)
