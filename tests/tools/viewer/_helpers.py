"""Shared by the viewer tests: a small run directory, the Vulkan skip, and tracking of the rerun
processes a test starts (each leads its own process group)."""

from __future__ import annotations

import glob
import os
from pathlib import Path

import psutil
import pytest

from formation import scenario as scenario_mod
from formation.simulation import simulate
from formation.tools.recording import record_run
from formation.tools.viewer import processes

ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


def make_run_dir(path: Path, duration_s: float = 2.0) -> Path:
    """A run directory holding a recording of paper-100hz."""
    record = simulate(scenario_mod.load("paper-100hz").with_overrides(duration_s=duration_s))
    record_run(record, path / "recording.rrd")
    return path


def _vulkan_icds() -> list[str]:
    env = [p for var in ("VK_DRIVER_FILES", "VK_ICD_FILENAMES") for p in os.environ.get(var, "").split(os.pathsep)]
    return [p for p in env if p and os.path.exists(p)] + [f for d in ICD_DIRS for f in glob.glob(f"{d}/*.json")]


needs_vulkan = pytest.mark.skipif(
    not _vulkan_icds(),
    reason="no Vulkan driver (no ICD file under /usr/share/vulkan/icd.d): Rerun's headless viewer cannot render; "
    "install the Debian package mesa-vulkan-drivers",
)


def group_alive(pgid: int) -> list[int]:
    """Pids of live (non-zombie) processes in the process group ``pgid``."""
    alive = []
    for proc in psutil.process_iter(["status"]):
        try:
            if os.getpgid(proc.pid) == pgid and proc.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(proc.pid)
        except (ProcessLookupError, psutil.Error):
            pass
    return alive


def track_started(monkeypatch) -> list[int]:
    """Pids of the viewers started through processes._Viewer from now on."""
    pids: list[int] = []
    original = processes._Viewer.__init__

    def init(self, *args, **kwargs):
        original(self, *args, **kwargs)
        pids.append(self.pid)

    monkeypatch.setattr(processes._Viewer, "__init__", init)
    return pids


def assert_all_ended(pids: list[int]) -> None:
    for pid in pids:
        assert not group_alive(pid), f"rerun processes of group {pid} still running: {group_alive(pid)}"


def make_wall_clock_recording(path: Path, duration_s: float = 15.0) -> Path:
    """A recording shaped like the monitor's of a wall-clock run with a live viewer: wall_time on
    every row (10 ms of wall clock per sample), processes coming up before the run and going away
    after it, and many small chunks (25 rows: the live flush), which is what made the viewer draw an
    empty Team panel while it fetched them."""
    from formation.tools.recording import TeamRecorder

    record = simulate(scenario_mod.load("paper-100hz").with_overrides(duration_s=duration_s))
    clock = {"ns": 1_797_000_000_000_000_000}
    roles = ("plant", "leader", *(f"agent/{f.id}" for f in record.scenario.followers), "monitor")
    with TeamRecorder(
        record.scenario,
        path=path,
        wall_time=True,
        wall_clock_ns=lambda: clock["ns"],
        flush_rows=25,
        flush_interval_s=1e9,
    ) as rec:
        for role in roles:
            rec.log_process(0.0, role, True)
        clock["ns"] += 700_000_000  # the launcher's barrier
        for k in range(len(record.t)):
            clock["ns"] += 10_000_000
            t = float(record.t[k])
            if k % 10 == 0:
                rec.log_links(t, {e: "fresh" for e in rec.edges}, {e: 0.4 for e in rec.edges})
                rec.log_plant_timing(t, 0.1, 0)
            rec.log_ground_truth(t, record.states[k], record.errors[k])
            rec.log_control(record.t_control[k], record.torques[k], record.u[k], record.S[k], record.rho[k])
        clock["ns"] += 300_000_000
        for role in roles:
            rec.log_process(float(record.t[-1]), role, False)
    return path
