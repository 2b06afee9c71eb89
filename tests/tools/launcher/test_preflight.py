"""The pre-flight check of a wall-clock run: the paper's 1 kHz team is refused on a small machine with
the fix named, the 100 Hz main job is not, and lockstep is never refused."""

from __future__ import annotations

import dataclasses

import pytest

from formation import scenario as scenario_mod
from formation.errors import BadInput
from formation.tools.launcher import preflight
from formation.tools.launcher.preflight import Pacing, check_pacing, compute_cost_s, estimate

PAPER = scenario_mod.load("paper")  # 1 kHz control
MAIN = scenario_mod.load("paper-100hz")  # the main job: 100 Hz


def test_calibration_measures_a_positive_plausible_cost():
    one_khz = compute_cost_s(PAPER, ticks=100)
    assert 0.0 < one_khz < 0.05  # CPU s per tick: tens to hundreds of microseconds, not zero, not absurd
    # a 100 Hz tick of the same team holds ten physics steps instead of one: it costs more (a timing:
    # compared with a wide margin only, the machine may be busy)
    assert compute_cost_s(MAIN, ticks=100) > 0.3 * one_khz


def test_paper_at_1_khz_on_two_cores_is_refused_in_one_line_with_the_fix():
    p = estimate(PAPER, processes=8, cores=2, compute_s=3e-4)
    assert p.load > preflight.REFUSE_LOAD
    with pytest.raises(BadInput) as err:
        check_pacing(PAPER, "wall", 8, pacing=p)
    msg = str(err.value)
    assert "\n" not in msg and err.value.exit_code == 2
    assert msg.startswith("1000 Hz control in wall-clock time needs ~")
    assert "this machine has 2.0 ms (2 cores)" in msg and "--clock lockstep" in msg and "lower control_hz" in msg
    # the rate it names is one the scenario allows (divides physics_hz) and fits
    rate = p.fastest_rate_hz(tuple(r for r in range(1, 1001) if 1000 % r == 0 and r < 1000))
    assert rate is not None and 1000 % rate == 0 and f"at {rate} Hz: this machine paces about that" in msg
    assert p.load_at(rate) <= preflight.WARN_LOAD


def test_the_main_job_passes_without_a_word():
    said = []
    check_pacing(MAIN, "wall", 8, say=said.append, pacing=estimate(MAIN, processes=8, cores=2, compute_s=9e-4))
    assert said == []


def test_near_the_limit_it_warns_and_runs():
    said = []
    p = Pacing(control_hz=100, processes=8, cores=2, compute_s_per_tick=6e-3, transport_s_per_tick=8e-3)
    assert preflight.WARN_LOAD < p.load <= preflight.REFUSE_LOAD
    check_pacing(MAIN, "wall", 8, say=said.append, pacing=p)
    assert len(said) == 1 and said[0].startswith("WARNING: 100 Hz control") and "--clock lockstep" in said[0]


def test_lockstep_is_never_refused():
    p = estimate(PAPER, processes=8, cores=1, compute_s=1.0)
    check_pacing(PAPER, "lockstep", 8, pacing=p)  # no exception


def test_processes_are_counted_as_grouped_and_messages_per_robot():
    few = estimate(PAPER, processes=4, cores=2, compute_s=0.0)  # every agent in one process
    many = estimate(PAPER, processes=8, cores=2, compute_s=0.0)
    assert few.messages_per_tick == many.messages_per_tick == 3 * len(PAPER.robot_ids)
    assert many.transport_s_per_tick - few.transport_s_per_tick == pytest.approx(
        4 * preflight.NETWORK_CPU_PER_PROCESS_TICK_S
    )
    # a team whose shares go out at a lower rate publishes fewer messages per tick
    slow = dataclasses.replace(MAIN, rates=dataclasses.replace(MAIN.rates, share_hz=50))
    assert preflight.messages_per_tick(slow) == 2.5 * len(MAIN.robot_ids)


def test_a_hundred_followers_cost_less_grouped_than_one_process_each():
    from formation.tools.experiments.scenario_gen import team

    big = team(100)
    grouped = estimate(big, processes=8, cores=2, compute_s=4e-3)
    apart = estimate(big, processes=len(big.followers) + 3, cores=2, compute_s=4e-3)
    assert grouped.messages_per_tick == 3 * 101
    assert grouped.cpu_s_per_tick < apart.cpu_s_per_tick
    assert apart.cpu_s_per_tick - grouped.cpu_s_per_tick == pytest.approx(95 * preflight.NETWORK_CPU_PER_PROCESS_TICK_S)


def test_a_refusal_that_fewer_processes_would_avoid_names_agents_per_process():
    p = Pacing(control_hz=100, processes=20, cores=2, compute_s_per_tick=2e-3, transport_s_per_tick=20e-3)
    assert p.load > preflight.REFUSE_LOAD
    with pytest.raises(BadInput) as err:
        check_pacing(MAIN, "wall", 20, pacing=p)
    assert f"--agents-per-process {len(MAIN.followers)}: 4 processes" in str(err.value)
