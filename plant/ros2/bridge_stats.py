"""The ROS 2 bridge's real-time figures, per robot and for the process (what its ``diag`` reports).

The process-level keys are the ones ``metrics.json``'s ``realtime`` takes from a robot side
(tools/launcher/merge.py ``REALTIME_KEYS``), with these meanings for a bridge:

- ``achieved_sensor_hz``: ``sensor`` samples published per second, the slowest robot's;
- ``overruns``: gaps between consecutive published samples longer than twice the usual one (the larger
  of the sensor period and the running mean gap: odometry slower than ``sensor_hz`` is no overrun);
- ``lateness_ms_*``: from the odometry's own stamp (the measurement) to the sample's publication;
- ``loop_latency_ms_*``: from a sample's publication to the arrival of the command that answers it;
- ``watchdog_trips``: robots braked because their newest command went stale;
- ``commands_stale``: commands already older than the command timeout when they arrived.

``odom_to_twist_ms_*`` is the whole path through bridge and controller: from the odometry's stamp to
the twist sent in response (the robot side of ``formation bench bridge``).
"""

from __future__ import annotations

from collections import deque
from typing import Any

from formation.stats import percentile

KEPT = 100_000


def _ms(values: deque[float]) -> dict[str, float | None]:
    return {"p50": percentile(values, 50), "p99": percentile(values, 99), "max": max(values) if values else None}


class RobotFigures:
    """What one bridged robot measured (every time in s, wall clock; stored figures in ms)."""

    def __init__(self, sensor_hz: int):
        self.sensor_period_s = 1.0 / sensor_hz
        self.samples_published = 0
        self.first_published_s: float | None = None
        self.last_published_s: float | None = None
        self.overruns = 0
        self.mean_gap_s: float | None = None  # running mean of the gaps between published samples
        self.lateness_ms: deque[float] = deque(maxlen=KEPT)
        self.loop_latency_ms: deque[float] = deque(maxlen=KEPT)
        self.odom_to_twist_ms: deque[float] = deque(maxlen=KEPT)
        self.commands_stale = 0

    def published(self, measured_s: float, now_s: float) -> None:
        if self.last_published_s is not None:
            gap = now_s - self.last_published_s
            usual = max(self.sensor_period_s, self.mean_gap_s or 0.0)
            if self.samples_published >= 10 and gap > 2.0 * usual:
                self.overruns += 1
            self.mean_gap_s = gap if self.mean_gap_s is None else 0.95 * self.mean_gap_s + 0.05 * gap
        if self.first_published_s is None:
            self.first_published_s = now_s
        self.last_published_s = now_s
        self.samples_published += 1
        self.lateness_ms.append((now_s - measured_s) * 1000.0)

    def answered(self, measured_s: float, published_s: float, arrived_s: float, twist_sent_s: float) -> None:
        self.loop_latency_ms.append((arrived_s - published_s) * 1000.0)
        self.odom_to_twist_ms.append((twist_sent_s - measured_s) * 1000.0)

    def achieved_hz(self, elapsed_s: float | None) -> float | None:
        return self.samples_published / elapsed_s if elapsed_s else None

    def summary(self, elapsed_s: float | None) -> dict[str, Any]:
        lat, loop, o2t = _ms(self.lateness_ms), _ms(self.loop_latency_ms), _ms(self.odom_to_twist_ms)
        return {
            "samples_published": self.samples_published,
            "achieved_sensor_hz": self.achieved_hz(elapsed_s),
            "overruns": self.overruns,
            **{f"lateness_ms_{k}": v for k, v in lat.items()},
            **{f"loop_latency_ms_{k}": v for k, v in loop.items()},
            **{f"odom_to_twist_ms_{k}": v for k, v in o2t.items()},
            "commands_stale": self.commands_stale,
        }


def process_realtime(figures: dict[int, RobotFigures], elapsed_s: float | None, watchdog_trips: int) -> dict[str, Any]:
    """The process's figures over all its robots (pooled percentiles, slowest rate, summed counts)."""

    def pooled(attr: str) -> deque[float]:
        out: deque[float] = deque()
        for f in figures.values():
            out.extend(getattr(f, attr))
        return out

    rates = [f.achieved_hz(elapsed_s) for f in figures.values()]
    out: dict[str, Any] = {
        "samples_published": sum(f.samples_published for f in figures.values()),
        "achieved_sensor_hz": min(rates) if rates and None not in rates else None,
        "overruns": sum(f.overruns for f in figures.values()),
        "watchdog_trips": watchdog_trips,
        "commands_stale": sum(f.commands_stale for f in figures.values()),
    }
    for attr in ("lateness_ms", "loop_latency_ms", "odom_to_twist_ms"):
        for k, v in _ms(pooled(attr)).items():
            out[f"{attr}_{k}"] = v
    return out
