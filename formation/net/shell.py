"""What every networked process shares: options, signals, the Zenoh session, the start barrier.

A process (plant, agent, leader, monitor) is a thin shell around a core object: Zenoh callbacks
validate messages and hand them to an :class:`Inbox`; the process's single main thread drains
the inbox and runs the core. SIGINT and SIGTERM set a stop flag that every loop checks, so a
process always reaches its ``finally``: it flushes what it records and closes its session
(an open Zenoh session hangs the interpreter's exit).

Start barrier: each process declares its subscriptions, then a liveliness token, then waits for
the launcher's ``start`` message. The message lists every role of the run; a process begins only
when it has seen all their tokens on its own session, which guarantees it knows their
subscriptions (declarations travel in order on a link), so nothing it publishes is lost.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import scenario as scenario_mod
from ..config import ScenarioError
from ..scenario import Scenario
from .bus import Bus, make_config

log = logging.getLogger("formation.net.shell")

LOCKSTEP_TIMEOUT_S = 20.0  # a lockstep wait longer than this is a failure, named loudly


class LockstepTimeout(RuntimeError):
    """A lockstep wait ran out: the message names what was missing."""


def add_scenario_options(p: argparse.ArgumentParser, default: str = "paper-100hz") -> None:
    """--scenario, --controller, --duration, --seed and the fault options: every command that runs a team."""
    from ..controllers import LAWS

    p.add_argument(
        "--scenario",
        default=default,
        metavar="NAME|FILE",
        help=f"built-in scenario name (paper, paper-100hz) or a TOML file (default: {default})",
    )
    p.add_argument("--controller", default=None, choices=list(LAWS), help="formation law (default: the scenario's)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="run length in seconds")
    p.add_argument("--seed", type=int, default=None, metavar="N", help="seed of the disturbances and faults")
    add_fault_options(p)


def add_process_options(p: argparse.ArgumentParser) -> None:
    add_scenario_options(p)
    p.add_argument("--namespace", default="default", help="run namespace: keys live under formation/<namespace>/")
    p.add_argument(
        "--clock",
        choices=["wall", "lockstep"],
        default="wall",
        help="wall: paced by the real clock; lockstep: step only when every input arrived",
    )
    add_zenoh_options(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="where to write this process's files")
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=LOCKSTEP_TIMEOUT_S,
        metavar="S",
        help=f"lockstep: fail when an input is missing this long (default {LOCKSTEP_TIMEOUT_S:g} s)",
    )


def add_zenoh_options(p: argparse.ArgumentParser) -> None:
    """How a process reaches the others: every process command and ``formation start``."""
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0); repeatable",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447; repeatable",
    )
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="a Zenoh JSON5 configuration file (replaces the embedded loopback default)",
    )


def add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("network faults on every inter-robot link (more in the scenario's [network])")
    g.add_argument("--latency-ms", type=float, default=None, metavar="MS", help="added delay of every share")
    g.add_argument(
        "--jitter-ms",
        type=float,
        default=None,
        metavar="MS",
        help="delay jitter (distribution: the scenario's jitter_distribution, uniform +-MS by default)",
    )
    g.add_argument("--loss", type=float, default=None, metavar="P", help="probability a share is lost")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario named by ``--scenario`` with the command line's overrides applied."""
    return scenario_mod.load(args.scenario).with_overrides(
        controller=getattr(args, "controller", None),
        duration_s=getattr(args, "duration", None),
        seed=getattr(args, "seed", None),
        latency_ms=getattr(args, "latency_ms", None),
        jitter_ms=getattr(args, "jitter_ms", None),
        loss=getattr(args, "loss", None),
    )


class Inbox:
    """Messages handed from Zenoh's threads to the main thread, with arrival times (wall, s)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: deque[tuple[str, Any, dict[str, Any], float]] = deque()
        self.stopped = False
        self._want = 1  # wake the main thread once this many items are queued

    def put(self, kind: str, env: Any, fields: dict[str, Any]) -> None:
        with self._cond:
            self._items.append((kind, env, fields, time.time()))
            if len(self._items) >= self._want:
                self._cond.notify()

    def handler(self, kind: str):
        return lambda env, fields: self.put(kind, env, fields)

    def stop(self) -> None:
        with self._cond:
            self.stopped = True
            self._cond.notify_all()

    def drain(self, timeout: float | None, want: int = 1) -> list[tuple[str, Any, dict[str, Any], float]]:
        """Everything queued; waits up to ``timeout`` s (None: no wait) until ``want`` items are queued.

        A lockstep loop that knows it needs n more messages passes ``want=n`` and is woken once, not
        n times: on two cores, the wake-ups of eight processes are most of a lockstep tick's cost.
        """
        with self._cond:
            if len(self._items) < want and not self.stopped and timeout is not None and timeout > 0:
                self._want = max(1, want)
                deadline = time.monotonic() + timeout
                while len(self._items) < self._want and not self.stopped:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self._cond.wait(left):
                        break
                self._want = 1
            items = list(self._items)
            self._items.clear()
            return items


@dataclass
class StartInfo:
    t0_wall_s: float  # wall-clock instant (epoch s) of step 0 in wall mode
    clock: str
    roles: list[str]


class ProcessShell:
    """Scenario, signals, bus and start barrier of one process with role ``role`` (e.g. ``agent/3``)."""

    def __init__(self, role: str, args: argparse.Namespace):
        self.role = role
        self.args = args
        # A bad scenario is rejected before any session opens.
        self.scenario: Scenario = scenario_from_args(args)
        self.clock = args.clock
        self.inbox = Inbox()
        self.stop_reason: str | None = None
        self._start: StartInfo | None = None
        self._alive: set[str] = set()
        self._alive_cond = threading.Condition()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)
        self.bus = Bus(role, args.namespace, make_config(args.listen, args.connect, args.zenoh_config))
        self.bus.subscribe(self.bus.keys.start, "start", self._on_start)
        self.bus.subscribe(self.bus.keys.stop, "stop", self._on_stop)
        self.bus.watch_alive(self._on_alive)

    # ------------------------------------------------------------ signals and control
    def _on_signal(self, signum: int, _frame: Any) -> None:
        self.request_stop(signal.Signals(signum).name)

    def request_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        self.inbox.stop()
        with self._alive_cond:
            self._alive_cond.notify_all()

    @property
    def stopping(self) -> bool:
        return self.stop_reason is not None

    def _on_start(self, env: Any, fields: dict[str, Any]) -> None:
        with self._alive_cond:
            self._start = StartInfo(fields["t0_wall_s"], fields["clock"], fields["roles"])
            self._alive_cond.notify_all()

    def _on_stop(self, env: Any, fields: dict[str, Any]) -> None:
        self.request_stop(f"stop from {env.sender}: {fields['reason']}")

    def _on_alive(self, role: str, alive: bool) -> None:
        with self._alive_cond:
            (self._alive.add if alive else self._alive.discard)(role)
            self._alive_cond.notify_all()

    # ------------------------------------------------------------ start barrier
    def wait_start(self, timeout_s: float = 60.0) -> StartInfo | None:
        """Declare readiness and block until the run starts (None if stopped or timed out)."""
        self.bus.declare_alive()
        log.info("%s ready, waiting for start", self.role)
        deadline = time.monotonic() + timeout_s
        with self._alive_cond:
            while not self.stopping:
                start = self._start
                if start is not None and set(start.roles) <= self._alive:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(start.roles) - self._alive) if start else ["start message"]
                    raise LockstepTimeout(f"{self.role}: not started after {timeout_s:g} s; missing {missing}")
                self._alive_cond.wait(min(left, 0.5))
        if self.stopping:
            return None
        if start.clock != self.clock:
            raise ScenarioError(f"{self.role} runs with --clock {self.clock} but the run started with {start.clock}")
        return start

    # ------------------------------------------------------------ files and closing
    def write_json(self, name: str, content: dict[str, Any]) -> Path | None:
        if self.args.out is None:
            return None
        path = Path(self.args.out) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(content, indent=2, default=float) + "\n")
        tmp.replace(path)
        return path

    def close(self) -> None:
        self.bus.close()


def setup_logging(role: str) -> None:
    logging.basicConfig(
        level=os.environ.get("FORMATION_LOG", "INFO"),
        format=f"%(asctime)s {role} %(levelname)s %(message)s",
        datefmt="%H:%M:%S",
    )


def role_file(role: str) -> str:
    """File-name form of a role: ``agent/3`` -> ``agent-3``."""
    return role.replace("/", "-")
