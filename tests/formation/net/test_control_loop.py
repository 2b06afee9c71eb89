"""The agent's loop without Zenoh: arrivals in, ControlSteps out, in the simulation's order."""

from __future__ import annotations

import numpy as np
import pytest

from formation import scenario as scenario_mod
from formation.errors import LockstepTimeout
from formation.net import wire
from formation.net.control_loop import ControlLoop
from formation.net.inbox import Kind
from formation.team import FollowerCore, LeaderCore, PlantCore
from tests.fakes import FakeShell, arrival

ROBOT = 1  # hears only the leader


@pytest.fixture(scope="module")
def s():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=0.06)


def _inputs(s):
    """Sensor samples of robot 1 at every tick and the leader's shares, as the plant and leader make them."""
    plant, leader = PlantCore(s), LeaderCore(s)
    samples, shares = [], []
    for k in range(s.control_ticks):
        step = k * 10
        plant.advance(step - plant.step)
        samples.append(plant.sample(ROBOT))
        leader.receive_sensor(plant.sample(s.leader.id))
        shares.append(leader.step(step))
    return samples, shares


class ScriptedInbox:
    """Hands out one batch of arrivals per drain, as the network would one tick after another."""

    def __init__(self, batches):
        self.batches = list(batches)

    def drain(self, timeout, want=1):
        return self.batches.pop(0) if self.batches else []


def test_lockstep_loop_publishes_what_the_core_computes_in_the_simulations_order(s):
    samples, shares = _inputs(s)
    shell = FakeShell(s, f"agent/{ROBOT}")
    loop = ControlLoop(shell, FollowerCore(s, ROBOT))
    lead = s.leader.id
    assert set(shell.bus.subscribed) == {shell.bus.keys.sensor(ROBOT), shell.bus.keys.share(lead)}
    # per tick: the leader's share of the tick arrives before this robot's sample of the tick (a fast
    # neighbour); the loop must still give the core only the shares made before the tick
    shell.inbox = ScriptedInbox(
        [
            arrival(Kind.SHARE, wire.share_fields(out.share, out.rho), sender=lead),
            arrival(Kind.SENSOR, wire.sensor_fields(sample), sender=ROBOT),
        ]
        for out, sample in zip(shares, samples)
    )
    loop.run_lockstep()
    ref = FollowerCore(s, ROBOT)
    cmds = shell.bus.of_type("cmd")
    assert [c["step"] for c in cmds] == [10 * k for k in range(s.control_ticks)]
    for k, sample in enumerate(samples):
        ref.receive_sensor(sample)
        if k > 0:
            ref.receive_share(shares[k - 1].share)
        out = ref.step(10 * k)
        assert cmds[k] == wire.command_fields(out.command, out.u), f"tick {k}"
    assert len(shell.bus.of_type("share")) == s.control_ticks  # share_hz = control_hz
    assert loop.ticks_done == s.control_ticks and shell.bus.rejected == {}


def test_lockstep_timeout_names_the_missing_share(s):
    samples, _ = _inputs(s)
    shell = FakeShell(s, f"agent/{ROBOT}", lockstep_timeout_s=0.05)
    loop = ControlLoop(shell, FollowerCore(s, ROBOT))
    for sample in samples[:2]:
        shell.inbox.put(Kind.SENSOR, None, wire.sensor_fields(sample), ROBOT)
    with pytest.raises(LockstepTimeout, match=rf"tick 1 .* share of robot {s.leader.id} from step 0"):
        loop.run_lockstep()
    assert loop.ticks_done == 1  # tick 0 needs no share


def test_arrivals_naming_another_robot_or_an_impossible_step_are_counted_not_used(s):
    samples, _ = _inputs(s)
    shell = FakeShell(s, f"agent/{ROBOT}")
    loop = ControlLoop(shell, FollowerCore(s, ROBOT))
    other = dict(wire.sensor_fields(samples[0]), robot=2)
    loop._take([arrival(Kind.SENSOR, other, sender=ROBOT)], feed=True)
    assert loop.wrong_sender == 1 and loop.newest_sample_step == -1
    # a step beyond the schedule is refused before the inbox, by the bus's admission (counted there)
    future = dict(wire.sensor_fields(samples[0]), step=10**6, t_s=10**6 / s.rates.physics_hz)
    env = wire.Envelope("sensor", "plant", 1, 0.0)
    with pytest.raises(wire.WireError) as info:
        shell.bus.admission.check(f"formation/test/robot/{ROBOT}/sensor", "sensor", env, future)
    assert info.value.reason == wire.Reason.FUTURE_STEP and info.value.sender == "plant"
    loop._take([arrival(Kind.SENSOR, wire.sensor_fields(samples[0]), sender=ROBOT)], feed=True)
    loop.core.step(0)  # delivers what was received
    assert loop.newest_sample_step == 0 and np.array_equal(loop.core.sample.state, samples[0].state)
    d = loop.diagnostics()
    assert d["wrong_sender"] == 1 and d["rejected"] == {}
