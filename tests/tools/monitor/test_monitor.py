"""The monitor without Zenoh: arrivals assembled into ground-truth and control rows of a RunRecord."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.faults import link_name
from formation.net.inbox import Kind
from formation.options import ProcessOptions
from formation.results import RunRecord
from formation.tools.monitor.monitor import Monitor
from tests.fakes import FakeShell, arrival


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=0.02)  # two ticks


def _sensor(r, step, x):
    return arrival(Kind.SENSOR, {"robot": r, "step": step, "t_s": step / 1000, "state": [x, 0.5, 0.0, 0.0, 0.0]})


def _cmd(r, step):
    return arrival(
        Kind.CMD, {"robot": r, "step": step, "t_s": step / 1000, "mode": "torque", "tau": [r, -r], "u": [r, 0.0]}
    )


def _share(r, step):
    z = [0.0, 0.0]
    fields = {
        "robot": r,
        "step": step,
        "t_s": step / 1000,
        "z": z,
        "vel": z,
        "u": z,
        "S": [r, r],
        "rho": [0.5, r],
        "hops": 1,
    }
    return arrival(Kind.SHARE, fields)


def test_complete_instants_become_rows_and_the_record_is_written(s, tmp_path):
    shell = FakeShell(s, "monitor")
    mon = Monitor(shell)
    ids = s.robot_ids
    followers = [f.id for f in s.followers]
    mon._take([_sensor(r, 0, 0.1 * r) for r in ids[:-1]])  # one sample missing: no row yet
    assert len(mon.record.so_far("t")) == 0
    mon._take([_sensor(ids[-1], 0, 0.6), *(_sensor(r, 10, 0.2 * r) for r in ids)])
    assert mon.record.so_far("t").tolist() == [0.0, 0.01] and mon.complete
    mon._take([_cmd(r, 0) for r in ids])  # a share tick: waits for the followers' shares too
    assert mon.record.so_far("t_control").tolist() == []
    mon._take([_share(r, 0) for r in followers] + [_cmd(r, 10) for r in ids])
    assert mon.record.so_far("t_control").tolist() == [0.0]  # share_hz = control_hz: tick 1 waits for its shares too
    mon._take([_share(r, 10) for r in followers])
    assert mon.record.so_far("t_control").tolist() == [0.0, 0.01]
    m = mon.finish(tmp_path)
    assert m["samples"] == 2 and (tmp_path / "metrics.json").exists()
    rec = mon.record
    ref = RunRecord.empty(s)
    for t, states in zip(rec.t, rec.states):
        ref.add_ground_truth(t, states)
    np.testing.assert_array_equal(rec.errors, ref.finish().errors)
    np.testing.assert_array_equal(rec.torques[0][:, 0], np.array(ids, float))
    np.testing.assert_array_equal(rec.S[0][:, 0], np.array(followers, float))
    assert m["monitor"]["incomplete_samples"] == 0 and m["monitor"]["rejected"] == {}


def test_messages_for_an_instant_already_written_are_counted_not_kept(s):
    # The leader's share often arrives after the followers' commands and shares completed the row: it
    # used to be filed under its step for good, one entry per tick, and the monitor's memory grew.
    shell = FakeShell(s, "monitor")
    mon = Monitor(shell)
    ids, leader = s.robot_ids, s.leader.id
    followers = [f.id for f in s.followers]
    mon._take([_sensor(r, 0, 0.1 * r) for r in ids] + [_cmd(r, 0) for r in ids] + [_share(r, 0) for r in followers])
    assert mon.record.so_far("t_control").tolist() == [0.0] and mon.record.so_far("t").tolist() == [0.0]
    mon._take([_share(leader, 0), _cmd(1, 0), _sensor(2, 0, 9.0)])  # all three for written instants
    assert mon.late_messages == 3
    assert mon.shares == {} and mon.commands == {} and mon.samples == {}
    assert mon.record.so_far("states")[0, ids.index(2), 0] == pytest.approx(0.2)  # the written row is unchanged


def test_an_unknown_robot_or_a_step_outside_the_run_is_refused_by_admission(s):
    from formation.net import wire

    shell = FakeShell(s, "monitor")
    env = wire.Envelope("sensor", "plant", 1, 0.0)
    reasons = []
    for robot, step in ((42, 0), (1, 10**6)):
        fields = {"robot": robot, "step": step, "t_s": step / s.rates.physics_hz, "state": [0.0] * 5}
        with pytest.raises(wire.WireError) as info:
            shell.bus.admission.check(f"formation/test/robot/{robot}/sensor", "sensor", env, fields)
        reasons.append(info.value.reason)
    assert reasons == [wire.Reason.WRONG_ROBOT, wire.Reason.FUTURE_STEP]


def test_link_health_reads_each_graph_link_of_an_agents_diagnostics(s):
    logged = []
    recorder = SimpleNamespace(log_links=lambda t, health, latency, loss: logged.append((health, latency, loss)))
    mon = Monitor(FakeShell(s, "monitor"), recorder)
    robot = 2
    hears = tuple(s.follower(robot).hears)
    links = {link_name("share", j, robot): {"sent": 10, "delivered": 10, "delay_p50_ms": 1.0} for j in hears}
    links[link_name("share", hears[0], robot)] = {"sent": 10, "delivered": 0, "delay_p50_ms": 0.0}
    links[link_name("sensor", robot, robot)] = {"sent": 10, "delivered": 0}  # not a share link: ignored
    mon._link_health(robot, links, 0.5)
    ((health, latency, loss),) = logged
    assert set(health) == {(j, robot) for j in hears}
    assert health[(hears[0], robot)] == "lost" and loss[(hears[0], robot)] == 1.0
    assert all(health[(j, robot)] == "fresh" for j in hears[1:])
    mon._link_health(robot, links, 1.5)  # no new messages since: nothing lost in this period
    assert all(v == 0.0 for v in logged[-1][2].values())


def test_a_spooled_monitor_writes_the_same_results_as_one_in_ram(tmp_path):
    """With an out dir the record's rows are in files under OUT/.spool (flat memory in long runs);
    timeseries.npz and metrics.json are those of the record kept in RAM, and the spool is gone."""
    s = scenario_mod.load("paper-100hz").with_overrides(duration_s=0.5)
    ids, followers = s.robot_ids, [f.id for f in s.followers]
    rng = np.random.default_rng(3)
    arrivals = []
    for step in range(0, 500, 10):
        for r in ids:
            x = [float(v) for v in rng.normal(size=5)]
            arrivals.append(arrival(Kind.SENSOR, {"robot": r, "step": step, "t_s": step / 1000, "state": x}))
        arrivals += [_cmd(r, step) for r in ids] + [_share(r, step) for r in followers]
    results = {}
    for name, out in (("ram", None), ("spooled", tmp_path / "spooled")):
        shell = FakeShell(s, "monitor")
        if out is not None:
            shell.options = ProcessOptions(clock="lockstep", out=out)
        mon = Monitor(shell)
        assert (mon.spool is None) == (out is None)
        mon._take(arrivals)
        assert mon.complete
        if out is not None:
            assert any(mon.spool.iterdir())
        results[name] = mon.finish(tmp_path / name)
        if out is not None:
            assert not mon.record.states.flags.writeable  # a view of the file, not a copy
            assert not (out / ".spool").exists()
    assert results["spooled"] == results["ram"] and results["ram"]["samples"] == 50
    with np.load(tmp_path / "ram" / "timeseries.npz") as a, np.load(tmp_path / "spooled" / "timeseries.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
