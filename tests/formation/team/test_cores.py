"""The cores: one ControlStep shape from the follower and the leader, in every state they can be in."""

from __future__ import annotations

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.messages import NO_PATH, NO_STATE, SensorSample, SharedState
from formation.team import ControlStep, FollowerCore, LeaderCore, PlantCore


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=1.0)


def _shape(step: ControlStep) -> None:
    assert isinstance(step, ControlStep)
    for name in ("u", "S", "rho", "e"):
        assert np.shape(getattr(step, name)) == (2,), name


def test_both_cores_return_a_control_step_before_any_sample(s):
    for core in (FollowerCore(s, 1), LeaderCore(s)):
        out = core.step(0)
        _shape(out)
        assert out.law is None and out.share.hops == NO_STATE
        assert np.array_equal(out.command.tau, np.zeros(2)) and out.ages_s == {}


def test_the_leader_step_carries_its_u_in_the_share_and_no_law(s):
    plant = PlantCore(s)
    leader = LeaderCore(s)
    assert leader.hears == ()
    leader.receive_sensor(plant.sample(s.leader.id))
    out = leader.step(0)
    _shape(out)
    assert out.law is None and out.share.hops == 0
    assert np.array_equal(out.share.u, out.u) and np.any(out.u != 0)
    assert np.array_equal(out.S, np.zeros(2)) and np.array_equal(out.rho, np.zeros(2))


def test_a_follower_step_with_its_inputs_runs_the_law_and_reports_it(s):
    plant = PlantCore(s)
    f = FollowerCore(s, 1)  # hears only the leader
    leader = LeaderCore(s)
    for r, c in ((1, f), (s.leader.id, leader)):
        c.receive_sensor(plant.sample(r))
    f.receive_share(leader.step(0).share)
    out = f.step(10)
    _shape(out)
    assert out.law is not None
    assert np.array_equal(out.u, out.law.u) and np.array_equal(out.S, out.law.S)
    assert np.array_equal(out.rho, out.law.rho)
    assert out.S is not out.law.S  # a copy: a later step of the law cannot change a recorded one
    assert set(out.ages_s) == {s.leader.id} and out.ages_s[s.leader.id] == pytest.approx(0.01)
    assert out.share.hops == 1 and np.array_equal(out.share.S, out.law.S)


def test_a_follower_without_a_path_brakes_with_zero_law_fields(s):
    plant = PlantCore(s)
    f = FollowerCore(s, 1)
    f.receive_sensor(plant.sample(1))
    first = f.step(0)  # no share yet: it brakes, but announces its graph distance once
    _shape(first)
    assert first.law is None and first.share.hops == s.graph.hops_from_leader()[1]
    z = np.zeros(2)
    f.receive_share(SharedState(s.leader.id, 0, 0.0, z, z, z, z, NO_PATH))  # the leader says: no path
    out = f.step(10)
    assert out.law is None and out.share.hops == NO_PATH
    assert np.array_equal(out.S, z) and np.array_equal(out.rho, z)
    assert f.waiting_steps == 2  # never started: waiting, not stopped


def test_a_follower_keeps_the_newest_share_and_counts_one_overtaken(s):
    f = FollowerCore(s, 1)
    z = np.zeros(2)
    lead = s.leader.id
    f.receive_sensor(SensorSample(1, 20, 0.02, np.array([0.1, 0.4, 0.0, 0.0, 0.0])))
    f.receive_share(SharedState(lead, 10, 0.01, z, z, z, z, 0))
    f.step(20)
    f.receive_share(SharedState(lead, 0, 0.0, z, z, z, z, 0))  # an older one, arriving late
    out = f.step(30)
    assert f.out_of_order == 1 and out.ages_s[lead] == pytest.approx(0.02)  # the newer one is used
    d = f.diagnostics()
    assert d["out_of_order"] == 1 and set(d["stale_used"]) == {str(lead)}
