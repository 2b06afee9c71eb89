"""``formation bench monitor``: does the monitor follow a large team at 100 Hz, recording to Rerun?

The team's traffic (every robot's sensor sample, command and share, each tick) is replayed at its
real rate from an in-process simulation by one publisher (this process), so that the figures are
the monitor's alone: on two cores the processes of a real 100-robot team are CPU-bound themselves.
The 20-robot team is measured in the same command as the baseline. Nothing here is asserted by a test.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import psutil

from formation.net.bus import Bus, make_config
from formation.net.ports import LOOPBACK, free_port
from formation.schedule import Schedule
from formation.simulation import simulate
from formation.tools.launcher.safety import start_v2_fields

BASELINE_ROBOTS = 20
UP_TIMEOUT_S = 60.0


def _messages(s: Any, record: Any, sched: Schedule, send: dict) -> list[list[tuple]]:
    """Every tick's publications, built before the clock starts (the publisher then only puts)."""
    ids = s.robot_ids
    rows = {f.id: k for k, f in enumerate(s.followers)}
    z = [0.0, 0.0]
    ticks = []
    for k in range(sched.ticks):
        step = sched.tick_step(k)
        t = step / sched.physics_hz
        states, tau = record.states[k].tolist(), record.torques[k].tolist()
        S, rho = record.S[k].tolist(), record.rho[k].tolist()
        out = []
        for n, r in enumerate(ids):
            row = rows.get(r)
            out.append((send["sensor", r], "sensor", {"robot": r, "step": step, "t_s": t, "state": states[n]}))
            out.append((send["cmd", r], "cmd", {"robot": r, "step": step, "t_s": t, "mode": "torque", "tau": tau[n]}))
            share = {
                "robot": r,
                "step": step,
                "t_s": t,
                "z": states[n][:2],
                "vel": z,
                "u": z,
                "S": S[row] if row is not None else z,
                "rho": rho[row] if row is not None else z,
                "hops": 0,
            }
            out.append((send["share", r], "share", share))
        ticks.append(out)
    return ticks


def replay_case(robots: int, duration_s: float) -> dict[str, Any]:
    """One monitor process fed a ``robots``-robot team's traffic for ``duration_s``; its figures."""
    from formation.tools.experiments.scenario_gen import team

    s = team(robots - 1).with_overrides(duration_s=duration_s)
    record = simulate(s)
    sched = Schedule.of(s)
    ns = f"bench-{uuid.uuid4().hex[:8]}"
    port = free_port()
    # the publisher plays the launcher (start, alive/launcher) and puts every key as its owner
    # would (the monitor refuses a sample not sent as the plant, a command not sent as its agent)
    config = make_config([f"tcp/{LOOPBACK}:{port}"], [])
    with tempfile.TemporaryDirectory() as tmp, Bus("launcher", ns, config) as bus:
        out = Path(tmp)
        (out / "scenario.toml").write_text(s.to_toml())
        send = {}
        for r in s.robot_ids:
            controller = "leader" if r == s.leader.id else f"agent/{r}"
            send["sensor", r] = bus.publisher(bus.keys.sensor(r), sender="plant")
            send["cmd", r] = bus.publisher(bus.keys.cmd(r), sender=controller)
            send["share", r] = bus.publisher(bus.keys.share(r), sender=controller)
        ticks = _messages(s, record, sched, send)
        send_start = bus.publisher(bus.keys.start, realtime=False)
        up = threading.Event()
        bus.watch_alive(lambda role, is_up: up.set() if is_up and role == "monitor" else None)
        bus.declare_alive()
        team_roles = ["plant", "leader", *(f"agent/{f.id}" for f in s.followers)]
        for role in team_roles:  # the team the monitor waits for: this publisher stands for it
            bus.declare_alive_as(role)
        argv = [sys.executable, "-m", "formation.tools.cli.main", "monitor", "--scenario", str(out / "scenario.toml")]
        argv += ["--namespace", ns, "--clock", "wall", "--connect", f"tcp/{LOOPBACK}:{port}", "--out", str(out)]
        with open(out / "monitor.log", "w") as log:
            child = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        try:
            if not up.wait(UP_TIMEOUT_S):
                raise RuntimeError(f"the monitor did not come up in {UP_TIMEOUT_S:g} s")
            mon = psutil.Process(child.pid)
            cpu0 = sum(mon.cpu_times()[:2])
            t0 = time.time() + 1.0
            roles = [*team_roles, "monitor", "launcher"]
            send_start("start", {"t0_wall_s": t0, "clock": "wall", "roles": roles, **start_v2_fields(s)})
            late = 0
            for k, msgs in enumerate(ticks):
                wait = t0 + sched.tick_step(k) / sched.physics_hz - time.time()
                if wait > 0:
                    time.sleep(wait)
                else:
                    late += 1
                for pub, kind, fields in msgs:
                    pub(kind, fields)
            cpu, rss = cpu0, 0.0
            while child.poll() is None:  # the monitor's last figures before it exits
                try:
                    cpu, rss = sum(mon.cpu_times()[:2]), max(rss, mon.memory_info().rss / 1e6)
                except psutil.Error:
                    break
                time.sleep(0.1)
            child.wait(timeout=60)
            if not (out / "metrics.json").exists():
                tail = (out / "monitor.log").read_text().strip().splitlines()[-3:]
                raise RuntimeError("the monitor wrote no metrics.json: " + " | ".join(tail))
            m = json.loads((out / "metrics.json").read_text())
            figures = m["monitor"]
            return {
                "robots": robots,
                "messages_per_s": 3 * robots * s.rates.control_hz,
                "instants": m["samples"],
                "instants_expected": sched.sensor_samples,
                "incomplete_samples": figures["incomplete_samples"],
                "incomplete_ticks": figures["incomplete_ticks"],
                "rejected": sum(figures["rejected"].values()),
                "lag_ms_p50": figures["sample_lag_ms_p50"],
                "lag_ms_p99": figures["sample_lag_ms_p99"],
                "cpu_core_fraction": (cpu - cpu0) / (duration_s + 1.0),
                "rss_mb": rss,
                "recording_mb": (out / "recording.rrd").stat().st_size / 1e6,
                "publisher_late_ticks": late,
                "ticks": sched.ticks,
            }
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()


def bench_monitor(duration_s: float | None, robots: int = BASELINE_ROBOTS) -> None:
    """Print the monitor's figures for ``robots`` robots against the 20-robot team, same command."""
    d = duration_s or 10.0
    sizes = sorted({BASELINE_ROBOTS, robots})
    print(f"Monitor fed a team's traffic at 100 Hz for {d:g} s, recording to a file (load average "
          f"{psutil.getloadavg()[0]:.1f} on {psutil.cpu_count()} cores):")  # fmt: skip
    header = (
        "| robots | messages/s | instants logged | dropped (incomplete instants / ticks) | lag p50 / p99 (ms) "
        "| monitor CPU (cores) | RSS (MB) | recording (MB) | publisher late ticks |"
    )
    print(header)
    print("|---" * (header.count("|") - 1) + "|")
    for n in sizes:
        try:
            c = replay_case(n, d)
        except RuntimeError as exc:
            print(f"| {n} | failed: {exc} |")
            continue
        print(
            f"| {n} | {c['messages_per_s']} | {c['instants']} of {c['instants_expected']} | "
            f"{c['incomplete_samples']} / {c['incomplete_ticks']} | {c['lag_ms_p50']:.2f} / {c['lag_ms_p99']:.2f} | "
            f"{c['cpu_core_fraction']:.2f} | {c['rss_mb']:.0f} | {c['recording_mb']:.1f} | "
            f"{c['publisher_late_ticks']} of {c['ticks']} |"
        )
    print(
        "The publisher is one Python process putting every message: when it is late at many ticks, the "
        "lag includes its delay and the monitor was fed more slowly than the team's rate."
    )
