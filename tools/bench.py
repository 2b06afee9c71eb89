"""``formation bench``: speed figures, printed (never asserted in tests)."""

from __future__ import annotations

import argparse
import time

import numpy as np

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.team import FollowerCore, PlantCore


def bench_core(duration_s: float | None) -> None:
    print("In-process reference simulation (wall time per run, simulated s per wall s):")
    for name in ("paper", "paper-100hz"):
        base = scenario_mod.load(name).with_overrides(duration_s=duration_s)
        for c in ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"):
            s = base.with_overrides(controller=c)
            t0 = time.perf_counter()
            simulate(s)
            wall = time.perf_counter() - t0
            print(
                f"  {name:12s} {c:16s} {s.duration_s:5.1f} s simulated in {wall:6.2f} s  "
                f"({s.duration_s / wall:5.1f}x real time)"
            )
    s = scenario_mod.load("paper")
    plant = PlantCore(s)
    n = 2000
    t0 = time.perf_counter()
    plant.advance(n)
    per = (time.perf_counter() - t0) / n
    print(f"Plant physics: {per * 1e6:.1f} us per step for {len(s.robot_ids)} robots (RK4)")
    print("One controller step per agent (mean over the first N steps; fractional laws grow with memory):")
    for c in ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper"):
        sc = s.with_overrides(controller=c)
        for steps in (1000, 15000):
            agent = FollowerCore(sc, sc.followers[0].id)
            from formation.messages import SensorSample, SharedState

            z = np.zeros(2)
            inputs = {j: SharedState(j, 0, 0.0, z, z, z, z) for j in agent.hears}
            sample = SensorSample(agent.robot, 0, 0.0, np.array([0.1, 0.4, 0.0, 0.0, 0.0]))
            t0 = time.perf_counter()
            for _ in range(steps):
                agent.step(sample, inputs)
            per = (time.perf_counter() - t0) / steps
            print(f"  {c:16s} {steps:6d} steps: {per * 1e6:6.1f} us per step")


def main(args: argparse.Namespace) -> int:
    if args.what == "core":
        bench_core(args.duration)
    return 0
