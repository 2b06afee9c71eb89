"""What a run produced, and the files it is written to (``metrics.json``, ``timeseries.npz``).

The in-process simulation, the networked monitor and the launcher (from the plant's ground truth)
fill a :class:`RunRecord` the same way, so their outputs have one schema:
:meth:`RunRecord.add_ground_truth` per sensor instant (the formation errors are computed here) and
:meth:`RunRecord.add_control` per control tick.

Rows are stored in preallocated float64 arrays (:class:`Rows`) sized from the schedule, not in lists
of small arrays: a long networked run's monitor holds the record for the whole run, and a list of
(6, 5) arrays costs about twice its data in object headers (9.2 MB per simulated minute of
``paper-100hz`` against 3.9 MB of data).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import metrics
from .formation_error import FormationGeometry
from .hardware_report import hardware_report
from .scenario import Scenario
from .schedule import Schedule
from .spool import SpooledRows
from .team import ControlStep

# E(t) has settled once it stays within this fraction of its initial value.
SETTLING_FRACTION = 0.05


def finite_or_null(value: Any) -> Any:
    """JSON has no NaN or infinity: a diverged run's indices are written as null."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_or_null(v) for v in value]
    return value


class Rows:
    """Rows of one shape, appended one at a time into a float64 array that grows by doubling.

    ``capacity`` is the expected number of rows (from the schedule): a run that stays within it
    never copies. ``np.empty`` only reserves the memory; pages are touched as rows are written, so
    an oversized capacity costs address space, not RSS.
    """

    __slots__ = ("data", "n")

    def __init__(self, shape: tuple[int, ...], capacity: int = 0) -> None:
        self.data = np.empty((max(1, int(capacity)), *shape), dtype=float)
        self.n = 0

    def __len__(self) -> int:
        return self.n

    def append(self, row: Any) -> None:
        if self.n == len(self.data):
            grown = np.empty((2 * len(self.data), *self.data.shape[1:]), dtype=float)
            grown[: self.n] = self.data[: self.n]
            self.data = grown
        self.data[self.n] = row
        self.n += 1

    def array(self) -> np.ndarray:
        """The rows so far, as a (rows, *shape) array of its own (the buffer is released by the caller)."""
        return self.data[: self.n].copy()


@dataclass
class RunRecord:
    scenario: Scenario
    t: list = field(default_factory=list)  # ground-truth sample times, s (sensor rate)
    states: list = field(default_factory=list)  # (robots, 5) per sample, scenario order (leader last)
    errors: list = field(default_factory=list)  # (followers, 2) formation error e_i per sample, m
    t_control: list = field(default_factory=list)  # control tick times, s
    torques: list = field(default_factory=list)  # (robots, 2) applied wheel torques per tick, N m
    u: list = field(default_factory=list)  # (followers, 2) head acceleration commanded, m/s^2
    S: list = field(default_factory=list)  # (followers, 2) sliding variables
    rho: list = field(default_factory=list)  # (followers, 2) adaptive gains
    extra: dict[str, Any] = field(default_factory=dict)  # more figures for metrics.json

    geometry: FormationGeometry | None = field(default=None, repr=False, compare=False)
    # rows in memory-mapped files there (formation/spool.py) instead of RAM: a long networked run's
    # monitor keeps flat memory; the finished arrays are read-only views of the files
    spool_dir: Path | None = field(default=None, repr=False, compare=False)

    @classmethod
    def empty(cls, scenario: Scenario, spool_dir: Path | None = None) -> RunRecord:
        return cls(scenario, geometry=FormationGeometry(scenario), spool_dir=spool_dir)

    def _buffers(self) -> dict[str, Rows | SpooledRows]:
        """The row buffers of a record being filled (made on the first row, sized from the schedule)."""
        rows = self.__dict__.get("_rows")
        if rows is None:
            sched = Schedule.of(self.scenario)
            n_r, n_f = len(self.scenario.robot_ids), len(self.scenario.followers)
            samples, ticks = sched.sensor_samples + 1, sched.ticks + 1
            spool = self.spool_dir
            rows = {
                name: Rows(shape, n) if spool is None else SpooledRows(shape, n, Path(spool) / f"{name}.f64")
                for name, shape, n in (
                    ("t", (), samples),
                    ("states", (n_r, 5), samples),
                    ("errors", (n_f, 2), samples),
                    ("t_control", (), ticks),
                    ("torques", (n_r, 2), ticks),
                    ("u", (n_f, 2), ticks),
                    ("S", (n_f, 2), ticks),
                    ("rho", (n_f, 2), ticks),
                )
            }
            self.__dict__["_rows"] = rows
        return rows

    @classmethod
    def from_ground_truth(cls, scenario: Scenario, t: Sequence[float], states: Sequence[np.ndarray]) -> RunRecord:
        """A finished record of the true states alone (no control rows): ``states`` in scenario order."""
        record = cls.empty(scenario)
        for t_s, st in zip(t, states):
            record.add_ground_truth(float(t_s), st)
        return record.finish()

    def so_far(self, name: str) -> np.ndarray:
        """The rows of ``name`` ("t", "states", "errors", "t_control", "torques", "u", "S", "rho")
        added so far, as an array (a view: valid until the next row; before or after :meth:`finish`)."""
        rows = self.__dict__.get("_rows")
        if rows is None:
            return np.asarray(getattr(self, name), dtype=float)
        buffer = rows[name]
        return buffer.data[: buffer.n]

    def add_ground_truth(self, t: float, states: np.ndarray) -> np.ndarray:
        """One sensor instant ``t`` (s): every robot's true state (scenario order); returns the errors e_i, m."""
        if self.geometry is None:
            self.geometry = FormationGeometry(self.scenario)
        states = np.asarray(states, dtype=float)  # copied into the row buffer below
        errors = self.geometry.errors(states[:, :2])
        rows = self._buffers()
        rows["t"].append(t)
        rows["states"].append(states)
        rows["errors"].append(errors)
        return errors

    def add_control(self, t: float, torques: np.ndarray, u: np.ndarray, S: np.ndarray, rho: np.ndarray) -> None:
        """One control tick ``t`` (s): applied torques of every robot (N m), and per follower (scenario
        order) the commanded head acceleration u (m/s^2), the sliding variable S and the gains rho."""
        rows = self._buffers()
        rows["t_control"].append(t)
        rows["torques"].append(torques)
        rows["u"].append(u)
        rows["S"].append(S)
        rows["rho"].append(rho)

    def add_control_steps(self, t: float, torques: np.ndarray, steps: Sequence[ControlStep]) -> None:
        """:meth:`add_control` from the followers' :class:`ControlStep` of the tick (scenario order)."""
        self.add_control(t, torques, [s.u for s in steps], [s.S for s in steps], [s.rho for s in steps])

    def finish(self) -> RunRecord:
        """Turn the rows into arrays (call once, when the run is over)."""
        rows = self.__dict__.pop("_rows", None)
        if rows is not None:
            for name, buffer in rows.items():
                setattr(self, name, buffer.array())
        n_r, n_f = len(self.scenario.robot_ids), len(self.scenario.followers)
        shapes = {
            "states": (n_r, 5),
            "errors": (n_f, 2),
            "torques": (n_r, 2),
            "u": (n_f, 2),
            "S": (n_f, 2),
            "rho": (n_f, 2),
        }
        for name in ("t", "t_control"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        for name, shape in shapes.items():
            value = getattr(self, name)
            setattr(self, name, np.asarray(value, dtype=float).reshape((len(value), *shape)))
        return self

    @property
    def E(self) -> np.ndarray:
        return metrics.total_error(self.errors)

    def metrics(self) -> dict[str, Any]:
        """The metrics.json content (schema shared by ``simulate`` and ``run``)."""
        s = self.scenario
        dt = 1.0 / s.rates.sensor_hz
        E = self.E
        follower_rows = slice(0, len(s.followers))
        band = SETTLING_FRACTION * float(E[0]) if E.size else 0.0
        u = self.u
        out: dict[str, Any] = {
            "controller": s.controller,
            "scenario": s.name,
            "seed": s.seed,
            "duration_s": s.duration_s,
            "samples": int(E.size),
            "sample_period_s": dt,
            "indices": metrics.indices(E, dt, self.t),
            "final_E": float(E[-1]) if E.size else None,
            "settling_time_s": metrics.settling_time(E, dt, band, self.t),
            "settling_band_m": band,
            # None, not 0, when the control was not recorded (metrics rebuilt from the ground truth)
            "max_abs_torque_Nm": float(np.abs(self.torques[:, follower_rows]).max()) if len(self.torques) else None,
            "max_abs_u_mps2": float(np.abs(u).max()) if len(u) else None,
            "u_total_variation_mps2": metrics.total_variation(u) if len(u) else None,
            "max_rho": float(self.rho.max()) if len(self.rho) else None,
            "hardware": hardware_report(self),  # the robots' limits: would this run on hardware?
        }
        out.update(self.extra)
        return out

    def save(self, out_dir: Path, metrics_override: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write ``metrics.json`` and ``timeseries.npz`` into ``out_dir``; return the metrics."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        m = metrics_override if metrics_override is not None else self.metrics()
        (out_dir / "metrics.json").write_text(json.dumps(finite_or_null(m), indent=2) + "\n")
        np.savez_compressed(
            out_dir / "timeseries.npz",
            time=self.t,
            states=self.states,
            errors=self.errors,
            E=self.E,
            time_control=self.t_control,
            torques=self.torques,
            u=self.u,
            S=self.S,
            rho=self.rho,
            robot_ids=np.array(self.scenario.robot_ids),
        )
        return m
