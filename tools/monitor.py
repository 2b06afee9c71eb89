"""``formation monitor``: listens to everything, commands nothing, computes E(t) and the indices.

It subscribes to every robot's sensor, command and share messages of the namespace and to the
diagnostics, assembles the ground truth of each sensor instant once every robot's sample for it
has arrived, and at the end writes ``metrics.json`` and ``timeseries.npz`` (the schema of
``formation simulate``). It publishes nothing but its liveliness token, so stopping it cannot
change the control.
"""

from __future__ import annotations

import argparse
import logging
import time
from typing import Any

import numpy as np

from formation.formation_error import FormationGeometry
from formation.process import LockstepTimeout, ProcessShell, setup_logging
from formation.results import RunRecord
from formation.schedule import Schedule

log = logging.getLogger("formation.monitor")


class Monitor:
    def __init__(self, shell: ProcessShell):
        self.shell = shell
        s = shell.scenario
        self.scenario = s
        self.sched = Schedule.of(s)
        self.ids = s.robot_ids
        self.row = {r: k for k, r in enumerate(self.ids)}
        self.followers = [f.id for f in s.followers]
        self.geometry = FormationGeometry(s)
        bus = shell.bus
        for kind in ("sensor", "cmd", "share"):
            bus.subscribe(f"{bus.keys.root}/robot/*/{kind}", kind, shell.inbox.handler(kind))
        bus.subscribe(f"{bus.keys.root}/diag/**", "diag", shell.inbox.handler("diag"))
        self.samples: dict[int, dict[int, np.ndarray]] = {}
        self.commands: dict[int, dict[int, dict[str, Any]]] = {}
        self.shares: dict[int, dict[int, dict[str, Any]]] = {}
        self.diag: dict[str, dict[str, Any]] = {}
        self.record = RunRecord.empty(s)
        self.next_sample_step = 0
        self.give_up_steps = s.rates.physics_hz // 2  # 0.5 s
        self.incomplete_samples = 0
        self.share_latency_ms: dict[int, list[float]] = {r: [] for r in self.ids}
        self.last_progress = time.monotonic()

    @property
    def complete(self) -> bool:
        return self.next_sample_step >= self.sched.sensor_samples * self.sched.sensor_steps

    def _take(self, items) -> None:
        for kind, env, f, arrival in items:
            if kind == "diag":
                self.diag[f["role"]] = f["body"]
                continue
            robot = f["robot"]
            if robot not in self.row:
                continue
            if kind == "sensor":
                self.samples.setdefault(f["step"], {})[robot] = np.array(f["state"])
            elif kind == "cmd":
                self.commands.setdefault(f["step"], {})[robot] = f
            else:
                self.shares.setdefault(f["step"], {})[robot] = f
                self.share_latency_ms[robot].append((arrival - env.sent_s) * 1000.0)
        self._assemble()

    def _assemble(self) -> None:
        """Turn complete sensor instants into ground-truth rows, in step order."""
        n = len(self.ids)
        while not self.complete:
            step = self.next_sample_step
            got = self.samples.get(step)
            if got is not None and len(got) == n:
                states = np.array([got[r] for r in self.ids])
                self.record.add_ground_truth(step / self.sched.physics_hz, states, self.geometry.errors(states[:, :2]))
                del self.samples[step]
                self.next_sample_step += self.sched.sensor_steps
                self.last_progress = time.monotonic()
            elif self.shell.clock == "wall" and any(
                s > step + self.give_up_steps and len(v) == n for s, v in self.samples.items()
            ):
                # an instant well after this one is complete: this one lost a sample for good. Only
                # in wall time: callbacks on several threads may deliver one instant's samples out of
                # order, and in lockstep nothing is ever lost.
                self.incomplete_samples += 1
                self.samples.pop(step, None)
                self.next_sample_step += self.sched.sensor_steps
            else:
                break

    def run(self) -> None:
        start = self.shell.wait_start()
        if start is None:
            return
        sched = self.sched
        end_wall = start.t0_wall_s + sched.total_steps / sched.physics_hz + 5.0
        self.last_progress = time.monotonic()
        while not self.complete and not self.shell.stopping:
            self._take(self.shell.inbox.drain(0.2))
            if self.shell.clock == "wall" and time.time() > end_wall:
                log.warning(
                    "monitor: run over with %d sensor instants missing",
                    (sched.sensor_samples * sched.sensor_steps - self.next_sample_step) // sched.sensor_steps,
                )
                break
            if (
                self.shell.clock == "lockstep"
                and time.monotonic() - self.last_progress > self.shell.args.lockstep_timeout
            ):
                raise LockstepTimeout(
                    f"monitor: no complete sensor instant for {self.shell.args.lockstep_timeout:g} s "
                    f"(waiting for step {self.next_sample_step})"
                )
        # collect what is still queued (e.g. the last commands and shares)
        self._take(self.shell.inbox.drain(None))

    def _control_rows(self) -> None:
        zero = np.zeros(2)
        last_s = {r: zero for r in self.followers}
        last_rho = {r: zero for r in self.followers}
        for step in sorted(self.commands):
            cmds = self.commands[step]
            if len(cmds) != len(self.ids):
                continue
            shares = self.shares.get(step, {})
            for r in self.followers:
                if r in shares:
                    last_s[r] = np.array(shares[r]["S"])
                    last_rho[r] = np.array(shares[r]["rho"])
            self.record.t_control.append(step / self.sched.physics_hz)
            self.record.torques.append(np.array([cmds[r]["tau"] for r in self.ids]))
            self.record.u.append(np.array([cmds[r].get("u", zero) for r in self.followers]))
            self.record.S.append(np.array([last_s[r] for r in self.followers]))
            self.record.rho.append(np.array([last_rho[r] for r in self.followers]))

    def _flush_remaining(self) -> None:
        """At the end: keep every complete instant still held back by an earlier incomplete one."""
        n = len(self.ids)
        for step in sorted(self.samples):
            got = self.samples.pop(step)
            if step < self.next_sample_step:
                continue
            if len(got) == n:
                states = np.array([got[r] for r in self.ids])
                self.record.add_ground_truth(step / self.sched.physics_hz, states, self.geometry.errors(states[:, :2]))
            else:
                self.incomplete_samples += 1

    def finish(self) -> dict[str, Any] | None:
        self._flush_remaining()
        self._control_rows()
        record = self.record.finish()
        if len(record.t) == 0:
            log.warning("monitor: no complete sensor instant received; nothing to write")
            return None
        lat = {
            str(r): {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99))}
            for r, v in self.share_latency_ms.items()
            if v
        }
        record.extra = {
            "monitor": {
                "complete": self.complete,
                "incomplete_samples": self.incomplete_samples,
                "rejected": dict(self.shell.bus.rejected),
                "share_latency_to_monitor_ms": lat,
            },
        }
        if self.shell.args.out is None:
            return record.metrics()
        return record.save(self.shell.args.out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The monitor takes only the common process options (``--out DIR`` for its files)."""


def main(args: argparse.Namespace) -> int:
    setup_logging("monitor")
    shell = ProcessShell("monitor", args)
    monitor = None
    try:
        monitor = Monitor(shell)
        monitor.run()
        return 0
    finally:
        if monitor is not None:
            m = monitor.finish()
            if m is not None:
                idx = m["indices"]["paper"]
                log.info("monitor: %d samples, RMSE %.4f, final E %.4f m", m["samples"], idx["RMSE"], m["final_E"])
        shell.close()
