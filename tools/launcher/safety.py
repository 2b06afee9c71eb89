"""The launcher's checks before a run and its verdict after one.

Before: the output directory must be writable, a ``--port`` free, and no other launcher may hold
``alive/launcher`` in the namespace (two runs on one mesh in one namespace would steer each other's
robots). After: a child that exited with the divergence code names the robot and the time (from its
diagnostics file); a run whose plant stopped before the end of the duration ended early, whatever
stopped it (a stop from anyone, the launcher's loss), and is never reported as ``ok``.
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import sys
import uuid
from pathlib import Path
from typing import TYPE_CHECKING, Any

from formation.errors import BadInput, Diverged
from formation.net.ports import LOOPBACK
from formation.scenario import Scenario

if TYPE_CHECKING:
    from formation.net.bus import Bus

    from .launcher import Child, Launcher

OTHER_LAUNCHER_WAIT_S = 0.5  # how long a liveliness query for another launcher waits for replies


def check_out_dir(out: Path) -> None:
    """Create ``out`` and prove it is writable, or a one-line BadInput naming it."""
    probe = Path(out) / f".write-test-{uuid.uuid4().hex[:8]}"
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise BadInput(f"--out {out}: cannot write there ({exc.strerror or exc})") from None


def check_port_free(port: int) -> None:
    """A one-line BadInput when ``port`` on the loopback address is already taken."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((LOOPBACK, port))
        except OSError as exc:
            raise BadInput(f"--port {port}: cannot listen on {LOOPBACK}:{port} ({exc.strerror or exc})") from None


def other_launcher(bus: Bus) -> bool:
    """True when a launcher already holds ``alive/launcher`` in this namespace (ask before declaring ours)."""
    replies = bus.session.liveliness().get(bus.keys.alive("launcher"), timeout=OTHER_LAUNCHER_WAIT_S)
    return any(getattr(r, "ok", None) is not None for r in replies)


def refusal(namespace: str) -> str:
    return (
        f"namespace {namespace!r} already has a launcher (another run is in it on this mesh): "
        "refusing to start a second one; choose another --namespace"
    )


def start_v2_fields(scenario: Scenario) -> dict[str, Any]:
    """What a version 2 ``start`` carries beyond version 1: the run's duration and rates."""
    r = scenario.rates
    return {
        "duration_s": float(scenario.duration_s),
        "physics_hz": r.physics_hz,
        "sensor_hz": r.sensor_hz,
        "control_hz": r.control_hz,
    }


def start_fields(t0_wall_s: float, clock: str, roles: list[str], scenario: Scenario | None) -> dict[str, Any]:
    """The ``start`` the launcher (and ``formation start``) sends: ``roles`` plus ``launcher`` itself, and
    with the scenario the version 2 fields (without it only a version 1 start is complete)."""
    fields: dict[str, Any] = {"t0_wall_s": t0_wall_s, "clock": clock, "roles": [*roles, "launcher"]}
    if scenario is not None:
        fields.update(start_v2_fields(scenario))
    return fields


def stop_fields(reason: str) -> dict[str, Any]:
    """The ``stop`` the launcher sends: ``end``, ``interrupted`` or a failure's first line."""
    return {"reason": reason.splitlines()[0] if reason else reason}


def read_diag(out: Path, name: str) -> dict[str, Any]:
    f = Path(out) / "diag" / f"{name}.json"
    try:
        return json.loads(f.read_text())
    except (OSError, ValueError):
        return {}


def divergence_of(launcher: Launcher, child: Child) -> dict[str, Any]:
    """What diverged in ``child`` (robot, t_s, what, message), from its diagnostics file or its log."""
    for name in getattr(child, "diag_names", [child.name]):
        d = read_diag(launcher.out, name).get("diverged")
        if isinstance(d, dict):
            return d
    line = next((x for x in reversed(child.tail) if "diverged" in x), "")
    return {"robot": None, "t_s": None, "what": "", "message": line.strip() or f"{child.name} diverged"}


def divergence_text(child: Child, d: dict[str, Any]) -> str:
    robot = d.get("robot")
    t = d.get("t_s")
    who = f"robot {robot}" if robot is not None else child.name
    when = f" at t = {t:.3f} s" if isinstance(t, (int, float)) else ""
    return f"diverged: {who}{when} ({d.get('message') or child.name})"


def ended_early(launcher: Launcher) -> str | None:
    """Why the run ended before its duration (None: it ran to the end), from the plant's diagnostics."""
    s = launcher.scenario
    for c in launcher.children:
        if not c.role.startswith("plant"):
            continue
        d = read_diag(launcher.out, c.name)
        t = d.get("sim_time_s")
        if not isinstance(t, (int, float)):
            return f"{c.name} wrote no diagnostics: the run's end is unknown"
        if t < s.duration_s - 0.5 / s.rates.physics_hz:
            why = d.get("stop_reason") or "no reason given"
            return f"the run ended early at t = {t:.3f} s of {s.duration_s:g} s ({c.name}: {why})"
    return None


def run_exit(launcher: Launcher) -> str:
    """metrics.json's ``run.exit``: diverged, failed, interrupted or ok (only for a complete run)."""
    if launcher.diverged is not None:
        return "diverged"
    if launcher.failure or launcher.monitor_failure:
        return "failed"
    if launcher.interrupted:
        return "interrupted"
    return "ok"


def exit_code(launcher: Launcher) -> int | None:
    """The divergence's exit code when the run diverged (None: decided elsewhere)."""
    return Diverged.exit_code if launcher.diverged is not None else None


def summary_line(metrics: dict[str, Any], out: Path) -> str:
    """The launcher's last line: indices and final E, ``n/a`` where a diverged run has none."""

    def num(v: Any, digits: int) -> str:
        return f"{v:.{digits}f}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"

    from formation.tools.analysis.conventions import short_label

    idx = (metrics.get("indices") or {}).get("paper") or {}
    period = metrics.get("sample_period_s")
    return (
        f"RMSE {num(idx.get('RMSE'), 4)}  ISE {num(idx.get('ISE'), 1)}  IAE {num(idx.get('IAE'), 1)}  "
        f"final E {num(metrics.get('final_E'), 4)} m  "
        f"{short_label('paper', period if isinstance(period, (int, float)) else None)} -> {out}/metrics.json"
    )


def _rerun_cli() -> str | None:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else shutil.which("rerun")


def repair_recording(launcher: Launcher) -> str | None:
    """A monitor that died leaves ``recording.rrd`` without its footer (``rerun rrd verify`` refuses
    it). Rewrite it with ``rerun rrd merge`` (same chunks, a footer): it then holds the run up to the
    monitor's last flush (at most the recorder's flush interval, 10 s, before it died). Returns what
    was done, for metrics.json (None: nothing to do)."""
    if launcher.monitor_failure is None:
        return None
    path = launcher.out / "recording.rrd"
    if not path.exists():
        return None
    cli = _rerun_cli()
    if cli is None:
        return "incomplete: the monitor died and no rerun command was found to repair the recording"
    tmp = path.with_suffix(".repaired.rrd")
    done = subprocess.run([cli, "rrd", "merge", str(path), "-o", str(tmp)], capture_output=True, text=True)
    if done.returncode != 0 or not tmp.exists():
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        return f"incomplete: the monitor died and the repair failed ({tail[0]})"
    tmp.replace(path)
    return "repaired: the monitor died; the recording holds the run up to its last flush"
