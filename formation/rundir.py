"""Reading a run directory back: ``load_run(DIR) -> Run``.

A run directory is what ``formation run``, ``simulate``, ``reproduce`` (one per law) or ``sweep
--rerun`` wrote: ``metrics.json`` always, ``timeseries.npz`` (the monitor's or the simulation's
series), ``ground_truth.npz`` (networked runs: the plant's true states), ``scenario.toml``
(networked runs, ``formation simulate`` and sweep points; not ``reproduce``) and ``recording.rrd``.
Reading never writes into the directory.

Arrays, as in ``timeseries.npz`` (robot axes in ``robot_ids`` order: the followers, then the
leader last; follower axes in ``follower_ids`` order):

=================  =========================  ==================================================
key                shape                      meaning, units
=================  =========================  ==================================================
``time``           (N,)                       ground-truth sample instants, s (sensor rate)
``states``         (N, robots, 5)             x_m, y_m (head point), theta_rad, v_mps, omega_radps
``errors``         (N, followers, 2)          formation error e_i = (e_x, e_y), m
``E``              (N,)                       E(t) = sum_i abs(e_xi) + abs(e_yi), m
``time_control``   (M,)                       control tick instants, s (control rate)
``torques``        (M, robots, 2)             applied wheel torques (right, left: index 0 the right wheel), N m
``u``              (M, followers, 2)          commanded head acceleration (x, y), m/s^2
``S``              (M, followers, 2)          sliding variables (x, y), law units (0 for SOCA)
``rho``            (M, followers, 2)          adaptive gains (x, y) (0 for laws without one)
=================  =========================  ==================================================

``ground_truth.npz`` holds ``time`` (s) and ``states`` (N, robots, 5) with the same columns.

``Run.tidy()`` gives the same data as long tables (columns ``time_s``, ``robot``, ``quantity``,
``value``; one row per value, quantity names carry their unit), and ``Run.to_frames()`` gives those
tables as pandas DataFrames (needs the ``frames`` extra: ``pip install 'formation-hil[frames]'``).
"""

from __future__ import annotations

import json
import tomllib
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BadInput

# Column names of the 5-vector state and of the per-axis arrays, with units.
STATE_QUANTITIES = ("x_m", "y_m", "theta_rad", "v_mps", "omega_radps")
SERIES_QUANTITIES: dict[str, tuple[str, ...]] = {
    "states": STATE_QUANTITIES,
    "errors": ("e_x_m", "e_y_m"),
    "torques": ("tau_right_Nm", "tau_left_Nm"),
    "u": ("u_x_mps2", "u_y_mps2"),
    "S": ("S_x", "S_y"),
    "rho": ("rho_x", "rho_y"),
}
SENSOR_RATE_KEYS = ("states", "errors")  # indexed by ``time``
CONTROL_RATE_KEYS = ("torques", "u", "S", "rho")  # indexed by ``time_control``
ROBOT_AXIS = {"states": "robots", "torques": "robots", "errors": "followers", "u": "followers"}
ROBOT_AXIS.update(S="followers", rho="followers")
TIMESERIES_KEYS = ("time", "states", "errors", "E", "time_control", "torques", "u", "S", "rho", "robot_ids")


class RunDirError(BadInput):
    """A run directory (or a file in it) cannot be read. The message names the path and the problem."""


@dataclass
class Run:
    """One run read back from its directory (see the module docstring for every array's units)."""

    path: Path
    metrics: dict[str, Any]
    series: dict[str, np.ndarray]  # timeseries.npz, by key ({} when the file is absent)
    ground_truth: dict[str, np.ndarray] | None  # ground_truth.npz (``time``, ``states``), or None
    events: list[dict[str, Any]]  # safe stops, resumes, watchdog trips...: t_s, robot, kind, text
    scenario_text: str | None  # scenario.toml as the run wrote it; None: ``reproduce``, ``RunRecord.save``
    robot_ids: tuple[int, ...] = field(default=())  # followers first, the leader last

    @property
    def follower_ids(self) -> tuple[int, ...]:
        return self.robot_ids[:-1]

    @property
    def leader_id(self) -> int | None:
        return self.robot_ids[-1] if self.robot_ids else None

    @property
    def label(self) -> str:
        """A short name for tables and legends: the directory name."""
        return self.path.name or str(self.path)

    @property
    def time_s(self) -> np.ndarray:
        return self.array("time")

    @property
    def E_m(self) -> np.ndarray:
        return self.array("E")

    @property
    def errors_m(self) -> np.ndarray:
        return self.array("errors")

    def array(self, key: str) -> np.ndarray:
        """``series[key]``, or RunDirError naming the missing array."""
        if key not in self.series:
            raise RunDirError(f"{self.path}: no time series {key!r} (timeseries.npz is missing or incomplete)")
        return self.series[key]

    @property
    def sample_period_s(self) -> float | None:
        """The period E(t) was sampled at (s), from metrics.json (or the time axis)."""
        dt = self.metrics.get("sample_period_s")
        if isinstance(dt, (int, float)) and dt > 0:
            return float(dt)
        t = self.series.get("time")
        return float(np.median(np.diff(t))) if t is not None and len(t) > 1 else None

    def scenario(self):
        """The run's :class:`formation.scenario.Scenario`, parsed from its scenario.toml.

        Runs without one (``reproduce``, a ``RunRecord.save`` of :func:`formation.api.simulate`) fall
        back to the built-in scenario named in metrics.json with its controller, seed and duration, if
        its robots match the recorded ones; otherwise (or for a file scenario) RunDirError: the
        scenario cannot be known.
        """
        from formation import scenario as scenario_mod
        from formation.config import ScenarioError

        if self.scenario_text is not None:
            source = str(self.path / "scenario.toml")
            try:
                return scenario_mod.parse(tomllib.loads(self.scenario_text), source)
            except (tomllib.TOMLDecodeError, ScenarioError) as exc:
                raise RunDirError(f"{source}: {exc}") from None
        name = self.metrics.get("scenario")
        if name not in scenario_mod.BUILTIN:
            raise RunDirError(f"{self.path}: no scenario.toml, and scenario {name!r} is not a built-in one")
        s = scenario_mod.load(name).with_overrides(
            controller=self.metrics.get("controller"),
            seed=self.metrics.get("seed"),
            duration_s=self.metrics.get("duration_s"),
        )
        if self.robot_ids and s.robot_ids != self.robot_ids:
            raise RunDirError(
                f"{self.path}: no scenario.toml, and built-in {name!r} has robots {s.robot_ids}, "
                f"the run {self.robot_ids}"
            )
        return s

    @property
    def scenario_is_exact(self) -> bool:
        """False when :meth:`scenario` is a built-in fallback: a file scenario's edits (faults,
        gains) and the recorded run may then differ; only the team's geometry is safe to use."""
        return self.scenario_text is not None

    def record(self):
        """The run as a :class:`formation.results.RunRecord` (for the figure helpers and recordings)."""
        from formation.results import RunRecord

        s = self.scenario()
        r = RunRecord(s)
        for key in ("states", "errors", "torques", "u", "S", "rho"):
            setattr(r, key, self.array(key))
        r.t = self.array("time")
        r.t_control = self.array("time_control")
        return r

    def tidy(self) -> dict[str, dict[str, np.ndarray]]:
        """Long tables as columns: {"timeseries" | "ground_truth" | "events": {column: array}}.

        Numeric tables: ``time_s`` (float64, s), ``robot`` (int64, -1 where a value is not a robot's:
        E(t)), ``quantity`` (str, unit in the name), ``value`` (float64). ``events``: ``time_s``,
        ``robot``, ``quantity`` (the event kind), ``value`` (its text). Tables with no data are absent.
        """
        out: dict[str, dict[str, np.ndarray]] = {}
        parts: list[dict[str, np.ndarray]] = []
        s = self.series
        if "time" in s:
            for key in SENSOR_RATE_KEYS:
                if key in s:
                    parts.append(self._long(s["time"], s[key], key))
            if "E" in s:
                parts.append(_columns(s["time"], np.full(len(s["E"]), -1), np.full(len(s["E"]), "E_m"), s["E"]))
        if "time_control" in s:
            for key in CONTROL_RATE_KEYS:
                if key in s:
                    parts.append(self._long(s["time_control"], s[key], key))
        if parts:
            out["timeseries"] = _concat(parts)
        if self.ground_truth is not None:
            out["ground_truth"] = self._long(self.ground_truth["time"], self.ground_truth["states"], "states")
        if self.events:
            ev = self.events
            out["events"] = {
                "time_s": np.array([_number(e.get("t_s"), float("nan")) for e in ev], dtype=np.float64),
                "robot": np.array([int(_number(e.get("robot"), -1)) for e in ev], dtype=np.int64),
                "quantity": np.array([str(e.get("kind", "")) for e in ev], dtype=object),
                "value": np.array([str(e.get("text", "")) for e in ev], dtype=object),
            }
        return out

    def _long(self, t: np.ndarray, values: np.ndarray, key: str) -> dict[str, np.ndarray]:
        """(samples, robots, k) -> long columns, robots in this run's order for that array."""
        ids = self.robot_ids if ROBOT_AXIS[key] == "robots" else self.follower_ids
        n, r, k = values.shape
        if len(ids) != r:
            raise RunDirError(f"{self.path}: {key} has {r} robots, robot_ids gives {len(ids)}")
        names = np.array(SERIES_QUANTITIES[key], dtype=object)
        return _columns(
            np.repeat(t, r * k),
            np.tile(np.repeat(np.array(ids, dtype=np.int64), k), n),
            np.tile(names, n * r),
            values.reshape(-1),
        )

    def to_frames(self) -> dict[str, Any]:
        """:meth:`tidy` as pandas DataFrames (``robot`` as nullable Int64: <NA> for E(t))."""
        try:
            import pandas as pd
        except ImportError:
            raise RunDirError("Run.to_frames needs pandas: pip install 'formation-hil[frames]'") from None
        frames = {}
        for name, cols in self.tidy().items():
            df = pd.DataFrame(cols)
            df["robot"] = df["robot"].astype("Int64").mask(df["robot"] < 0)
            frames[name] = df
        return frames


def _number(value: Any, default: float) -> float:
    """An event's field as a number (events come from other processes: anything else -> default)."""
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else default


def _columns(t: np.ndarray, robot: np.ndarray, quantity: np.ndarray, value: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "time_s": np.asarray(t, dtype=np.float64),
        "robot": np.asarray(robot, dtype=np.int64),
        "quantity": np.asarray(quantity, dtype=object),
        "value": np.asarray(value, dtype=np.float64),
    }


def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {c: np.concatenate([p[c] for p in parts]) for c in parts[0]}


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise RunDirError(f"{path}: not a readable .npz file ({exc})") from None


def _events(metrics: dict[str, Any]) -> list[dict[str, Any]]:
    """Networked runs list events in metrics.json; in-process ones per process under ``faults``."""
    events = metrics.get("events")
    if not isinstance(events, list):
        events = []
        faults = metrics.get("faults")
        for body in faults.values() if isinstance(faults, dict) else ():
            if isinstance(body, dict) and isinstance(body.get("events"), list):
                events.extend(body["events"])
    events = [e for e in events if isinstance(e, dict)]
    return sorted(events, key=lambda e: _number(e.get("t_s"), 0.0))


def load_run(path: str | Path, frames: bool = False) -> Run:
    """Read the run directory ``path`` (read-only). ``frames=True``: return ``run.to_frames()``.

    Raises RunDirError (a one-line message naming the path) when it is not a readable run directory.
    """
    path = Path(path)
    if not path.exists():
        raise RunDirError(f"{path}: no such run directory")
    if not path.is_dir():
        raise RunDirError(f"{path}: not a directory (give the run's output directory)")
    metrics_path = path / "metrics.json"
    if not metrics_path.is_file():
        raise RunDirError(f"{path}: not a run directory (no metrics.json)")
    try:
        metrics = json.loads(metrics_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunDirError(f"{metrics_path}: not valid JSON ({exc})") from None
    if not isinstance(metrics, dict):
        raise RunDirError(f"{metrics_path}: expected a JSON object, got {type(metrics).__name__}")
    series = _read_npz(path / "timeseries.npz") if (path / "timeseries.npz").is_file() else {}
    gt = _read_npz(path / "ground_truth.npz") if (path / "ground_truth.npz").is_file() else None
    if gt is not None and not {"time", "states"} <= gt.keys():
        raise RunDirError(f"{path / 'ground_truth.npz'}: expected arrays 'time' and 'states', has {sorted(gt)}")
    ids = series.get("robot_ids", gt.get("robot_ids") if gt is not None else None)
    scenario_path = path / "scenario.toml"
    text = scenario_path.read_text(encoding="utf-8") if scenario_path.is_file() else None
    run = Run(
        path=path,
        metrics=metrics,
        series=series,
        ground_truth=gt,
        events=_events(metrics),
        scenario_text=text,
        robot_ids=tuple(int(i) for i in ids) if ids is not None else (),
    )
    _check_shapes(run)
    return run.to_frames() if frames else run


def _check_shapes(run: Run) -> None:
    s = run.series
    for time_key, keys in (("time", (*SENSOR_RATE_KEYS, "E")), ("time_control", CONTROL_RATE_KEYS)):
        if time_key not in s:
            continue
        n = len(s[time_key])
        for key in keys:
            if key in s and s[key].shape[0] != n:
                raise RunDirError(
                    f"{run.path / 'timeseries.npz'}: {key} has {s[key].shape[0]} rows, {time_key} has {n}"
                )
            if key in SERIES_QUANTITIES and key in s and s[key].ndim != 3:
                raise RunDirError(f"{run.path / 'timeseries.npz'}: {key} has shape {s[key].shape}, expected 3 axes")
