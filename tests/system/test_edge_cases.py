"""Edge cases found in review: exact ages, velocity-mode watchdog, gaps in E(t), bad diagnostics."""

from __future__ import annotations

import dataclasses
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest

from formation import metrics
from formation import scenario as scenario_mod
from formation.messages import SensorSample, SharedState, WheelCommand
from formation.team import FollowerCore, PlantCore


def paper100(**kw):
    return scenario_mod.load("paper-100hz").with_overrides(**kw)


@pytest.mark.parametrize("now_step", [2490, 4490, 12490, 29990])
def test_an_input_exactly_max_age_old_is_used_whatever_the_absolute_time(now_step):
    s = paper100()
    hz = s.rates.physics_hz
    f = FollowerCore(s, 1)  # hears only the leader
    sent = now_step - int(s.agent.max_age_ms * hz / 1000)  # exactly max_age_ms before now
    z = np.zeros(2)
    f.receive_sensor(SensorSample(1, now_step, now_step / hz, np.array([0.1, 0.4, 0.0, 0.0, 0.0])))
    f.receive_share(SharedState(s.leader.id, sent, sent / hz, z, z, z, z, 0))
    out = f.step(now_step)
    assert out.law is not None, "a share exactly max_age_ms old must still be used"
    f2 = FollowerCore(s, 1)
    f2.receive_sensor(SensorSample(1, now_step, now_step / hz, np.array([0.1, 0.4, 0.0, 0.0, 0.0])))
    f2.receive_share(SharedState(s.leader.id, sent - 1, (sent - 1) / hz, z, z, z, z, 0))
    assert f2.step(now_step).law is None, "one physics step older than max_age_ms is too old"


def test_the_watchdog_brings_a_velocity_commanded_robot_to_rest():
    s = paper100()
    plant = PlantCore(s)
    plant.receive_command(WheelCommand(1, 0, 0.0, np.zeros(2), "velocity", (0.2, 0.0)))
    plant.advance(int(0.09 * s.rates.physics_hz))  # within the timeout: tracking 0.2 m/s
    row = plant.robots.index(1)
    assert plant.states[row, 3] > 0.15
    plant.advance(int(0.5 * s.rates.physics_hz))  # no command since: the watchdog trips
    assert plant.watchdog_trips[1] == 1
    assert abs(plant.states[row, 3]) < 0.05  # braked, not coasting at 0.2 m/s


def test_indices_use_the_real_instants_when_samples_are_missing():
    dt = 0.01
    t = np.arange(100) * dt
    E = np.ones(100)
    keep = np.r_[0:50, 60:100]  # ten instants lost
    full = metrics.indices(E, dt, t)
    gappy = metrics.indices(E[keep], dt, t[keep])
    naive = metrics.indices(E[keep], dt)  # as if the later samples were earlier
    # ITAE weighs by time: with the real instants the lost samples are just missing terms
    expected_itae = float(np.sum(t[keep]) * dt)
    assert gappy["integral"]["ITAE"] == pytest.approx(expected_itae)
    assert naive["integral"]["ITAE"] < gappy["integral"]["ITAE"] < full["integral"]["ITAE"]
    assert metrics.settling_time(np.r_[np.ones(5), np.zeros(5)], dt, 0.5, np.arange(10) * 0.02) == pytest.approx(0.1)


def test_a_well_formed_diag_with_a_bad_body_is_counted_not_raised():
    from formation.tools.monitor.monitor import Monitor

    rejected = Counter()
    bus = SimpleNamespace(
        keys=SimpleNamespace(root="formation/x"),
        subscribe=lambda *a: None,
        rejected=rejected,
        reject=lambda reason, detail: rejected.update([reason]),
    )
    shell = SimpleNamespace(
        scenario=paper100(),
        bus=bus,
        inbox=SimpleNamespace(handler=lambda kind: None),
        clock="wall",
        role="monitor",
        options=SimpleNamespace(out=None),  # no out dir: the record stays in memory
    )
    recorder = SimpleNamespace(
        log_event=lambda *a, **k: None,
        log_plant_timing=lambda *a: None,
        log_input_ages=lambda *a: None,
        log_links=lambda *a: None,
    )
    mon = Monitor(shell, recorder)
    for role, body in [
        ("agent/x", {}),
        ("plant", {"lateness_ms_p99": "late"}),
        ("agent/1", {"input_age_ms": {"6": {"p50": "a"}}}),
        ("leader", {"events": [{"text": "x", "t_s": "soon"}]}),
    ]:
        mon._on_diag(role, body)
    assert rejected["bad_diag"] == 4
    mon._on_diag("agent/1", {"input_age_ms": {"6": {"p50": 10.0}}, "links": {}})  # a good one still works
    assert rejected["bad_diag"] == 4


def test_announcing_the_graph_distance_happens_on_a_share_tick():
    base = paper100()
    s = dataclasses.replace(base, rates=dataclasses.replace(base.rates, share_hz=50))  # a share every 2nd tick
    f = FollowerCore(s, 2)
    hz, cs = s.rates.physics_hz, s.rates.steps(s.rates.control_hz)
    # no sample at tick 0 (lost), first sample at tick 1 (not a share tick), tick 2 shares
    f.receive_sensor(SensorSample(2, cs, cs / hz, np.array([-0.25, 0.5, 0.0, 0.0, 0.0])))
    f.step(0)
    f.step(cs)
    out = f.step(2 * cs)
    assert out.share.hops == s.graph.hops_from_leader()[2]  # the one optimistic share is the one sent
