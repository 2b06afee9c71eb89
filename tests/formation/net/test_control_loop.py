"""The agent's loop without Zenoh: arrivals in, ControlSteps out, in the simulation's order (lockstep);
off-grid samples, deadline ticks and skipped ticks on the wall clock (contract v2, "Time stamps")."""

from __future__ import annotations

import math
import tomllib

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


# ---------------------------------------------------------------- wall clock: off-grid samples, deadlines

T0 = 1000.0  # the run's start (epoch s): far from now, so the loop's once-a-second diagnostics stay quiet
WALL_ROBOT = 1  # a turtlebot3 follower: 500 Hz physics, 50 Hz sensing and control (ticks every 10 steps)


def _turtlebot3(**rates):
    data = tomllib.loads(scenario_mod.dump_toml(scenario_mod.load("turtlebot3").with_overrides(duration_s=1.0)))
    data["rates"].update(rates)
    return scenario_mod.parse(data, "turtlebot3")


def _wall_loop(s):
    shell = FakeShell(s, f"agent/{WALL_ROBOT}", clock="wall")
    loop = ControlLoop(shell, FollowerCore(s, WALL_ROBOT))
    loop.wall_begin(T0)
    return shell, loop


def _odometry(s, step: int, t_s: float, x: float = 0.0):
    """A robot side's sample measured at ``t_s`` (off the physics grid), ``step = floor(t_s * physics_hz)``."""
    assert step == math.floor(t_s * s.rates.physics_hz)
    state = [x, *PlantCore(s).sample(WALL_ROBOT).state.tolist()[1:]]
    return arrival(Kind.SENSOR, {"robot": WALL_ROBOT, "step": step, "t_s": t_s, "state": state}, sender=WALL_ROBOT)


def test_an_off_grid_sample_runs_its_tick_at_once_and_a_tick_without_one_runs_at_its_deadline():
    s = _turtlebot3()
    shell, loop = _wall_loop(s)
    cmd_steps = lambda: [c["step"] for c in shell.bus.of_type("cmd")]  # noqa: E731
    # odometry measured at 6.1 ms (step 3): tick 0 runs as soon as it is there
    loop._take([_odometry(s, 3, 0.0061, x=0.5)], feed=True)
    assert loop.off_grid
    loop.wall_act(T0 + 0.0065)
    assert cmd_steps() == [0] and loop.ticks_on_deadline == 0
    # no newer sample: tick 1 (instant 20 ms) waits until its deadline, half a period later (30 ms) ...
    assert loop.wall_wake_s(T0 + 0.0065) == pytest.approx(T0 + 0.030)
    loop.wall_act(T0 + 0.0299)
    assert cmd_steps() == [0]
    # ... and then runs on the newest sample, as it is (no extrapolation), stamped with its own tick
    loop.wall_act(T0 + 0.0301)
    assert cmd_steps() == [0, 10] and loop.ticks_on_deadline == 1 and loop.ticks_skipped == 0
    assert loop.core.sample.step == 3 and loop.core.sample.state[0] == 0.5
    cmd = shell.bus.of_type("cmd")[-1]
    assert cmd["t_s"] == 10 / s.rates.physics_hz and cmd["mode"] == "velocity"
    assert shell.bus.of_type("share")[-1]["t_s"] == 0.0061  # the share carries the sample's instant
    assert loop.wall_wake_s(T0 + 0.0301) == pytest.approx(T0 + 0.050)
    # a sample measured at 94.3 ms (step 47) arriving late: tick 4 runs on it, ticks 2 and 3 are skipped
    loop._take([_odometry(s, 47, 0.0943, x=0.6)], feed=True)
    loop.wall_act(T0 + 0.0945)
    assert cmd_steps() == [0, 10, 40] and loop.ticks_skipped == 2 and loop.ticks_on_deadline == 1
    # far behind (a stalled machine): the newest tick that is due runs, the others are counted as skipped
    loop.wall_act(T0 + 0.2001)
    assert cmd_steps() == [0, 10, 40, 90] and loop.ticks_skipped == 6 and loop.ticks_on_deadline == 2
    d = loop.diagnostics()
    assert (d["ticks_done"], d["ticks_skipped"], d["ticks_on_deadline"]) == (4, 6, 2)


def test_a_tick_triggered_by_a_sample_measured_after_its_instant_runs_on_that_sample():
    # docs/wire-contract.md, "Time stamps": tick K runs as soon as a sample with step >= K is held, "on the
    # newest sample it holds"; the share check allows its t_s up to half a period after the tick's instant
    s = _turtlebot3()
    shell, loop = _wall_loop(s)
    loop._take([_odometry(s, 0, 0.0, x=0.5)], feed=True)
    loop.wall_act(T0 + 0.0005)
    loop._take([_odometry(s, 13, 0.0261, x=0.6)], feed=True)  # tick 1's instant is 20 ms
    loop.wall_act(T0 + 0.0262)
    assert [c["step"] for c in shell.bus.of_type("cmd")] == [0, 10]
    assert loop.core.sample.step == 13 and shell.bus.of_type("share")[-1]["t_s"] == 0.0261


def test_the_emulators_on_grid_samples_are_waited_for_not_run_at_the_deadline():
    s = _turtlebot3()
    shell, loop = _wall_loop(s)
    loop._take([arrival(Kind.SENSOR, wire.sensor_fields(PlantCore(s).sample(WALL_ROBOT)), sender=WALL_ROBOT)], True)
    loop.wall_act(T0 + 0.001)
    assert not loop.off_grid and [c["step"] for c in shell.bus.of_type("cmd")] == [0]
    loop.wall_act(T0 + 0.070)  # ticks 1..3 past their deadlines, but their own samples have not come
    assert [c["step"] for c in shell.bus.of_type("cmd")] == [0] and loop.ticks_on_deadline == 0
    assert loop.wall_wake_s(T0 + 0.070) == pytest.approx(T0 + 0.170)  # it just looks again
    plant = PlantCore(s)
    plant.advance(30)
    loop._take([arrival(Kind.SENSOR, wire.sensor_fields(plant.sample(WALL_ROBOT)), sender=WALL_ROBOT)], True)
    loop.wall_act(T0 + 0.071)
    assert [c["step"] for c in shell.bus.of_type("cmd")] == [0, 30] and loop.ticks_skipped == 2


def test_with_samples_not_at_every_tick_a_tick_runs_at_its_deadline_even_before_the_first_sample():
    s = _turtlebot3(sensor_hz=25)  # a sample every other tick: the deadline runs the ticks in between
    shell, loop = _wall_loop(s)
    loop.wall_act(T0 + 0.0101)  # tick 0's deadline, nothing received: the robot is commanded to rest
    cmd, share = shell.bus.of_type("cmd"), shell.bus.of_type("share")
    assert [c["step"] for c in cmd] == [0] and loop.ticks_on_deadline == 1
    assert (cmd[0]["mode"], cmd[0]["v_mps"], cmd[0]["omega_radps"]) == ("velocity", 0.0, 0.0)
    assert share[0]["hops"] == -2  # no state yet
    loop._take([_odometry(s, 9, 0.0181)], feed=True)
    loop.wall_act(T0 + 0.0182)  # a sample before tick 1's instant does not run tick 1 early
    assert [c["step"] for c in shell.bus.of_type("cmd")] == [0]
    loop.wall_act(T0 + 0.0301)
    assert [c["step"] for c in shell.bus.of_type("cmd")] == [0, 10] and loop.core.sample.step == 9
