"""Before a wall-clock run: can this machine pace the scenario's rates at all?

A wall-clock run that cannot keep up does not fail cleanly: ticks come late, the sampled laws see a
period many times the designed one, and the team can diverge (``formation scenario show paper``, 1 kHz
control, on two cores). So the launcher asks first. The CPU one control tick costs is

    compute  (measured here: a few hundred in-process ticks of this scenario, its laws and the
              physics steps of one control period, CPU time of this process)
  + transport (known, per tick: NETWORK_CPU_PER_PROCESS_TICK_S per process, for its loop's wake-ups,
              its session and its threads, plus CPU_PER_PUBLICATION_S per message the team publishes,
              for its encoding, its deliveries and every receiver's decoding and queueing)

Processes are counted as the launcher groups them (several agents per process for large teams), and
messages from the scenario's rates (every robot's sensor sample, command and share).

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

from .grouping import OTHER_PROCESSES  # plant, leader, monitor

# Fitted to `formation bench loop --profile` (docs/benchmarks.md, 2-core development machine, wall
# clock, CPU of every process and thread counted from the run's start): the paper team (6 robots, 8
# processes, 18 publications a tick) costs 6.1 ms a tick in all, a 20-robot team in the same 8
# processes (4 agents each, 60 publications) 10.9 ms; the in-process compute of one tick
# (compute_cost_s) is 0.38 and 1.10 ms. The two equations 8 p + 18 m = 5.72 ms and 8 p + 60 m = 9.80 ms
# give m = 0.097 ms per publication and p = 0.50 ms per process and tick.
NETWORK_CPU_PER_PROCESS_TICK_S = 0.50e-3
CPU_PER_PUBLICATION_S = 0.097e-3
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
    messages_per_tick: float = 0.0  # publications of the whole team per control tick
    robots: int = 0  # robots of the team (0: unknown)

    @property
    def cpu_s_per_tick(self) -> float:
        return self.compute_s_per_tick + self.transport_s_per_tick

    @property
    def load(self) -> float:
        """Fraction of this machine's cores the run needs (1.0: all of them, all the time)."""
        return self.cpu_s_per_tick * self.control_hz / self.cores

    def load_at(self, rate_hz: int) -> float:
        """The load with sensor_hz = control_hz = share_hz = ``rate_hz``: the messaging per tick as
        at three messages per robot, the compute per simulated second as now (physics at physics_hz
        dominates it; fewer law steps make this an upper bound)."""
        per_tick = self.transport_s_per_tick
        if self.robots:
            per_tick += (3 * self.robots - self.messages_per_tick) * CPU_PER_PUBLICATION_S
        return (per_tick * rate_hz + self.compute_s_per_tick * self.control_hz) / self.cores

    def fastest_rate_hz(self, rates: tuple[int, ...], load: float = WARN_LOAD) -> int | None:
        """The highest of ``rates`` (for sensor, control and shares alike) whose load stays within
        ``load`` (None: not even the lowest)."""
        fit = [r for r in rates if self.load_at(r) <= load]
        return max(fit) if fit else None

    def message(self, scenario: Scenario) -> str:
        per_tick_ms = self.cpu_s_per_tick * 1e3
        budget_ms = self.cores / self.control_hz * 1e3
        rates = tuple(r for r in range(1, scenario.rates.physics_hz + 1) if scenario.rates.physics_hz % r == 0)
        lower = self.fastest_rate_hz(tuple(r for r in rates if r < self.control_hz))
        rate_fix = (
            f"lower control_hz (sensor_hz, control_hz and share_hz at {lower} Hz: this machine paces about that)"
            if lower
            else "lower control_hz"
        )
        followers = len(scenario.followers)
        if self.processes > OTHER_PROCESSES + 1 and followers > 1:
            # every agent in one process: the fewest processes the team can have
            fewest = dataclasses.replace(
                self,
                processes=OTHER_PROCESSES + 1,
                transport_s_per_tick=self.transport_s_per_tick
                - (self.processes - OTHER_PROCESSES - 1) * NETWORK_CPU_PER_PROCESS_TICK_S,
            )
            if fewest.load <= REFUSE_LOAD:
                rate_fix += f", or fewer processes (--agents-per-process {followers}: {fewest.processes} processes)"
        return (
            f"{self.control_hz} Hz control in wall-clock time needs ~{per_tick_ms:.1f} ms CPU per tick "
            f"({self.processes} processes, {self.messages_per_tick:g} messages), this machine has "
            f"{budget_ms:.1f} ms ({self.cores} cores): use --clock lockstep, or {rate_fix}"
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


def messages_per_tick(scenario: Scenario) -> float:
    """Publications of the team per control tick: every robot's sensor samples (sensor_hz), its
    command (control_hz) and its share (share_hz), over control_hz."""
    r = scenario.rates
    return len(scenario.robot_ids) * (r.sensor_hz + r.control_hz + r.share_hz) / r.control_hz


def estimate(scenario: Scenario, processes: int, cores: int | None = None, compute_s: float | None = None) -> Pacing:
    """The pacing estimate for ``processes`` processes (as grouped); ``compute_s`` (CPU s per tick)
    skips the calibration when known."""
    messages = messages_per_tick(scenario)
    return Pacing(
        control_hz=scenario.rates.control_hz,
        processes=processes,
        cores=cores or available_cores(),
        messages_per_tick=messages,
        robots=len(scenario.robot_ids),
        compute_s_per_tick=compute_cost_s(scenario) if compute_s is None else compute_s,
        transport_s_per_tick=processes * NETWORK_CPU_PER_PROCESS_TICK_S + messages * CPU_PER_PUBLICATION_S,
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
