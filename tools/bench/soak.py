"""``formation bench soak --minutes M``: a long wall-clock run, watched from outside, minute by minute.

Starts ``formation run`` (paper-100hz, wall clock, M minutes, recording on) and, every
``interval_s`` (default 60 s), prints the resident memory (RSS) of every process of the run, the
size of its recording, and the plant's loop figures from its diagnostics on the bus (loop latency
p50/p99: the sample a command answers went out -> the command took effect; the plant's lateness p99
and overruns). The plant's percentiles cover its recent commands (its last 200 000, about 5.5
minutes of a six-robot 100 Hz team), so drift shows as the later rows' figures. At the end: the
growth of each process's RSS per minute (first to last row), the recording's MB per minute, and
the first and last rows' latency. Nothing is asserted: it is a benchmark.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

INTERVAL_S = 60.0


def _processes(namespace: str) -> dict[str, Any]:
    """role-ish name -> psutil.Process of every live process of the run (the launcher included)."""
    import psutil

    out = {}
    for p in psutil.process_iter(["pid", "cmdline"]):
        cmd = p.info.get("cmdline") or []
        if namespace not in cmd:
            continue
        if "formation.tools.cli.main" in cmd:
            i = cmd.index("formation.tools.cli.main")
            name = cmd[i + 1] if i + 1 < len(cmd) else "?"
            for flag in ("--robot", "--robots"):
                if flag in cmd:
                    name += "-" + cmd[cmd.index(flag) + 1]
        else:
            name = "launcher"
        out[name] = p
    return out


class PlantWatch:
    """The plant's newest diagnostics, from the bus (a session connected to the launcher's port)."""

    def __init__(self, namespace: str, port: int):
        import zenoh

        from formation.net import wire
        from formation.net.bus import make_config

        self.latest: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.session = zenoh.open(make_config(["tcp/127.0.0.1:0"], [f"tcp/127.0.0.1:{port}"]))

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                _, fields = wire.decode_reference(sample.payload.to_bytes(), "diag")
            except wire.WireError:
                return
            with self._lock:
                self.latest = fields["body"]

        self.sub = self.session.declare_subscriber(f"formation/{namespace}/diag/plant", on_sample)

    def figures(self) -> dict[str, Any]:
        with self._lock:
            return dict(self.latest)

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def bench_soak(minutes: float = 30.0, interval_s: float = INTERVAL_S, out: Path | None = None) -> list[dict]:
    """Run ``minutes`` of paper-100hz and print a row every ``interval_s``; returns the rows."""
    import sys

    from formation.net.ports import free_port

    out = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="soak-"))
    namespace = f"soak-{uuid.uuid4().hex[:8]}"
    port = free_port()
    argv = [sys.executable, "-m", "formation.tools.cli.main", "run", "--duration", str(minutes * 60.0)]
    argv += ["--out", str(out), "--namespace", namespace, "--port", str(port)]
    log = open(out.parent / f"{out.name}-launcher.log", "w", encoding="utf-8")  # noqa: SIM115 (closed below)
    run = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    print(f"soak: {minutes:g} min of paper-100hz (wall clock) in {out}, a row every {interval_s:g} s")
    rows: list[dict] = []
    watch = None
    t0 = time.monotonic()
    try:
        time.sleep(5.0)
        watch = PlantWatch(namespace, port)
        names: list[str] = []
        next_row = time.monotonic() + min(interval_s, 10.0)
        while run.poll() is None:
            time.sleep(max(0.0, min(1.0, next_row - time.monotonic())))
            if time.monotonic() < next_row:
                continue
            next_row += interval_s
            procs = _processes(namespace)
            rss = {}
            for name, p in procs.items():
                try:
                    rss[name] = p.memory_info().rss / 2**20
                except Exception:  # the process just ended
                    continue
            rec = out / "recording.rrd"
            plant = watch.figures()
            row = {
                "min": (time.monotonic() - t0) / 60.0,
                "rss_mb": rss,
                "recording_mb": rec.stat().st_size / 2**20 if rec.exists() else 0.0,
                "loop_p50_ms": plant.get("loop_latency_ms_p50"),
                "loop_p99_ms": plant.get("loop_latency_ms_p99"),
                "late_p99_ms": plant.get("lateness_ms_p99"),
                "overruns": plant.get("overruns"),
            }
            if not names:
                names = sorted(rss)
                print("   min  rec MB  loop p50  loop p99  late p99  overruns  RSS MB: " + " ".join(names))
            rows.append(row)

            def f(x: Any) -> str:
                return f"{x:8.2f}" if isinstance(x, (int, float)) else "       -"

            print(
                f"  {row['min']:4.1f} {row['recording_mb']:7.1f} {f(row['loop_p50_ms'])}  {f(row['loop_p99_ms'])}  "
                f"{f(row['late_p99_ms'])}  {row['overruns'] if row['overruns'] is not None else '-':>8}  "
                + " ".join(f"{rss.get(n, float('nan')):.0f}" for n in names),
                flush=True,
            )
    finally:
        if watch is not None:
            watch.close()
        if run.poll() is None:
            run.terminate()
        run.wait(120)
        log.close()
    _summary(rows)
    print(f"soak: launcher exit code {run.returncode}; results in {out}")
    return rows


def _summary(rows: list[dict]) -> None:
    if len(rows) < 2:
        print("soak: fewer than two rows, no drift to report")
        return
    first, last = rows[0], rows[-1]
    span = last["min"] - first["min"]
    print(f"over {span:.1f} min (first row to last):")
    for name in sorted(first["rss_mb"]):
        if name in last["rss_mb"]:
            a, b = first["rss_mb"][name], last["rss_mb"][name]
            print(f"  {name:12s} RSS {a:6.0f} -> {b:6.0f} MB ({(b - a) / span:+.2f} MB/min)")
    rec = (last["recording_mb"] - first["recording_mb"]) / span
    print(f"  recording {last['recording_mb']:.1f} MB, {rec:.2f} MB/min")
    print(
        f"  plant loop latency p99 {first['loop_p99_ms']} -> {last['loop_p99_ms']} ms; "
        f"lateness p99 {first['late_p99_ms']} -> {last['late_p99_ms']} ms; overruns {last['overruns']}"
    )


if __name__ == "__main__":
    import sys

    bench_soak(
        float(sys.argv[1]) if len(sys.argv) > 1 else 30.0, float(sys.argv[2]) if len(sys.argv) > 2 else INTERVAL_S
    )
