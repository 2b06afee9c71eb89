"""Where the CPU of a networked run goes: per process and per thread, from /proc (Linux), and
optionally a py-spy sampling profile of chosen processes.

:class:`CpuSampler` reads ``/proc/<pid>/task/<tid>/stat`` of every child of a launcher a few times
a second and keeps each thread's newest user + system time, so the figures survive the child's exit
(up to one sampling period). Threads are grouped into the Python main thread (tid == pid) and
the rest (Zenoh's runtime threads, which also run the Python subscription callbacks: decoding and
queueing every message).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def thread_times(pid: int) -> dict[int, tuple[str, float]]:
    """{tid: (thread name, user + system CPU s)} of a live process (empty when it is gone)."""
    out: dict[int, tuple[str, float]] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            raw = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = raw[raw.index("(") + 1 : raw.rindex(")")]
        rest = raw[raw.rindex(")") + 2 :].split()
        out[int(tid)] = (name, (int(rest[11]) + int(rest[12])) * TICK_S)  # utime, stime
    return out


@dataclass
class ProcessCpu:
    """The CPU one process used: its main thread's and the others' (s)."""

    name: str
    pid: int
    threads: dict[int, tuple[str, float]] = field(default_factory=dict)
    baseline: dict[int, float] = field(default_factory=dict)  # CPU s per thread at the run's start

    def _used(self, tid: int) -> float:
        return self.threads[tid][1] - self.baseline.get(tid, 0.0)

    @property
    def main_s(self) -> float:
        return self._used(self.pid) if self.pid in self.threads else 0.0

    @property
    def other_s(self) -> float:
        return sum(self._used(tid) for tid in self.threads if tid != self.pid)

    @property
    def total_s(self) -> float:
        return self.main_s + self.other_s

    def by_name(self) -> Counter[str]:
        """CPU s per thread name, the digits of pool threads folded (``rx-3`` -> ``rx-*``)."""
        c: Counter[str] = Counter()
        for tid, (name, _) in self.threads.items():
            key = "main" if tid == self.pid else name.rstrip("0123456789") + ("*" if name[-1:].isdigit() else "")
            c[key] += self._used(tid)
        return c


class CpuSampler:
    """Samples the threads of the processes ``procs()`` returns ({name: pid}) until stopped."""

    def __init__(self, procs: Callable[[], dict[str, int]], period_s: float = 0.2):
        self.procs = procs
        self.period_s = period_s
        self.seen: dict[str, ProcessCpu] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> CpuSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            self._stop.wait(self.period_s)

    def mark(self) -> None:
        """From now on count only what is used after this instant (start-up excluded)."""
        self.sample()
        for pc in self.seen.values():
            pc.baseline = {tid: t for tid, (_, t) in pc.threads.items()}

    def sample(self) -> None:
        for name, pid in self.procs().items():
            got = thread_times(pid)
            if not got:
                continue
            pc = self.seen.setdefault(name, ProcessCpu(name, pid))
            for tid, (tname, t) in got.items():
                if t >= pc.threads.get(tid, ("", 0.0))[1]:
                    pc.threads[tid] = (tname, t)


def launcher_procs(launcher) -> Callable[[], dict[str, int]]:
    """{child name: pid} of a running :class:`~formation.tools.launcher.launcher.Launcher`."""

    def procs() -> dict[str, int]:
        return {c.name: c.proc.pid for c in list(launcher.children) if c.proc is not None}

    return procs


# ---------------------------------------------------------------- py-spy


def pyspy_available() -> str | None:
    """The py-spy executable (the extra 'profile'), or None."""
    here = Path(os.sys.executable).parent / "py-spy"
    return str(here) if here.exists() else shutil.which("py-spy")


def pyspy_record(pid: int, duration_s: float, out: Path, rate_hz: int = 200) -> subprocess.Popen | None:
    """Start sampling ``pid`` (every thread, Python frames, idle excluded) into a raw stack file."""
    exe = pyspy_available()
    if exe is None:
        return None
    return subprocess.Popen(
        [
            exe,
            "record",
            "--pid",
            str(pid),
            "--duration",
            str(max(1, int(duration_s))),
            "--rate",
            str(rate_hz),
            "--format",
            "raw",
            "--nonblocking",
            "--output",
            str(out),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def top_functions(raw: Path, n: int = 8) -> list[tuple[str, float]]:
    """The ``n`` functions with the most samples at the top of the stack (leaf), as (name, share)."""
    leaf: Counter[str] = Counter()
    total = 0
    try:
        lines = raw.read_text().splitlines()
    except OSError:
        return []
    for line in lines:
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frame = stack.split(";")[-1]
        name = frame.split(" (")[0]
        where = frame[frame.find("(") + 1 : frame.rfind(")")] if "(" in frame else ""
        where = where.rsplit("/", 1)[-1].split(":")[0]
        leaf[f"{name} ({where})" if where else name] += int(count)
        total += int(count)
    return [(k, v / total) for k, v in leaf.most_common(n)] if total else []


def wait_then(delay_s: float, action: Callable[[], None]) -> threading.Thread:
    """Run ``action`` in a daemon thread after ``delay_s``."""

    def go() -> None:
        time.sleep(delay_s)
        action()

    t = threading.Thread(target=go, daemon=True)
    t.start()
    return t
