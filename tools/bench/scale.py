"""``formation bench scale`` and ``formation bench loop --profile``: the networked team as it grows.

Each figure comes from a real ``formation run`` (the launcher in this process, its children as
processes, the monitor without a recording file), measured on this machine in this command; the
raw Zenoh round trip (the floor of any loop over Zenoh) is measured in the same command, and the
goals are printed against it. Nothing here is asserted by a test.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation import scenario as scenario_mod
from formation.errors import FormationError
from formation.options import RecordingOptions
from formation.results import SETTLING_FRACTION
from formation.scenario import Scenario

from .cpu import CpuSampler, ProcessCpu, launcher_procs, pyspy_available, pyspy_record, top_functions, wait_then

SCALE_ROBOTS = (6, 20, 50, 100)
CRAZYSWARM2_NOTE = "Crazyswarm2's simulator (its users' reports): 0.70x real time with 1 robot, 0.05x with 16 robots."


def _per_follower_cm(run) -> float:
    """final E (a sum of the followers' error norms, m) over the followers, in cm: comparable across N."""
    return 100.0 * (run.metrics.get("final_E") or float("nan")) / max(1, run.robots - 1)


def team_of(robots: int, duration_s: float) -> Scenario:
    """The paper team (6 robots) or a generated team of ``robots`` robots, at 100 Hz."""
    if robots == 6:
        return scenario_mod.load("paper-100hz").with_overrides(duration_s=duration_s)
    from formation.tools.experiments.scenario_gen import team

    return team(robots - 1).with_overrides(duration_s=duration_s)


@dataclass
class TeamRun:
    robots: int
    clock: str
    code: int
    wall_s: float
    metrics: dict[str, Any]
    plant: dict[str, Any]
    agents: list[dict[str, Any]]
    cpu: dict[str, ProcessCpu]
    processes: int
    topology: str
    ticks: int
    profiles: dict[str, list[tuple[str, float]]]
    refused: str | None = None  # the launcher refused the run before it started (its message)

    @property
    def speed(self) -> float:
        """Simulated s per wall s while running (the plant's sample rate against the nominal one)."""
        hz = self.plant.get("achieved_sensor_hz") or 0.0
        return hz / self.metrics.get("rates", {}).get("sensor_hz", 100.0) if hz else 0.0

    def cpu_s(self, prefix: str) -> float:
        return sum(p.total_s for name, p in self.cpu.items() if name.startswith(prefix))

    @property
    def cpu_per_agent_step_us(self) -> float:
        steps = sum(a.get("ticks_done", 0) for a in self.agents)
        return self.cpu_s("agent") / steps * 1e6 if steps else float("nan")

    @property
    def messages_per_s(self) -> float:
        """Publications per wall second: every robot's sensor sample, command and share, per tick."""
        rate = self.speed * 100.0 if self.clock == "lockstep" else 100.0
        return 3 * self.robots * rate


def run_team(
    s: Scenario,
    clock: str,
    out: Path,
    agents_per_process: int | None = None,
    topology: str | None = None,
    profile_roles: tuple[str, ...] = (),
) -> TeamRun:
    """One ``formation run`` of ``s``; CPU sampled per process, py-spy on ``profile_roles`` (child names)."""
    from formation.tools.launcher.launcher import Launcher

    launcher = Launcher(
        s,
        out,
        clock,
        echo=False,
        recording=RecordingOptions(enabled=False),
        agents_per_process=agents_per_process,
        topology=topology,
        pace_check=False,  # the bench measures what a run the pre-flight check would refuse does
    )
    spies: dict[str, Any] = {}

    def start_spies() -> None:
        procs = launcher_procs(launcher)()
        for name in profile_roles:
            if name in procs:
                spies[name] = pyspy_record(procs[name], s.duration_s, out / f"{name}.pyspy.txt")

    if profile_roles and pyspy_available():
        # after the start-up (imports, barrier): the profile covers the run itself
        wait_then(min(8.0, 2.0 + 0.05 * len(s.followers)), start_spies)
    t0 = time.perf_counter()
    refused = None
    with CpuSampler(launcher_procs(launcher)) as sampler:
        say = launcher.say

        def say_and_mark(text: str) -> None:
            if text == "started":  # the processes' start-up (interpreter, imports, barrier) is not counted
                sampler.mark()
            say(text)

        launcher.say = say_and_mark
        try:
            code = launcher.run()
        except FormationError as exc:  # e.g. the pre-flight check: this machine cannot pace the run
            code, refused = exc.exit_code, str(exc)
    wall = time.perf_counter() - t0
    for p in spies.values():
        if p is not None:
            try:
                p.wait(timeout=s.duration_s + 20)
            except Exception:  # noqa: BLE001 - a profiler that hangs is killed, the run's figures stand
                p.kill()
    metrics = json.loads((out / "metrics.json").read_text()) if (out / "metrics.json").exists() else {}
    metrics.setdefault("rates", {"sensor_hz": s.rates.sensor_hz})
    diag = out / "diag"
    plant = json.loads((diag / "plant.json").read_text()) if (diag / "plant.json").exists() else {}
    agents = [json.loads(p.read_text()) for p in sorted(diag.glob("agent-*.json"))]
    profiles = {name: top_functions(out / f"{name}.pyspy.txt") for name in spies}
    return TeamRun(
        len(s.robot_ids),
        clock,
        code,
        wall,
        metrics,
        plant,
        agents,
        dict(sampler.seen),
        len(launcher.children),
        launcher.topology,
        s.control_ticks,
        profiles,
        refused,
    )


def _round_trip() -> np.ndarray:
    from .bench import zenoh_round_trip

    return zenoh_round_trip(n=500) * 1000.0


def print_cpu(run: TeamRun) -> None:
    """CPU per tick per process: the main thread and the rest (Zenoh's threads: callbacks, I/O)."""
    ticks = max(1, run.ticks)
    print(f"    CPU per control tick, per process (ms; main thread + other threads), {run.processes} processes:")
    for name, p in sorted(run.cpu.items()):
        names = ", ".join(f"{k} {v / ticks * 1e3:.2f}" for k, v in p.by_name().most_common(4))
        print(
            f"      {name:22s} {p.total_s / ticks * 1e3:6.3f} = main {p.main_s / ticks * 1e3:6.3f} + "
            f"others {p.other_s / ticks * 1e3:6.3f}   [{names}]"
        )
    total = sum(p.total_s for p in run.cpu.values())
    print(f"      {'all':22s} {total / ticks * 1e3:6.3f} ms of CPU per tick ({total:.1f} s in all)")
    for name, top in run.profiles.items():
        if top:
            print(f"    py-spy, {name}: where its threads were (share of samples, idle excluded):")
            for fn, share in top:
                print(f"      {share * 100:5.1f} %  {fn}")


def bench_loop_profile(duration_s: float | None) -> None:
    """Where CPU goes per tick per process: the paper team and a 20-robot team, wall and lockstep."""
    d = duration_s or 5.0
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores: anything above ~0.5 means other jobs)")
    if pyspy_available() is None:
        print("py-spy not installed (pip install 'formation-hil[profile]'): per-thread CPU only")
    with tempfile.TemporaryDirectory() as tmp:
        for robots in (6, 20):
            s = team_of(robots, d)
            for clock in ("wall", "lockstep"):
                profile = ("plant", "monitor") + (("agent-1",) if robots == 6 else ())
                run = run_team(s, clock, Path(tmp) / f"{robots}-{clock}", profile_roles=profile)
                if robots != 6 and not run.profiles.get("agent-1"):
                    first_agent = next((n for n in sorted(run.cpu) if n.startswith("agent")), None)
                    run.profiles.pop("agent-1", None)
                    if first_agent:
                        print(f"    (agent processes host several agents: {first_agent}, ...)")
                rt = run.metrics.get("realtime", {})
                print(
                    f"  {robots} robots, {clock}, {d:g} s (exit {run.code}): speed {run.speed:.2f}x, "
                    f"loop p50 {rt.get('loop_latency_ms_p50') or 0:.2f} ms "
                    f"p99 {rt.get('loop_latency_ms_p99') or 0:.2f} ms, "
                    f"lateness p99 {rt.get('lateness_ms_p99') or 0:.2f} ms, kept up {rt.get('kept_up')}"
                )
                print_cpu(run)
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def bench_scale(duration_s: float | None) -> None:
    """The curve N = 6, 20, 50, 100 robots, wall clock and lockstep, against the raw round trip."""
    d = duration_s or 5.0
    t_start = time.time()
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    rtt = _round_trip()
    rtt50, rtt99 = np.percentile(rtt, 50), np.percentile(rtt, 99)
    print(f"raw Zenoh round trip (100 B, 100 Hz, 500 messages): p50 {rtt50:.3f} ms  p99 {rtt99:.3f} ms")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for robots in SCALE_ROBOTS:
            s = team_of(robots, d)
            for clock in ("wall", "lockstep"):
                run = run_team(s, clock, Path(tmp) / f"{robots}-{clock}")
                rows.append(run)
                if run.refused:
                    print(f"  N={robots:3d} {clock:8s} refused by the launcher: {run.refused}", flush=True)
                    continue
                rt = run.metrics.get("realtime", {})
                print(
                    f"  N={robots:3d} {clock:8s} exit {run.code} {run.processes} processes ({run.topology}) "
                    f"speed {run.speed:5.2f}x  loop p50/p99 {rt.get('loop_latency_ms_p50') or float('nan'):6.2f}/"
                    f"{rt.get('loop_latency_ms_p99') or float('nan'):6.2f} ms  lateness p99 "
                    f"{rt.get('lateness_ms_p99') or 0:7.2f} ms  CPU/agent-step {run.cpu_per_agent_step_us:6.0f} us  "
                    f"msgs/s {run.messages_per_s:7.0f}  kept up {rt.get('kept_up')}  final E "
                    f"{run.metrics.get('final_E', float('nan')):.3f} m ({_per_follower_cm(run):.1f} cm per follower)",
                    flush=True,
                )
    print()
    print(
        "| N robots | clock | processes | speed | loop p50 / p99 (ms) | plant lateness p99 (ms) "
        "| CPU per agent-step (us) | messages/s | kept up | final E (m) | per follower (cm) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rt = r.metrics.get("realtime", {})
        if r.refused:
            print(f"| {r.robots} | {r.clock} | refused before the start: {r.refused.split(':')[0]} |")
            continue
        loop = (
            f"{rt.get('loop_latency_ms_p50'):.2f} / {rt.get('loop_latency_ms_p99'):.2f}"
            if r.clock == "wall" and rt.get("loop_latency_ms_p99") is not None
            else "-"
        )
        late = (
            f"{rt.get('lateness_ms_p99'):.2f}" if r.clock == "wall" and rt.get("lateness_ms_p99") is not None else "-"
        )
        print(
            f"| {r.robots} | {r.clock} | {r.processes} ({r.topology}) | {r.speed:.2f}x | {loop} | {late} | "
            f"{r.cpu_per_agent_step_us:.0f} | {r.messages_per_s:.0f} | "
            f"{rt.get('kept_up') if r.clock == 'wall' else '-'} | "
            f"{r.metrics.get('final_E', float('nan')):.3f} | {_per_follower_cm(r):.1f} |"
        )
    print()
    paper_wall = next(r for r in rows if r.robots == 6 and r.clock == "wall").metrics.get("realtime", {})
    paper_lock = next(r for r in rows if r.robots == 6 and r.clock == "lockstep")
    big = next(r for r in rows if r.robots == 100 and r.clock == "wall")
    p50, p99 = (
        paper_wall.get("loop_latency_ms_p50") or float("inf"),
        paper_wall.get("loop_latency_ms_p99") or float("inf"),
    )

    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    print("Goals (against the round trip measured above):")
    print(f"  lockstep, paper team >= 10x real time: {paper_lock.speed:.2f}x: {verdict(paper_lock.speed >= 10)}")
    print(f"  wall, loop p50 <= 3 x round-trip p50 = {3 * rtt50:.2f} ms: {p50:.2f} ms: {verdict(p50 <= 3 * rtt50)}")
    print(f"  wall, loop p99 <= 5 x round-trip p99 = {5 * rtt99:.2f} ms: {p99:.2f} ms: {verdict(p99 <= 5 * rtt99)}")
    big_rt = big.metrics.get("realtime", {})
    e0 = (big.metrics.get("settling_band_m") or 0.0) / SETTLING_FRACTION  # E(0): the band is a fraction of it
    converged = (big.metrics.get("final_E") or float("inf")) < 0.5 * e0
    print(
        f"  100 robots at 100 Hz in real time, kept up (the launcher's verdict) and converging: kept up "
        f"{big_rt.get('kept_up')}, final E {big.metrics.get('final_E', float('nan')):.3f} m: "
        f"{verdict(bool(big_rt.get('kept_up')) and big.code == 0 and converged)}"
    )
    if big.refused:
        print(f"    (the 100-robot wall-clock run was refused before the start: {big.refused})")
    print(f"  {CRAZYSWARM2_NOTE}")
    print(f"whole command: {time.time() - t_start:.0f} s; load average after: {os.getloadavg()[0]:.2f}")
