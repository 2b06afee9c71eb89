"""``formation bench``: speed figures, printed (never asserted in tests)."""

from __future__ import annotations

import time

import numpy as np

from formation import scenario as scenario_mod
from formation.messages import SensorSample, SharedState
from formation.team import FollowerCore, PlantCore

# The child of ``bench core``: one simulate() of one configuration, CPU and wall time as JSON. It runs
# in a fresh interpreter so that a baseline checkout (FORMATION_BENCH_BASELINE) is imported instead of
# this package, and so that no run inherits another's warm caches or garbage.
_CORE_CHILD = """
import dataclasses, json, sys, time
from formation import scenario as sm
from formation.simulation import simulate
name, law, memory, duration = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
s = sm.load(name).with_overrides(controller=law, duration_s=duration)
if memory != "-":
    try:
        s = dataclasses.replace(s, gains={**s.gains, law: dataclasses.replace(s.gains[law], memory=memory)})
    except TypeError:
        print(json.dumps({"error": "this revision has no memory option"}))
        sys.exit(0)
simulate(s.with_overrides(duration_s=0.1))  # imports and first-call costs out of the figure
cpu0, wall0 = time.process_time(), time.perf_counter()
simulate(s)
print(json.dumps({"cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0}))
"""

CORE_LAWS = ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")
BASELINE_ENV = "FORMATION_BENCH_BASELINE"  # a checkout of another revision (its root), measured alongside


def _core_run(root: str, name: str, law: str, memory: str, duration_s: float, compiled: bool = False) -> dict:
    import json
    import os
    import subprocess
    import sys

    # the compiled physics (formation/compiled_physics.py) is switched on in the child by its variable
    env = dict(os.environ, PYTHONPATH=root, FORMATION_COMPILED_PHYSICS="1" if compiled else "0")
    out = subprocess.run(
        [sys.executable, "-c", _CORE_CHILD, name, law, memory, str(duration_s)],
        env=env,
        capture_output=True,
        text=True,
        cwd="/",  # not this checkout: PYTHONPATH alone decides which code runs
    )
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines() or ["no output"]
        return {"error": lines[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1])


def _factor(res: dict, duration_s: float) -> str:
    if "error" in res:
        return "n/a"
    return f"{duration_s / res['cpu_s']:5.1f}x ({res['cpu_s']:5.2f} s)"


def bench_core(duration_s: float | None) -> None:
    """Real-time factors of the built-in runs per law, full and bounded fractional memory.

    The factor is simulated seconds per CPU second of the simulating process (time.process_time), so
    that other jobs on the machine inflate it less than wall time would. With the environment variable
    FORMATION_BENCH_BASELINE set to the root of another checkout (``git worktree add DIR REV``), every
    configuration is also measured on that code, alternately in the same command, and the speed-up printed.
    With Numba installed (the ``fast`` extra), each configuration is measured a second time with the
    compiled physics that the workers of tune, sweep and reproduce use (same bits), and its speed-up printed.
    """
    import os
    from pathlib import Path

    from formation import compiled_physics

    here = str(Path(scenario_mod.__file__).resolve().parents[1])  # the root that holds this formation package
    baseline = os.environ.get(BASELINE_ENV)
    print(f"In-process reference simulation: simulated s per CPU s of the process (load {_load()})")
    if baseline:
        print(f"  baseline: {baseline} (measured alternately with this code, {here})")
    compiled = compiled_physics.available()
    head = f"  {'scenario':12s} {'law':16s} {'memory':8s} {'this code':>18s}"
    head += f" {'compiled physics':>18s} {'speed-up':>8s}" if compiled else ""
    print(head + (f" {'baseline':>18s} {'speed-up':>8s}" if baseline else ""))
    for name in ("paper", "paper-100hz"):
        duration = duration_s if duration_s is not None else scenario_mod.load(name).duration_s
        for law in CORE_LAWS:
            for memory in ("full", "bounded") if law.startswith("adfoftsmc") else ("-",):
                now = _core_run(here, name, law, memory, duration)
                line = f"  {name:12s} {law:16s} {memory:8s} {_factor(now, duration):>18s}"
                if compiled:
                    fast = _core_run(here, name, law, memory, duration, compiled=True)
                    line += f" {_factor(fast, duration):>18s} {_ratio(now, fast):>8s}"
                if baseline:
                    old = _core_run(baseline, name, law, memory, duration)
                    line += f" {_factor(old, duration):>18s} {_ratio(old, now):>8s}"
                print(line, flush=True)
    print(f"  (load {_load()} at the end)")
    _core_parts()


def _ratio(slow: dict, fast: dict) -> str:
    """``slow``'s CPU time over ``fast``'s, as a speed-up."""
    return "n/a" if "error" in slow or "error" in fast else f"{slow['cpu_s'] / fast['cpu_s']:.2f}x"


def _load() -> str:
    import os

    try:
        return "average " + ", ".join(f"{x:.1f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores"
    except OSError:
        return "unknown"


def _core_parts() -> None:
    """CPU per physics step and per controller step, in this process."""
    s = scenario_mod.load("paper")
    plant = PlantCore(s)
    n = 2000
    for r in s.robot_ids:  # commanded at every step, as in a run (else the watchdog brakes them all)
        plant.last_command_step[plant._row[r]] = 10**9
    t0 = time.process_time()
    plant.advance(n)
    per = (time.process_time() - t0) / n
    print(f"Plant physics: {per * 1e6:.1f} us CPU per physics step for {len(s.robot_ids)} robots")
    from formation import compiled_physics

    before = compiled_physics.enabled()
    if compiled_physics.enable(True):
        plant = PlantCore(s)
        for r in s.robot_ids:
            plant.last_command_step[plant._row[r]] = 10**9
        plant.advance(10)  # the kernel's first call out of the figure
        t0 = time.process_time()
        plant.advance(n)
        fast = (time.process_time() - t0) / n
        print(f"  compiled physics: {fast * 1e6:.1f} us CPU per physics step ({per / fast:.1f}x)")
    compiled_physics.enable(before)
    print("One controller step per agent (mean over the first N steps; full fractional memory grows):")
    for c in CORE_LAWS:
        sc = s.with_overrides(controller=c)
        for steps in (1000, 15000):
            agent = FollowerCore(sc, sc.followers[0].id)
            cs = sc.rates.steps(sc.rates.control_hz)
            hz = sc.rates.physics_hz
            z = np.zeros(2)
            state = np.array([0.1, 0.4, 0.0, 0.0, 0.0])
            t0 = time.process_time()
            for k in range(steps):  # one sample and one share per heard robot in, one step out
                step = k * cs
                agent.receive_sensor(SensorSample(agent.robot, step, step / hz, state))
                for j in agent.hears:
                    agent.receive_share(SharedState(j, step, step / hz, z, z, z, z, 0))
                agent.step(step + cs)
            per = (time.process_time() - t0) / steps
            print(f"  {c:16s} {steps:6d} steps: {per * 1e6:6.1f} us CPU per step")


# ---------------------------------------------------------------- bench loop


def _echo(port: int, key: str, n: int) -> None:
    """Child of ``bench loop``: republish every ping on the pong key (the round-trip floor)."""
    import threading

    import zenoh

    from formation.net.bus import make_config

    done = threading.Event()
    count = 0
    with zenoh.open(make_config([], [f"tcp/127.0.0.1:{port}"])) as s:
        pub = s.declare_publisher(
            f"{key}/pong",
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )

        def on_ping(sample) -> None:
            nonlocal count
            pub.put(sample.payload.to_bytes())
            count += 1
            if count >= n:
                done.set()

        sub = s.declare_subscriber(f"{key}/ping", on_ping)
        s.liveliness().declare_token(f"{key}/echo")
        done.wait(60.0)
        time.sleep(0.2)
        sub.undeclare()


def zenoh_round_trip(n: int = 1000, rate_hz: float = 100.0) -> np.ndarray:
    """Round trips (s) of a 100-byte message between this process and a child, paced at ``rate_hz``."""
    import subprocess
    import sys
    import threading
    import uuid

    import zenoh

    from formation.net.bus import make_config
    from formation.net.ports import free_port

    port = free_port()
    key = f"bench/{uuid.uuid4().hex[:8]}"
    rtts: list[float] = []
    got = threading.Event()
    ready = threading.Event()
    with zenoh.open(make_config([f"tcp/127.0.0.1:{port}"], [])) as s:
        child = subprocess.Popen([sys.executable, "-m", "formation.tools.bench.bench", "echo", str(port), key, str(n)])
        try:

            def on_pong(sample) -> None:
                rtts.append(time.perf_counter() - float(sample.payload.to_bytes()[:20].decode()))
                got.set()

            sub = s.declare_subscriber(f"{key}/pong", on_pong)
            tok = s.liveliness().declare_subscriber(f"{key}/echo", lambda smp: ready.set(), history=True)
            pub = s.declare_publisher(
                f"{key}/ping",
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            if not ready.wait(30.0):
                raise RuntimeError("echo process did not come up")
            time.sleep(0.5)
            period = 1.0 / rate_hz
            for _ in range(n):
                got.clear()
                pub.put(f"{time.perf_counter():20.9f}".encode() + b"x" * 80)
                got.wait(1.0)
                time.sleep(period)
            sub.undeclare()
            tok.undeclare()
        finally:
            child.wait(timeout=10)
            if child.poll() is None:
                child.kill()
    return np.array(rtts)


def bench_loop(duration_s: float | None) -> None:
    import json
    import tempfile
    from pathlib import Path

    from formation.options import RecordingOptions
    from formation.tools.launcher.launcher import Launcher

    d = duration_s or 10.0
    print("Raw Zenoh round trip between two processes (100 B, paced at 100 Hz, 1000 messages): ", end="", flush=True)
    rtt = zenoh_round_trip() * 1000.0
    print(f"p50 {np.percentile(rtt, 50):.3f} ms  p99 {np.percentile(rtt, 99):.3f} ms  max {rtt.max():.3f} ms")
    base = scenario_mod.load("paper-100hz").with_overrides(duration_s=d)
    with tempfile.TemporaryDirectory() as tmp:
        for clock in ("wall", "lockstep"):
            out = Path(tmp) / clock
            t0 = time.perf_counter()
            code = Launcher(base, out, clock, echo=False, recording=RecordingOptions(enabled=False)).run()
            wall = time.perf_counter() - t0
            m = json.loads((out / "metrics.json").read_text())
            rt = m["realtime"]
            agents = [json.loads(p.read_text()) for p in sorted((out / "diag").glob("agent-*.json"))]
            compute_p99 = max(a["compute_us_p99"] for a in agents) / 1000.0
            if clock == "wall":
                print(f"Wall-clock run, paper-100hz, {d:g} s (exit {code}):")
                print(
                    f"  control loop latency (sample taken -> its command applied, in the plant): "
                    f"p50 {rt['loop_latency_ms_p50']:.3f} ms  p99 {rt['loop_latency_ms_p99']:.3f} ms  "
                    f"max {rt['loop_latency_ms_max']:.3f} ms"
                )
                print(f"  controller compute p99 (worst agent): {compute_p99:.3f} ms")
                goal = 2 * np.percentile(rtt, 99) + compute_p99
                verdict = "met" if rt["loop_latency_ms_p99"] <= goal else "NOT met"
                print(f"  goal: loop p99 <= 2 x raw round-trip p99 + compute = {goal:.3f} ms: {verdict}")
                print(
                    f"  plant pacing: lateness p50 {rt['lateness_ms_p50']:.3f} ms  p99 {rt['lateness_ms_p99']:.3f} ms  "
                    f"max {rt['lateness_ms_max']:.3f} ms; overruns (later than one sensor period) "
                    f"{rt['overruns']}; achieved sensor rate {rt['achieved_sensor_hz']:.2f} Hz of "
                    f"{base.rates.sensor_hz}"
                )
            else:
                plant = json.loads((out / "diag" / "plant.json").read_text())
                speed = plant["achieved_sensor_hz"] / base.rates.sensor_hz
                print(
                    f"Lockstep run, paper-100hz, {d:g} s (exit {code}): {speed:.2f} simulated s per wall s "
                    f"during the run ({wall:.1f} s wall in all, start-up included); goal >= 5x: "
                    f"{'met' if speed >= 5 else 'NOT met'}"
                )


def bench_monitor(duration_s: float | None, robots: int = 20) -> None:
    """The monitor fed a ``robots``-robot team's traffic, against 20 robots in the same command
    (tools/bench/monitor_bench.py)."""
    from .monitor_bench import bench_monitor as run

    run(duration_s, robots)


def _scale(duration_s: float | None) -> None:
    from .scale import bench_scale

    bench_scale(duration_s)


def _wire(duration_s: float | None) -> None:
    from .wire import bench_wire

    bench_wire(duration_s)


def _secure(duration_s: float | None) -> None:
    from .secure import bench_secure

    bench_secure()


def _flood(duration_s: float | None) -> None:
    from .flood import bench_flood

    bench_flood(duration_s)


def _bridge(duration_s: float | None) -> None:
    from .bridge import bench_bridge

    bench_bridge(duration_s)


BENCHES = {
    "bridge": _bridge,
    "core": bench_core,
    "loop": bench_loop,
    "monitor": bench_monitor,
    "scale": _scale,
    "wire": _wire,
    "secure": _secure,
    "flood": _flood,
}


def main(
    what: str,
    duration_s: float | None = None,
    profile: bool = False,
    robots: int | None = None,
    minutes: float = 30.0,
) -> int:
    """Print the figures of benchmark ``what`` (core, loop, monitor or scale); ``duration_s`` of each run.

    ``profile`` (loop): where the CPU goes, per tick, per process and thread (and py-spy's view when
    installed) instead of the latency figures. ``robots`` (monitor): the size of the replayed team.
    """
    if what == "loop" and profile:
        from .scale import bench_loop_profile

        bench_loop_profile(duration_s)
    elif what == "monitor":
        bench_monitor(duration_s, robots or 20)
    elif what == "soak":
        from .soak import bench_soak

        bench_soak(minutes)
    else:
        BENCHES[what](duration_s)
    return 0


if __name__ == "__main__":
    import sys

    if len(sys.argv) == 5 and sys.argv[1] == "echo":
        _echo(int(sys.argv[2]), sys.argv[3], int(sys.argv[4]))
