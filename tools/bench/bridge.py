"""``formation bench bridge``: latency through the ROS 2 bridge against the emulator's, in the same run.

One wall-clock run of the ``turtlebot3`` team with robots 3 and 4 behind ``formation bridge ros2`` and
the fake TurtleBot3s (``formation run --bridge 3,4 --bridge-cmd ros2 --fake-robots``); the emulator runs
robots 1, 2, 5 and 6. Figures, from the processes' own diagnostics:

- bridge, odom -> twist: from the odometry's stamp (the fake robot's publication instant, same host
  clock) to the twist the bridge sends in response, through bridge, Zenoh, agent and back (the ROS
  transport of the twist to the robot is not in it: one more loopback hop);
- bridge, sample -> command: from the bridge's ``sensor`` publication to the arrival of the command
  that answers it (the first command whose tick is at or before the sample's step);
- emulator, sample -> command: from the emulator's ``sensor`` publication to the command taking effect
  in the emulator (its ``loop_latency_ms``), the baseline measured in the same run;
- CPU per bridged robot: the bridge process's CPU time (all threads) over its wall time, divided by the
  robots it serves, and the fake robots' process for comparison (psutil, sampled during the run).
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
from pathlib import Path

import psutil

from formation import api
from formation import scenario as scenario_mod


def _watch_cpu(stop: threading.Event, found: dict[str, float]) -> None:
    """CPU seconds and wall time of the run's fake-robot process, sampled until ``stop``."""
    me = psutil.Process()
    first: dict[int, float] = {}
    while not stop.wait(0.5):
        for p in me.children(recursive=True):
            try:
                cmd = p.cmdline()
                if "ros2-fake-robot" in cmd:
                    t = p.cpu_times()
                    first.setdefault(p.pid, time.time())
                    found["fake_cpu_s"] = t.user + t.system
                    found["fake_wall_s"] = time.time() - p.create_time()
            except psutil.Error:
                continue


def bench_bridge(duration_s: float | None) -> None:
    duration = duration_s or 20.0
    s = scenario_mod.load("turtlebot3").with_overrides(duration_s=duration)
    with tempfile.TemporaryDirectory(prefix="bench-bridge-") as tmp:
        out = Path(tmp) / "run"
        stop, cpu = threading.Event(), {}
        watcher = threading.Thread(target=_watch_cpu, args=(stop, cpu), daemon=True)
        watcher.start()
        try:
            api.run(s, out, "wall", bridge=(3, 4), bridge_cmd="ros2", fake_robots=True, echo=False,
                    recording=None)  # fmt: skip
        finally:
            stop.set()
            watcher.join(2.0)
        bridge = json.loads((out / "diag" / "plant-3-4.json").read_text())
        plant = json.loads((out / "diag" / "plant-1-2-5-6.json").read_text())
        metrics = json.loads((out / "metrics.json").read_text())

    def f(x: float | None) -> str:
        return "   n/a" if x is None else f"{x:6.2f}"

    print(f"formation bench bridge: {duration:g} s of turtlebot3 (wall clock), robots 3,4 behind the ROS 2 bridge "
          "and fake TurtleBot3s, 1,2,5,6 emulated; one run, figures in ms (p50 / p99 / max)")  # fmt: skip
    print(f"  bridge,   odom stamp -> twist sent     {f(bridge['odom_to_twist_ms_p50'])} / "
          f"{f(bridge['odom_to_twist_ms_p99'])} / {f(bridge['odom_to_twist_ms_max'])}")  # fmt: skip
    print(f"  bridge,   sample sent -> command in    {f(bridge['loop_latency_ms_p50'])} / "
          f"{f(bridge['loop_latency_ms_p99'])} / {f(bridge['loop_latency_ms_max'])}")  # fmt: skip
    print(f"  emulator, sample sent -> command in    {f(plant.get('loop_latency_ms_p50'))} / "
          f"{f(plant.get('loop_latency_ms_p99'))} / {f(plant.get('loop_latency_ms_max'))}   (baseline)")  # fmt: skip
    print(f"  bridge,   odom stamp -> sample sent    {f(bridge['lateness_ms_p50'])} / "
          f"{f(bridge['lateness_ms_p99'])} / {f(bridge['lateness_ms_max'])}")  # fmt: skip
    n = len(bridge["robots"])
    share = bridge["cpu_s"] / bridge["wall_s"] if bridge.get("wall_s") else None
    print(f"  CPU: bridge {bridge['cpu_s']:.2f} s over {bridge['wall_s']:.1f} s = "
          f"{100 * share / n:.1f} % of one core per bridged robot ({n} robots)")  # fmt: skip
    if cpu.get("fake_wall_s"):
        print(f"       fake TurtleBot3s {cpu['fake_cpu_s']:.2f} s over {cpu['fake_wall_s']:.1f} s = "
              f"{100 * cpu['fake_cpu_s'] / cpu['fake_wall_s'] / n:.1f} % per robot")  # fmt: skip
    print(f"  samples {bridge['samples_published']} ({f(bridge['achieved_sensor_hz'])} Hz per robot), "
          f"final E {metrics['final_E']:.4f} m, run {metrics['run']['exit']}, "
          f"kept up with real time: {metrics['realtime'].get('kept_up')}")  # fmt: skip
