"""The control-loop shell shared by ``formation agent`` and ``formation leader``.

A robot's on-board computer: it reads its own robot's sensor messages and the shared states of
the robots it hears from, runs a core object once per control period, publishes the wheel command
for its robot and (at ``share_hz``) its own shared state.

- wall clock: a control step runs when the robot's sensor sample for a control instant arrives
  (as a real robot's loop runs on fresh odometry), with whatever neighbour data has arrived; if
  the sensor rate is not a multiple of the control rate, a timer runs it on the latest sample.
- lockstep: a control step runs on the plant's ``clock`` message for the tick, once the sensor
  sample and every neighbour's share that the tick uses have arrived (the share made at the
  latest share tick before this one), so the run repeats the in-process simulation exactly.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Protocol

from formation.errors import Diverged, LockstepTimeout
from formation.messages import SensorSample, SharedState
from formation.net import wire
from formation.net.inbox import Arrival, Kind
from formation.net.shell import ProcessShell
from formation.schedule import Schedule
from formation.spool import HEAP_TRIMMER
from formation.stats import LIVE_WINDOW, newest, percentile
from formation.team import ControlStep
from formation.team.divergence import check_step

log = logging.getLogger("formation.control")

DIAG_PERIOD_S = 1.0


class ControlCore(Protocol):
    """What the loop runs: a :class:`~formation.team.FollowerCore` or a :class:`~formation.team.LeaderCore`."""

    robot: int
    hears: tuple[int, ...]

    def receive_sensor(self, sample: SensorSample) -> None: ...

    def receive_share(self, share: SharedState) -> None: ...

    def step(self, step: int, deliver_until_s: float | None = None) -> ControlStep: ...

    def diagnostics(self) -> dict[str, Any]: ...


def run_on_clock(shell: ProcessShell, run_lockstep: Callable[[], None], run_wall: Callable[[float], None]) -> bool:
    """Wait for the start, then run on the shell's clock (``run_wall`` gets the start's t0, epoch s).
    False when the process stopped before a start came (nothing ran)."""
    start = shell.wait_start()
    if start is None:
        return False
    if shell.clock == "lockstep":
        run_lockstep()
    else:
        run_wall(start.t0_wall_s)
    return True


class ControlLoop:
    """Feeds ``core`` (robot ``core.robot``, hearing from ``core.hears``) from the bus and steps it per tick."""

    def __init__(self, shell: ProcessShell, core: ControlCore, role: str | None = None, inbox: Any = None):
        """``role`` (default the shell's): the role this loop's messages and diagnostics go out under;
        ``inbox`` (default the shell's): what its subscriptions queue into. A process hosting several
        agents (:mod:`formation.net.agent_host`) gives each loop its agent's role and a tagged inbox."""
        self.shell = shell
        self.role = role = role or shell.role
        inbox = inbox if inbox is not None else shell.inbox
        self.robot = robot = core.robot
        self.hears = hears = tuple(core.hears)
        self.core = core
        self.sched = Schedule.of(shell.scenario)
        self.lockstep_timeout_s = shell.options.lockstep_timeout_s
        bus = shell.bus
        as_role = {} if role == shell.role else {"sender": role}
        self.send_cmd = bus.publisher(bus.keys.cmd(robot), **as_role)
        self.send_share = bus.publisher(bus.keys.share(robot), **as_role)
        self.send_diag = bus.publisher(bus.keys.diag(role), realtime=False, **as_role)
        bus.subscribe(bus.keys.sensor(robot), "sensor", inbox.handler(Kind.SENSOR, robot))
        for j in hears:
            bus.subscribe(bus.keys.share(j), "share", inbox.handler(Kind.SHARE, j))
        # Lockstep: when a sensor sample is taken at every control instant, that sample tells the
        # tick has come; otherwise the plant's clock message does.
        self.sample_is_clock = self.sched.samples_are_clock
        if shell.clock == "lockstep" and not self.sample_is_clock:
            bus.subscribe(bus.keys.clock, "clock", inbox.handler(Kind.CLOCK))
        # lockstep: raw messages wait here until the tick that may receive them
        self.raw_samples: dict[int, SensorSample] = {}
        self.raw_shares: dict[int, dict[int, SharedState]] = {j: {} for j in hears}
        self.fed_share_step = {j: -1 for j in hears}
        self.newest_sample_step = -1  # the newest sample seen
        self.newest_sample_t_s = -1.0  # its instant (s; off the grid for a bridge's odometry)
        self.newest_tick_sample = -1  # wall clock: the newest sample taken at a control instant
        self.clock_steps: deque[int] = deque()
        self.ticks_done = 0
        self.ticks_skipped = 0  # wall clock: a newer sample was already there
        self.ticks_on_deadline = 0  # wall clock: ticks run at their deadline, on an older sample
        self.off_grid = False  # wall clock: this robot's samples come off the sensor grid (a bridge's odometry)
        self.wrong_sender = 0
        self.ages: dict[int, deque[float]] = {j: deque(maxlen=100_000) for j in hears}
        self.compute_s: deque[float] = deque(maxlen=100_000)
        self.t0: float | None = None  # wall clock: the run's start instant
        self.current_step = 0  # lockstep: the tick being waited for
        self.diverged: dict[str, Any] | None = None  # what diverged (robot, t_s, what, message)
        self.k_next = 0  # wall clock: the next tick to run
        self.next_diag_s = 0.0  # wall clock: when the next diagnostics go out

    # ------------------------------------------------------------ inputs
    def _take(self, arrivals: Iterable[Arrival], feed: bool) -> None:
        """Sort received messages; with ``feed`` (wall clock) hand them to the core at once."""
        # Steps beyond the schedule never get here: the bus's admission refused and counted them
        # (future_step; formation/net/admission.py), before the inbox.
        for a in arrivals:
            if a.kind is Kind.CLOCK:
                self.clock_steps.append(a.fields["step"])
                continue
            if a.fields["robot"] != a.sender:  # the message names another robot than its key
                self.wrong_sender += 1
                continue
            if a.kind is Kind.SENSOR:
                sample = wire.sensor_from(a.fields)
                if sample.step > self.newest_sample_step:
                    self.newest_sample_step, self.newest_sample_t_s = sample.step, sample.t_s
                if sample.step % self.sched.sensor_steps:
                    self.off_grid = True
                if self.sched.is_tick(sample.step):
                    self.newest_tick_sample = max(self.newest_tick_sample, sample.step)
                if feed:
                    self.core.receive_sensor(sample)
                else:
                    self.raw_samples[sample.step] = sample
            elif a.kind is Kind.SHARE:
                share = wire.share_from(a.fields)
                if feed:
                    self.core.receive_share(share)
                else:
                    self.raw_shares[a.sender][share.step] = share

    def _feed_until(self, step: int) -> None:
        """Lockstep: give the core every sample taken at or before ``step`` and every share made before it,
        in the order they were sent (the in-process simulation's order on each link)."""
        for s in sorted(k for k in self.raw_samples if k <= step):
            self.core.receive_sensor(self.raw_samples.pop(s))
        for j, hist in self.raw_shares.items():
            for s in sorted(k for k in hist if k < step):
                self.core.receive_share(hist.pop(s))
                self.fed_share_step[j] = max(self.fed_share_step[j], s)

    def _run_step(self, k: int, step: int, deliver_until_s: float | None = None) -> None:
        t0 = time.perf_counter()
        res = self.core.step(step, deliver_until_s)
        self.compute_s.append(time.perf_counter() - t0)
        try:  # a law gone unstable stops the run now, loudly, instead of being refused by every receiver
            check_step(res, self.role)
        except Diverged as exc:
            self.diverged = exc.as_dict()
            self.send_diag("diag", {"role": self.role, "body": self.diagnostics(LIVE_WINDOW)})
            raise
        self.shell.bus.admission.known_step(step)  # before the command that lets the plant go on
        self.send_cmd("cmd", wire.command_fields(res.command, res.u))
        if self.sched.shares_at(k):
            self.send_share("share", wire.share_fields(res.share, res.rho))
        for j, age in res.ages_s.items():
            self.ages[j].append(age)
        self.ticks_done += 1

    # ------------------------------------------------------------ lockstep
    def run_lockstep(self) -> None:
        timeout = self.lockstep_timeout_s
        for k, step in self.sched.control_ticks():
            deadline = time.monotonic() + timeout
            while True:
                if self.shell.stopping:
                    return
                missing = self.lockstep_missing(k, step)
                if not missing:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self.lockstep_timeout(k, step, missing)
                self._take(self.shell.inbox.drain(min(left, 0.5), want=len(missing)), feed=False)
            self.lockstep_tick(k, step)

    # The pieces of one lockstep tick, also driven by a process hosting several agents (agent_host.py).
    def lockstep_missing(self, k: int, step: int) -> list[str]:
        """What tick ``k`` (at ``step``) still waits for (empty: it can run)."""
        self.current_step = step
        have_clock = self.sample_is_clock or any(c >= step for c in self.clock_steps)
        missing = self._missing(self.sched.latest_sensor_step(step), self.sched.expected_share_step(k))
        return missing if have_clock else [f"clock for step {step}", *missing]

    def lockstep_timeout(self, k: int, step: int, missing: list[str]) -> LockstepTimeout:
        return LockstepTimeout(
            f"{self.role}: tick {k} (t = {self.sched.seconds(step):.3f} s) waited "
            f"{self.lockstep_timeout_s:g} s for: {', '.join(missing)}"
        )

    def lockstep_tick(self, k: int, step: int) -> None:
        """Run tick ``k`` on what arrived (call once :meth:`lockstep_missing` is empty)."""
        while self.clock_steps and self.clock_steps[0] <= step:
            self.clock_steps.popleft()
        self._feed_until(step)
        self._run_step(k, step)
        if (k + 1) % self.sched.ticks_per_second == 0:  # once per simulated second
            self.send_diag("diag", {"role": self.role, "body": self.diagnostics(LIVE_WINDOW)})
            HEAP_TRIMMER.maybe()

    def _missing(self, want_sample: int, want_share: int | None) -> list[str]:
        """What tick's inputs have not arrived (raw: whether the network's faults let them through is
        decided inside the core, deterministically)."""
        missing = [] if self.newest_sample_step >= want_sample else [f"own sensor sample at step {want_sample}"]
        if want_share is not None:
            for j, hist in self.raw_shares.items():
                if self.fed_share_step[j] < want_share and not any(s >= want_share for s in hist):
                    missing.append(f"share of robot {j} from step {want_share}")
        return missing

    # ------------------------------------------------------------ wall clock
    def run_wall(self, t0: float) -> None:
        self.wall_begin(t0)
        while not self.wall_done and not self.shell.stopping:
            now = time.time()
            if now > self.end_wall_s:
                self.wall_over()
                break
            self._take(self.shell.inbox.drain(max(0.0, self.wall_wake_s(now) - now)), feed=True)
            self.wall_act(time.time())

    # The pieces of the wall-clock loop, also driven by a process hosting several agents (agent_host.py).
    def wall_begin(self, t0: float) -> None:
        self.t0 = t0
        self.k_next = 0
        self.end_wall_s = t0 + self.sched.ticks * self.sched.control_period_s + 1.0
        self.next_diag_s = time.time() + DIAG_PERIOD_S

    @property
    def wall_done(self) -> bool:
        return self.k_next >= self.sched.ticks

    def wall_over(self) -> None:
        log.warning("%s: run time over with %d of %d ticks done", self.role, self.k_next, self.sched.ticks)
        self.k_next = self.sched.ticks

    @property
    def _waits_for_tick_sample(self) -> bool:
        """On-grid samples taken at every control instant (the emulator's): a tick waits for its own
        sample, as in version 1. Running such a tick at its deadline on the previous sample, as the
        contract allows, degraded the paper team on an overloaded machine (samples late by more than
        half a period): the deadline serves off-grid samples and rates that are not aligned."""
        return self.sched.samples_are_clock and not self.off_grid

    def wall_wake_s(self, now: float) -> float:
        """The wall instant (epoch s) by which this loop must look again even if nothing arrives: the
        deadline of the next tick (a sample arriving earlier wakes it anyway)."""
        if self._waits_for_tick_sample:
            return min(now + 0.1, self.end_wall_s)
        return min(self._deadline_s(self.k_next), self.end_wall_s)

    def _deadline_s(self, k: int) -> float:
        """Contract v2: tick ``k`` runs half a control period after its instant at the latest."""
        h = self.sched.control_period_s
        return self.t0 + k * h + 0.5 * h

    def wall_act(self, now: float) -> None:
        """Run the tick that is due, if one is (contract v2, "Time stamps"): tick K runs as soon as a
        sample with ``step >= K`` arrived (a robot side's odometry need not lie on the control grid),
        and at the latest half a control period after its instant, on the newest sample; when late, the
        newest tick due runs and the ones before it are counted as skipped."""
        sched = self.sched
        h = sched.control_period_s
        by_sample = sched.tick_of(self.newest_sample_step) if self.newest_sample_step >= 0 else -1
        late = now >= self._deadline_s(self.k_next) and not self._waits_for_tick_sample
        by_deadline = int((now - self.t0) / h - 0.5) if late else -1
        k = min(max(by_sample, by_deadline), sched.ticks - 1)
        if k >= self.k_next:
            if by_deadline > by_sample:
                self.ticks_on_deadline += 1  # no sample of the tick yet: it ran on an older one
            self.ticks_skipped += k - self.k_next
            # on the newest sample held, also one measured after the tick's instant (off-grid odometry
            # that triggered it): the core is handed what arrived by then, not only by the instant
            self._run_step(k, sched.tick_step(k), self.newest_sample_t_s)
            self.k_next = k + 1
        if now >= self.next_diag_s:
            self.send_diag("diag", {"role": self.role, "body": self.diagnostics(LIVE_WINDOW)})
            self.next_diag_s = now + DIAG_PERIOD_S
            HEAP_TRIMMER.maybe()

    # ------------------------------------------------------------ reporting
    def diagnostics(self, window: int | None = None) -> dict[str, Any]:
        """This loop's and its core's figures (JSON-ready: string keys); latency figures over the
        ``window`` newest values (None: all kept)."""

        compute = newest(self.compute_s, window)
        ages = {j: newest(a, window) for j, a in self.ages.items()}

        def us(values: Sequence[float], q: float) -> float:
            return (percentile(values, q) or 0.0) * 1e6

        def ms(values: Sequence[float], q: float) -> float:
            return (percentile(values, q) or 0.0) * 1e3

        return {
            "role": self.role,
            "robot": self.robot,
            "clock": self.shell.clock,
            "ticks_done": self.ticks_done,
            "ticks_skipped": self.ticks_skipped,
            "ticks_on_deadline": self.ticks_on_deadline,
            "wrong_sender": self.wrong_sender,
            "compute_us_p50": us(compute, 50),
            "compute_us_p99": us(compute, 99),
            "input_age_ms": {
                str(j): {"p50": ms(a, 50), "p99": ms(a, 99), "max": max(a) * 1e3 if a else None}
                for j, a in ages.items()
            },
            "rejected": dict(self.shell.bus.rejected),
            "rejected_by_sender": self.shell.bus.rejected_by_sender(),
            **self.core.diagnostics(),
            **self._divergence_report(),
        }

    def _divergence_report(self) -> dict[str, Any]:
        """``diverged`` and its event (for metrics.json and the monitor's recording), once it happened."""
        if self.diverged is None:
            return {}
        d = self.diverged
        event = {"t_s": d["t_s"], "robot": d["robot"], "kind": "diverged", "text": d["message"]}
        return {"diverged": d, "events": [*self.core.diagnostics().get("events", []), event]}

    def run(self) -> int:
        if run_on_clock(self.shell, self.run_lockstep, self.run_wall):
            log.info("%s done: %d ticks (%s)", self.role, self.ticks_done, self.shell.stop_reason or "end of run")
        return 0
