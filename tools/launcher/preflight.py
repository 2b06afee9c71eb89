"""Before a wall-clock run: can this machine pace the scenario's rates at all?

A wall-clock run that cannot keep up does not fail cleanly: ticks come late, the sampled laws see a
period many times the designed one, and the team can diverge (``formation scenario show paper``, 1 kHz
control, on two cores). So the launcher asks first. The CPU one control tick costs is

    compute  (measured here: a few hundred in-process ticks of this scenario, its laws and the
              physics steps of one control period, CPU time of this process)
  + transport (known: every process's share of Zenoh callbacks, message encoding and loop wake-ups,
              NETWORK_CPU_PER_PROCESS_TICK_S per process and tick)

and the load is that times ``control_hz``, over the cores this process may use. Above
:data:`REFUSE_LOAD` the run is refused (the cores are not enough even with perfect scheduling);
above :data:`WARN_LOAD` it runs with a warning (eight Python processes on two cores are scheduled
late well before the cores are full). Both messages say the fix: ``--clock lockstep`` (deterministic,
as fast as the CPU allows) or a lower ``control_hz``.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass

from formation.errors import BadInput, FormationError
from formation.scenario import Scenario

# Measured on the 2-core development machine (2026-12, loaded: load average about 5): `formation run
# --duration 5` minus `--duration 1` of paper-100hz used 2.56 s of CPU for 400 ticks in all eight
# processes, 6.4 ms a tick, of which 0.8 ms is the in-process compute: about 0.7 ms per process and tick.
NETWORK_CPU_PER_PROCESS_TICK_S = 0.7e-3
CALIBRATION_TICKS = 200  # measured ticks (after WARMUP_TICKS): 0.05-0.2 s of CPU for the built-ins
WARMUP_TICKS = 20
WARN_LOAD = 0.5  # fraction of the cores
REFUSE_LOAD = 1.0


@dataclass(frozen=True)
class Pacing:
    """The estimate for one scenario on this machine."""

    control_hz: int
    processes: int
    cores: int
    compute_s_per_tick: float  # in-process: laws and physics of one control period, CPU s
    transport_s_per_tick: float  # every process's messaging share, CPU s

    @property
    def cpu_s_per_tick(self) -> float:
        return self.compute_s_per_tick + self.transport_s_per_tick

    @property
    def load(self) -> float:
        """Fraction of this machine's cores the run needs (1.0: all of them, all the time)."""
        return self.cpu_s_per_tick * self.control_hz / self.cores

    def fastest_rate_hz(self, rates: tuple[int, ...], load: float = WARN_LOAD) -> int | None:
        """The highest of ``rates`` whose load stays within ``load`` (None: not even the lowest)."""
        fit = [r for r in rates if self.cpu_s_per_tick * r / self.cores <= load]
        return max(fit) if fit else None

    def message(self, scenario: Scenario) -> str:
        per_tick_ms = self.cpu_s_per_tick * 1e3
        budget_ms = self.cores / self.control_hz * 1e3
        rates = tuple(r for r in range(1, scenario.rates.physics_hz + 1) if scenario.rates.physics_hz % r == 0)
        lower = self.fastest_rate_hz(tuple(r for r in rates if r < self.control_hz))
        rate_fix = f"lower control_hz (this machine paces about {lower} Hz)" if lower else "lower control_hz"
        return (
            f"{self.control_hz} Hz control in wall-clock time needs ~{per_tick_ms:.1f} ms CPU per tick "
            f"({self.processes} processes), this machine has {budget_ms:.1f} ms ({self.cores} cores): "
            f"use --clock lockstep, or {rate_fix}"
        )


def available_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def compute_cost_s(scenario: Scenario, ticks: int = CALIBRATION_TICKS) -> float:
    """CPU seconds of one control tick of the whole team in this process (laws + physics steps)."""
    from formation.simulation import simulate

    hz = scenario.rates.control_hz

    def timed(n: int) -> float:
        s = dataclasses.replace(scenario, duration_s=n / hz)
        t0 = time.process_time()
        simulate(s)
        return time.process_time() - t0

    try:
        timed(WARMUP_TICKS)  # imports, first allocations
        return timed(ticks) / ticks
    except (FormationError, ArithmeticError, ValueError):
        # a scenario that diverges within the calibration: count the transport alone (a lower bound);
        # the run itself will say what diverged, and when
        return 0.0


def estimate(scenario: Scenario, processes: int, cores: int | None = None, compute_s: float | None = None) -> Pacing:
    """The pacing estimate; ``compute_s`` (CPU s per tick) skips the calibration when known."""
    return Pacing(
        control_hz=scenario.rates.control_hz,
        processes=processes,
        cores=cores or available_cores(),
        compute_s_per_tick=compute_cost_s(scenario) if compute_s is None else compute_s,
        # per process, or per robot when agents share a process (their messages cost all the same)
        transport_s_per_tick=max(processes, len(scenario.robot_ids) + 2) * NETWORK_CPU_PER_PROCESS_TICK_S,
    )


def check_pacing(scenario: Scenario, clock: str, processes: int, say=print, pacing: Pacing | None = None) -> None:
    """Refuse (BadInput, exit 2, one line) a wall-clock run this machine cannot pace; warn near it.

    Lockstep runs are never refused: they take the time they need.
    """
    if clock != "wall":
        return
    p = pacing or estimate(scenario, processes)
    if p.load > REFUSE_LOAD:
        raise BadInput(p.message(scenario))
    if p.load > WARN_LOAD:
        loadavg = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
        busy = f"; the machine is already busy (load average {loadavg:.1f})" if loadavg > 0.5 * p.cores else ""
        say(f"WARNING: {p.message(scenario)}; it may not keep up ({100 * p.load:.0f}% of the cores{busy})")
