"""Runs and recordings shared by the recording tests (built once per test module)."""

from __future__ import annotations

from pathlib import Path

from formation import scenario as scenario_mod
from formation.results import RunRecord
from formation.simulation import simulate
from formation.tools.recording import TeamRecorder

DURATION_S = 2.0


def short_run(duration_s: float = DURATION_S) -> RunRecord:
    return simulate(scenario_mod.load("paper-100hz").with_overrides(duration_s=duration_s))


def stream(record: RunRecord, path: Path, **kwargs) -> Path:
    """The run fed row by row, as the monitor feeds a live run."""
    with TeamRecorder(record.scenario, path=path, **kwargs) as rec:
        rec.set_link_health({e: "fresh" for e in rec.edges})
        for k in range(len(record.t)):
            rec.log_ground_truth(record.t[k], record.states[k], record.errors[k])
        for k in range(len(record.t_control)):
            rec.log_control(record.t_control[k], record.torques[k], record.u[k], record.S[k], record.rho[k])
    return path
