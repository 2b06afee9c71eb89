"""A run's results, merged by the launcher once every process is gone: ``metrics.json`` = the
monitor's metrics + the real-time and network figures of every process's ``diag/<role>.json``.
When the monitor's results are missing, E(t) and the indices come from the plant's ground truth."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from formation.net.shell import role_file
from formation.results import RunRecord, finite_or_null
from formation.scenario import Scenario

from .safety import run_exit

if TYPE_CHECKING:
    from .launcher import Launcher

# the plant's figures that go into metrics.json's "realtime"
REALTIME_KEYS = (
    "achieved_sensor_hz",
    "overruns",
    "lateness_ms_p50",
    "lateness_ms_p99",
    "lateness_ms_max",
    "loop_latency_ms_p50",
    "loop_latency_ms_p99",
    "loop_latency_ms_max",
    "watchdog_trips",
    "commands_stale",
)


def metrics_from_ground_truth(out: Path, scenario: Scenario) -> dict[str, Any] | None:
    """E(t) and the indices from OUT/ground_truth.npz (no control data: that came from the monitor)."""
    gt_path = Path(out) / "ground_truth.npz"
    if not gt_path.exists():
        return None
    with np.load(gt_path) as gt:
        ids = [int(r) for r in gt["robot_ids"]]
        if any(r not in ids for r in scenario.robot_ids) or len(gt["time"]) == 0:
            return None  # the emulator ran only some robots (the others were bridged), or never started
        order = [ids.index(r) for r in scenario.robot_ids]
        record = RunRecord.from_ground_truth(scenario, gt["time"], gt["states"][:, order])
    m = record.metrics()
    m["source"] = "ground_truth.npz (the monitor's results are missing)"
    return m


def robot_sides_realtime(diag: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The robot sides' real-time figures as one: the emulator's (``plant``), or, when robots are split
    between an emulator and bridges (``plant-1-2``, ``plant-3-4``), the worst of each figure (the
    lowest rate, the largest lateness and latency) and the sums of the counts."""
    sides = [d for name, d in diag.items() if name == "plant" or name.startswith("plant-")]
    if len(sides) <= 1:
        return sides[0] if sides else {}
    out: dict[str, Any] = {}
    for k in ("samples_published", *REALTIME_KEYS):
        values = [d[k] for d in sides if isinstance(d.get(k), (int, float))]
        if not values:
            out[k] = None
        elif k == "achieved_sensor_hz":
            out[k] = min(values)
        elif k in ("samples_published", "overruns", "watchdog_trips", "commands_stale"):
            out[k] = sum(values)
        else:
            out[k] = max(values)
    return out


def robot_sensor_rates(diag: dict[str, dict[str, Any]]) -> dict[str, float]:
    """Per robot, the sensor rate its robot side achieved (samples published per wall second): the
    emulator's one figure for each of its robots, a bridge's own per robot."""
    rates: dict[str, float] = {}

    def plausible(hz: Any) -> bool:  # a hand-started bridge's figures came over the bus: checked
        return isinstance(hz, (int, float)) and not isinstance(hz, bool) and math.isfinite(hz) and 0 <= hz < 1e6

    for name, d in diag.items():
        if not (name == "plant" or name.startswith("plant-")):
            continue
        robots = d.get("robots")
        if isinstance(robots, dict):  # a bridge: figures per robot
            for r, fig in robots.items():
                hz = fig.get("achieved_sensor_hz") if isinstance(fig, dict) else None
                if str(r).isdigit() and plausible(hz):
                    rates[str(r)] = float(hz)
        elif isinstance(robots, list) and plausible(d.get("achieved_sensor_hz")):
            rates.update({str(r): float(d["achieved_sensor_hz"]) for r in robots if str(r).isdigit()})
    return rates


def bridged_sensor_rates(metrics: dict[str, Any], diag: dict[str, dict[str, Any]]) -> None:
    """A bridged run's hardware report: the sensor rate achieved is the robot sides' (per robot, the
    slowest as ``sensor``), not the monitor's rows, where a period without a bridged sample holds the
    previous one; the rows' rate stays as ``sensor_recorded``."""
    rates = robot_sensor_rates(diag)
    achieved = (metrics.get("hardware") or {}).get("rates_achieved_hz")
    if not rates or not isinstance(achieved, dict):
        return
    achieved["sensor_recorded"] = achieved.get("sensor")
    achieved["sensor"] = min(rates.values())
    achieved["sensor_by_robot"] = dict(sorted(rates.items(), key=lambda kv: int(kv[0])))


def merge_results(launcher: Launcher, wall_s: float) -> dict[str, Any] | None:
    """metrics.json = the monitor's metrics + real-time and network figures from every process."""
    path = launcher.out / "metrics.json"
    if path.exists() and launcher.monitor_failure is None:
        metrics = json.loads(path.read_text())
    else:
        metrics = metrics_from_ground_truth(launcher.out, launcher.scenario)
        if metrics is None:
            launcher.say("no metrics.json: neither the monitor nor the plant wrote results")
            return None
        launcher.say("metrics.json computed from the plant's ground truth (the monitor's are missing)")
    external = getattr(launcher, "external_diag", None)
    if external is not None:  # bridges started by hand: their diagnostics as they published them
        external.write(launcher.out)
    names = [n for c in launcher.children for n in c.diag_names]  # a hosting process: one per agent
    names += [role_file(r) for r in launcher.external_roles()]
    diag = {}
    for name in names:
        f = launcher.out / "diag" / f"{name}.json"
        if f.exists():
            diag[name] = json.loads(f.read_text())
    plant = robot_sides_realtime(diag)
    if launcher.bridged:
        bridged_sensor_rates(metrics, diag)
    failure = launcher.failure or launcher.monitor_failure
    metrics["run"] = {
        "clock": launcher.clock,
        "namespace": launcher.namespace,
        "wall_time_s": wall_s,
        "exit": run_exit(launcher),  # "ok" only for a run that reached its end with every process
        "failure": failure,
        "diverged": launcher.diverged,
        "recording": getattr(launcher, "recording_note", None),
        "restarts": dict(launcher.supervisor.restarts) if launcher.supervisor is not None else {},
    }
    if external is not None:  # a hand-started bridge's diagnostics the launcher refused (not plain JSON)
        metrics["run"]["external_diag_refused"] = external.dropped
    period_ms = 1000.0 / launcher.scenario.rates.sensor_hz
    # a hiccup is not a verdict: more than 1 % of the samples late by a period, or a p99 lateness of a
    # whole period, is
    samples = plant.get("samples_published") or 1
    kept_up = launcher.clock != "wall" or (
        (plant.get("overruns") or 0) <= 0.01 * samples and (plant.get("lateness_ms_p99") or 0.0) < period_ms
    )
    if not kept_up:
        launcher.say(
            f"WARNING: the machine did not keep up with real time (plant overruns {plant.get('overruns')}, "
            f"lateness p99 {plant.get('lateness_ms_p99') or 0:.1f} ms against a {period_ms:g} ms period): "
            "this run's numbers say more about the CPU than about the control"
        )
    metrics["realtime"] = {k: plant.get(k) for k in REALTIME_KEYS}
    metrics["realtime"]["kept_up"] = kept_up
    links = {}
    for d in diag.values():
        links.update(d.get("links") or {})
    agents = {name: d for name, d in diag.items() if name.startswith("agent")}
    monitor = metrics.get("monitor") or {}
    metrics["network"] = {
        "links": links,  # per receiving link: sent, delivered, dropped, delayed, delay p50/p99
        "input_age_ms": {name: d.get("input_age_ms") for name, d in agents.items()},
        "safe_stops": {name: d.get("safe_stops") for name, d in agents.items()},
        "stale_inputs_used": {name: d.get("stale_used") for name, d in agents.items()},
        "unused_inputs": {name: d.get("unused_inputs") for name, d in agents.items()},
        # per process: refused messages per reason, and per sender then reason (who sent them)
        "rejected": {
            **{name: d.get("rejected", {}) for name, d in diag.items()},
            "monitor": monitor.get("rejected", {}),
        },
        "rejected_by_sender": {
            **{name: d.get("rejected_by_sender", {}) for name, d in diag.items()},
            "monitor": monitor.get("rejected_by_sender", {}),
        },
        "ticks_skipped": {name: d.get("ticks_skipped") for name, d in diag.items() if "ticks_skipped" in d},
        "stale_policy": launcher.scenario.agent.stale_policy,
        "sample_period_s": 1.0 / launcher.scenario.rates.sensor_hz,
    }
    launcher_events = list(launcher.supervisor.events) if launcher.supervisor is not None else []
    versions = getattr(launcher, "versions", None)  # a robot side that sends wire version 1
    if versions is not None:
        launcher_events += versions.events
    metrics["events"] = sorted(
        [*(ev for d in diag.values() for ev in (d.get("events") or [])), *launcher_events],
        key=lambda ev: ev.get("t_s") if isinstance(ev.get("t_s"), (int, float)) else 0.0,
    )
    path.write_text(json.dumps(finite_or_null(metrics), indent=2) + "\n")
    return metrics
