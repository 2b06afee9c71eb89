"""Would this run on hardware? A run's motion and demands against each robot's declared limits.

Computed from a :class:`~formation.results.RunRecord` alone (ground-truth states at the sensor rate,
control rows at the control rate), so ``formation simulate`` and the networked monitor write the same
``"hardware"`` section of ``metrics.json``. Limits are the robot's ``RobotParams`` (``max_speed_mps``,
``max_yaw_rate_radps``, ``max_wheel_speed_mps``, ``max_linear_accel_mps2``, ``max_yaw_accel_radps2``,
``max_torque_Nm``); an infinite one is not checked.

- ``time_at_limit_s``: time a robot was at one of its limits: its speed, yaw rate or rim speed at
  99 % of the limit or more (measured), or the body acceleration its controller asked for (from the
  commanded head acceleration u and the state, through the head-point kinematics) at the limit or
  beyond. A velocity-commanded robot's agent keeps the commands within the limits, so time at an
  acceleration limit there means "the law asked for more and got the limit".
- ``time_beyond_limit_s``: time the robot's real motion went beyond a limit (speed, yaw rate, rim
  speed by more than 2 %; accelerations measured from the states over 0.1 s by more than 10 %,
  margins for the disturbance's jitter; torques of torque-commanded robots beyond the
  limit). A real robot would have refused that: ``within_limits`` is false.
- the peak body accelerations asked for against the allowed ones, and the rates achieved (of the
  recorded rows; in a bridged run the launcher puts the robot sides' own sensor rates in their place,
  ``merge.bridged_sensor_rates`` in tools/launcher: there a period without a bridged sample is a held row).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .results import RunRecord

AT_LIMIT = 0.99  # a measured speed at 99 % of its limit counts as at the limit
BEYOND_SPEED = 1.02  # measured speeds beyond 102 % of the limit: beyond it
BEYOND_ACCEL = 1.10  # measured accelerations beyond 110 %: beyond it (margin for the disturbance's jitter)
ACCEL_WINDOW_S = 0.1  # measured accelerations: mean over this window (one sample period would be mostly jitter)
_LIMITS = {  # report name -> RobotParams field
    "speed": "max_speed_mps",
    "yaw_rate": "max_yaw_rate_radps",
    "wheel_speed": "max_wheel_speed_mps",
    "linear_accel": "max_linear_accel_mps2",
    "yaw_accel": "max_yaw_accel_radps2",
    "torque": "max_torque_Nm",
}
LIMIT_WORDS = {
    "speed": "speed",
    "yaw_rate": "yaw-rate",
    "wheel_speed": "wheel-speed",
    "linear_accel": "acceleration",
    "yaw_accel": "yaw-acceleration",
    "torque": "torque",
}


def _body_acceleration(states: np.ndarray, u: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`formation.velocity_command.body_acceleration` over rows: states (n, 5), u (n, 2)."""
    c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
    v, w = states[:, 3], states[:, 4]
    along = c * u[:, 0] + s * u[:, 1] + d * w * w
    across = -s * u[:, 0] + c * u[:, 1] - w * v
    return along, across / d


def _rate(times: np.ndarray) -> float | None:
    if len(times) < 2 or times[-1] <= times[0]:
        return None
    return float((len(times) - 1) / (times[-1] - times[0]))


def hardware_report(record: RunRecord) -> dict[str, Any]:
    """The ``"hardware"`` section of metrics.json (see the module docstring)."""
    s = record.scenario
    states = np.asarray(record.states, dtype=float).reshape((len(record.t), len(s.robot_ids), 5))
    dt_sensor = 1.0 / s.rates.sensor_hz
    dt_control = 1.0 / s.rates.control_hz
    accel_window = max(1, round(ACCEL_WINDOW_S * s.rates.sensor_hz))
    t_control = np.asarray(record.t_control, dtype=float)
    t_sensor = np.asarray(record.t, dtype=float)
    u_rows = np.asarray(record.u, dtype=float)
    torques = np.asarray(record.torques, dtype=float)
    follower_col = {f.id: k for k, f in enumerate(s.followers)}
    # the ground-truth sample at (or just before) each control tick: the state the command was made from
    at_tick = np.clip(np.searchsorted(t_sensor, t_control + 1e-9, side="right") - 1, 0, max(len(t_sensor) - 1, 0))

    limits: dict[str, dict[str, float]] = {}
    at_limit: dict[str, dict[str, float]] = {}
    beyond: dict[str, dict[str, float]] = {}
    peak: dict[str, dict[str, float | None]] = {}
    for col, robot in enumerate(s.robot_ids):
        p = s.params(robot)
        mine = {name: float(getattr(p, key)) for name, key in _LIMITS.items() if math.isfinite(getattr(p, key))}
        velocity_mode = s.command(robot) == "velocity"
        if velocity_mode:
            mine.pop("torque", None)  # the base's own servo: a velocity-commanded robot reports no torque
        if not mine or len(t_sensor) == 0:
            continue
        key = str(robot)
        limits[key] = mine
        v, w = states[:, col, 3], states[:, col, 4]
        measured = {"speed": np.abs(v), "yaw_rate": np.abs(w), "wheel_speed": np.abs(v) + np.abs(w) * p.half_width_m}
        lag = min(accel_window, len(v) - 1) if len(v) > 1 else 1
        accel = {
            "linear_accel": np.abs(v[lag:] - v[:-lag]) / (lag * dt_sensor),
            "yaw_accel": np.abs(w[lag:] - w[:-lag]) / (lag * dt_sensor),
        }
        demanded: dict[str, np.ndarray] = {}
        if robot in follower_col and len(t_control) and ("linear_accel" in mine or "yaw_accel" in mine):
            a_v, a_w = _body_acceleration(states[at_tick, col], u_rows[:, follower_col[robot]], p.head_offset_m)
            demanded = {"linear_accel": np.abs(a_v), "yaw_accel": np.abs(a_w)}
        at_limit[key], beyond[key] = {}, {}
        for name, limit in mine.items():
            if name in measured:
                at = np.count_nonzero(measured[name] >= AT_LIMIT * limit) * dt_sensor
                out = np.count_nonzero(measured[name] > BEYOND_SPEED * limit) * dt_sensor
            elif name == "torque":
                tau = np.abs(torques[:, col]).max(axis=1) if len(torques) else np.zeros(0)
                at = np.count_nonzero(tau >= limit * (1 - 1e-9)) * dt_control
                out = np.count_nonzero(tau > limit * (1 + 1e-9)) * dt_control
            else:
                if name in demanded:
                    at = np.count_nonzero(demanded[name] >= limit * (1 - 1e-6)) * dt_control
                else:
                    at = np.count_nonzero(accel[name] >= AT_LIMIT * limit) * dt_sensor
                out = np.count_nonzero(accel[name] > BEYOND_ACCEL * limit) * dt_sensor
            at_limit[key][name] = float(at)
            beyond[key][name] = float(out)
        peak[key] = {
            "demanded_accel_mps2": float(demanded["linear_accel"].max()) if "linear_accel" in demanded else None,
            "demanded_yaw_accel_radps2": float(demanded["yaw_accel"].max()) if "yaw_accel" in demanded else None,
            "measured_accel_mps2": float(accel["linear_accel"].max()) if len(v) > 1 else None,
            "measured_yaw_accel_radps2": float(accel["yaw_accel"].max()) if len(v) > 1 else None,
        }

    def worst(field: str) -> float | None:
        values = [x[field] for x in peak.values() if x.get(field) is not None]
        return max(values) if values else None

    def allowed(name: str) -> float | None:
        values = [lim[name] for lim in limits.values() if name in lim]
        return min(values) if values else None

    return {
        "limits_declared": bool(limits),
        "within_limits": not any(t > 0 for r in beyond.values() for t in r.values()),
        "time_at_limit_s": at_limit,
        "time_beyond_limit_s": beyond,
        "limits": limits,
        "peaks": peak,
        "peak_demanded_accel_mps2": worst("demanded_accel_mps2"),
        "allowed_accel_mps2": allowed("linear_accel"),
        "peak_demanded_yaw_accel_radps2": worst("demanded_yaw_accel_radps2"),
        "allowed_yaw_accel_radps2": allowed("yaw_accel"),
        "commands": {str(r): s.command(r) for r in s.robot_ids},
        "rates_achieved_hz": {"sensor": _rate(t_sensor), "control": _rate(t_control)},
        "rates_nominal_hz": {"sensor": s.rates.sensor_hz, "control": s.rates.control_hz},
    }


def verdict(report: dict[str, Any]) -> str:
    """One console line: "would this run on hardware? ...", naming the worst robot and limit."""
    if not report.get("limits_declared"):
        return "would this run on hardware? unknown: the scenario declares no robot limits"

    def worst(table: dict[str, dict[str, float]]) -> tuple[str, str, float] | None:
        rows = [(r, name, t) for r, lim in table.items() for name, t in lim.items() if t > 0]
        return max(rows, key=lambda row: row[2]) if rows else None

    rates = report.get("rates_achieved_hz", {})
    control = rates.get("control")
    rate_text = f"; control at {control:.1f} Hz" if control else ""
    bad = worst(report.get("time_beyond_limit_s", {}))
    if bad is not None:
        r, name, t = bad
        return (
            f"would this run on hardware? no: robot {r} spent {t:.2f} s beyond its {LIMIT_WORDS[name]} limit{rate_text}"
        )
    at = worst(report.get("time_at_limit_s", {}))
    if at is None:
        return f"would this run on hardware? yes: no robot reached a limit{rate_text}"
    r, name, t = at
    return (
        f"would this run on hardware? yes, within the limits (at them: robot {r} spent {t:.2f} s at its "
        f"{LIMIT_WORDS[name]} limit){rate_text}"
    )
