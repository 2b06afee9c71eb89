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
from collections.abc import Iterable
from typing import Any, Protocol

from formation.errors import Diverged, LockstepTimeout
from formation.messages import SensorSample, SharedState
from formation.net import wire
from formation.net.inbox import Arrival, Kind
from formation.net.shell import ProcessShell
from formation.schedule import Schedule
from formation.stats import percentile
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

    def step(self, step: int) -> ControlStep: ...

    def diagnostics(self) -> dict[str, Any]: ...


class ControlLoop:
    """Feeds ``core`` (robot ``core.robot``, hearing from ``core.hears``) from the bus and steps it per tick."""

    def __init__(self, shell: ProcessShell, core: ControlCore):
        self.shell = shell
        self.robot = robot = core.robot
        self.hears = hears = tuple(core.hears)
        self.core = core
        self.sched = Schedule.of(shell.scenario)
        self.lockstep_timeout_s = shell.options.lockstep_timeout_s
        bus = shell.bus
        self.send_cmd = bus.publisher(bus.keys.cmd(robot))
        self.send_share = bus.publisher(bus.keys.share(robot))
        self.send_diag = bus.publisher(bus.keys.diag(shell.role), realtime=False)
        bus.subscribe(bus.keys.sensor(robot), "sensor", shell.inbox.handler(Kind.SENSOR, robot))
        for j in hears:
            bus.subscribe(bus.keys.share(j), "share", shell.inbox.handler(Kind.SHARE, j))
        # Lockstep: when a sensor sample is taken at every control instant, that sample tells the
        # tick has come; otherwise the plant's clock message does.
        self.sample_is_clock = self.sched.samples_are_clock
        if shell.clock == "lockstep" and not self.sample_is_clock:
            bus.subscribe(bus.keys.clock, "clock", shell.inbox.handler(Kind.CLOCK))
        # lockstep: raw messages wait here until the tick that may receive them
        self.raw_samples: dict[int, SensorSample] = {}
        self.raw_shares: dict[int, dict[int, SharedState]] = {j: {} for j in hears}
        self.fed_share_step = {j: -1 for j in hears}
        self.newest_sample_step = -1  # the newest sample seen
        self.newest_tick_sample = -1  # wall clock: the newest sample taken at a control instant
        self.clock_steps: deque[int] = deque()
        self.ticks_done = 0
        self.ticks_skipped = 0  # wall clock: a newer sample was already there
        self.wrong_sender = 0
        self.ages: dict[int, deque[float]] = {j: deque(maxlen=100_000) for j in hears}
        self.compute_s: deque[float] = deque(maxlen=100_000)
        self.t0: float | None = None  # wall clock: the run's start instant
        self.current_step = 0  # lockstep: the tick being waited for
        self.diverged: dict[str, Any] | None = None  # what diverged (robot, t_s, what, message)

    # ------------------------------------------------------------ inputs
    def _plausible(self, arrival: Arrival) -> bool:
        """A step outside the run, or further ahead than any sender can be, is a bad message (counted)."""
        step = arrival.fields["step"]
        if self.t0 is not None:  # wall clock: nobody is more than half a second ahead of the clock
            limit = (time.time() - self.t0 + 0.5) * self.sched.physics_hz
        else:  # lockstep: the plant and the neighbours are at most a share period ahead of this loop
            limit = self.current_step + 2 * self.sched.control_steps * self.sched.share_every
        if 0 <= step <= min(limit, self.sched.total_steps):
            return True
        self.shell.bus.reject(
            "implausible_step", f"{arrival.kind.value} from robot {arrival.fields.get('robot')} with step {step}"
        )
        return False

    def _take(self, arrivals: Iterable[Arrival], feed: bool) -> None:
        """Sort received messages; with ``feed`` (wall clock) hand them to the core at once."""
        for a in arrivals:
            if not self._plausible(a):
                continue
            if a.kind is Kind.CLOCK:
                self.clock_steps.append(a.fields["step"])
                continue
            if a.fields["robot"] != a.sender:  # the message names another robot than its key
                self.wrong_sender += 1
                continue
            if a.kind is Kind.SENSOR:
                sample = wire.sensor_from(a.fields)
                self.newest_sample_step = max(self.newest_sample_step, sample.step)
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

    def _run_step(self, k: int, step: int) -> None:
        t0 = time.perf_counter()
        res = self.core.step(step)
        self.compute_s.append(time.perf_counter() - t0)
        try:  # a law gone unstable stops the run now, loudly, instead of being refused by every receiver
            check_step(res, self.role)
        except Diverged as exc:
            self.diverged = exc.as_dict()
            self.send_diag("diag", {"role": self.role, "body": self.diagnostics()})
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
        sched = self.sched
        timeout = self.lockstep_timeout_s
        for k, step in sched.control_ticks():
            self.current_step = step
            want_sample = sched.latest_sensor_step(step)
            want_share = sched.expected_share_step(k)
            deadline = time.monotonic() + timeout
            while True:
                if self.shell.stopping:
                    return
                have_clock = self.sample_is_clock or any(c >= step for c in self.clock_steps)
                missing = self._missing(want_sample, want_share)
                if have_clock and not missing:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    what = missing if have_clock else [f"clock for step {step}", *missing]
                    raise LockstepTimeout(
                        f"{self.shell.role}: tick {k} (t = {sched.seconds(step):.3f} s) waited "
                        f"{timeout:g} s for: {', '.join(what)}"
                    )
                self._take(self.shell.inbox.drain(min(left, 0.5), want=len(missing) or 1), feed=False)
            while self.clock_steps and self.clock_steps[0] <= step:
                self.clock_steps.popleft()
            self._feed_until(step)
            self._run_step(k, step)
            if (k + 1) % sched.ticks_per_second == 0:  # once per simulated second
                self.send_diag("diag", {"role": self.shell.role, "body": self.diagnostics()})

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
        self.t0 = t0
        sched = self.sched
        event_driven = sched.samples_are_clock
        h = sched.control_period_s
        end_wall = t0 + sched.ticks * h + 1.0
        next_diag = time.time() + DIAG_PERIOD_S
        k_next = 0
        while k_next < sched.ticks and not self.shell.stopping:
            now = time.time()
            if now > end_wall:
                log.warning("%s: run time over with %d of %d ticks done", self.shell.role, k_next, sched.ticks)
                break
            if event_driven:
                # a control step runs on the arrival of the sample taken at a control instant
                self._take(self.shell.inbox.drain(min(0.1, max(0.0, end_wall - now))), feed=True)
                newest = self.newest_tick_sample  # the sample taken at the control instant itself
                if newest >= sched.tick_step(k_next):
                    k = sched.tick_of(newest)
                    self.ticks_skipped += k - k_next
                    self._run_step(k, sched.tick_step(k))
                    k_next = k + 1
            else:
                tick_wall = t0 + k_next * h
                self._take(self.shell.inbox.drain(max(0.0, tick_wall - now)), feed=True)
                if time.time() >= tick_wall:
                    k = max(k_next, int((time.time() - t0) / h))
                    self.ticks_skipped += k - k_next
                    self._run_step(k, sched.tick_step(k))
                    k_next = k + 1
            if time.time() >= next_diag:
                self.send_diag("diag", {"role": self.shell.role, "body": self.diagnostics()})
                next_diag = time.time() + DIAG_PERIOD_S

    # ------------------------------------------------------------ reporting
    def diagnostics(self) -> dict[str, Any]:
        """This loop's and its core's figures (JSON-ready: string keys)."""

        def us(values: deque[float], q: float) -> float:
            return (percentile(values, q) or 0.0) * 1e6

        def ms(values: deque[float], q: float) -> float:
            return (percentile(values, q) or 0.0) * 1e3

        return {
            "role": self.shell.role,
            "robot": self.robot,
            "clock": self.shell.clock,
            "ticks_done": self.ticks_done,
            "ticks_skipped": self.ticks_skipped,
            "wrong_sender": self.wrong_sender,
            "compute_us_p50": us(self.compute_s, 50),
            "compute_us_p99": us(self.compute_s, 99),
            "input_age_ms": {
                str(j): {"p50": ms(a, 50), "p99": ms(a, 99), "max": max(a) * 1e3 if a else None}
                for j, a in self.ages.items()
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
        start = self.shell.wait_start()
        if start is None:
            return 0
        if self.shell.clock == "lockstep":
            self.run_lockstep()
        else:
            self.run_wall(start.t0_wall_s)
        log.info("%s done: %d ticks (%s)", self.shell.role, self.ticks_done, self.shell.stop_reason or "end of run")
        return 0
