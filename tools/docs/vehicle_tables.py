"""The generators of the robot side's tables (see :mod:`.tables`): the base's velocity loop in
docs/control.md (the yaw scatter of a held set-point) and the TurtleBot3 team in docs/robots.md.

Built on :mod:`.control_tables`' helpers (its scenario jobs and seeds), in the same process pool.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .control_tables import PAPER_100HZ, _job, _law, _load
from .generators import Job, results
from .results_tables import REPRODUCE_LAWS
from .tables import table

# ---------------------------------------------------------------- velocity commands: the yaw scatter


def _held(s: Any, v: float, w: float, seconds: float = 4.0) -> np.ndarray:
    """Robot 1 of ``s``'s plant holding the velocity set-point (v, w): its (v, omega) at every physics step."""
    from formation.messages import WheelCommand
    from formation.team import PlantCore

    plant = PlantCore(s)
    k = plant.robots.index(1)
    out = np.empty((round(seconds * s.rates.physics_hz), 2))
    for n in range(out.shape[0]):  # re-sent every step: no watchdog
        plant.receive_command(WheelCommand(1, plant.step, plant.t_s, np.zeros(2), "velocity", (v, w)))
        plant.advance(1)
        out[n] = plant.states[k, 3:5]
    return out


def _pm(values: np.ndarray) -> str:
    """mean ± standard deviation, the deviation to 2 significant digits and the mean to as many decimals."""
    sd = float(values.std())
    decimals = max(0, 1 - math.floor(math.log10(sd))) if sd > 0 else 4
    return f"{values.mean():.{decimals}f} ± {sd:.{decimals}f}"


def _exp(v: float) -> str:
    return f"{v:.2e}".replace("e-0", "e-")


@table("control-velocity-scatter")
def control_velocity_scatter() -> str:
    """A velocity-commanded robot holding 0.5 rad/s and 0.1 m/s: the scatter is one physics step of disturbance."""
    from formation import compiled_physics

    names = {PAPER_100HZ: "the paper's 32 g robot", "turtlebot3": "TurtleBot3 Burger, 1 kg"}
    lines = [
        "| robot (scenario) | b | I − m d² | h | yaw scatter, bound (std) | measured, 0.5 rad/s held "
        "| speed, 0.1 m/s held |",
        "|---|---|---|---|---|---|---|",
    ]
    was = compiled_physics.enabled()
    compiled_physics.enable()  # the same bits, faster
    try:
        for name, title in names.items():
            s = _load(name)
            p, h = s.robot, 1.0 / s.rates.physics_hz
            b, d, yaw_inertia = p.disturbance_bound, p.head_offset_m, p.yaw_inertia
            bound = h * b * (1 + d * math.sqrt(2)) / yaw_inertia
            std = h * b * math.sqrt((1 + d * d) / 3) / yaw_inertia
            last = round(2 * s.rates.physics_hz)  # the last 2 s of 4
            yaw = _held(s, 0.0, 0.5)[-last:, 1]
            speed = _held(s, 0.1, 0.0)[-last:, 0]
            cells = [
                f"{title} (`{name}`)",
                f"{b:g}",
                f"{_exp(yaw_inertia)} kg m²",
                f"{h * 1e3:g} ms",
                f"±{bound:.3g} rad/s ({std:.3g})",
                f"{_pm(yaw)} rad/s, max dev. {np.abs(yaw - 0.5).max():.3g}",
                f"{_pm(speed)} m/s",
            ]
            lines.append("| " + " | ".join(cells) + " |")
    finally:
        compiled_physics.enable(was)
    return "\n".join(lines)


# ---------------------------------------------------------------- robots.md: the TurtleBot3 team

TURTLEBOT3 = "turtlebot3"


def _turtlebot3_jobs() -> list[Job]:
    return [_job(_law(c, TURTLEBOT3)) for c in REPRODUCE_LAWS]


@table("robots-turtlebot3", needs=_turtlebot3_jobs)
def robots_turtlebot3() -> str:
    """`formation simulate --scenario turtlebot3` per law (30 s, seed 1): indices and the hardware report."""
    speed_limits, accel_limits = ("speed", "yaw_rate", "wheel_speed"), ("linear_accel", "yaw_accel")
    followers = [str(f.id) for f in _load(TURTLEBOT3).followers]
    lines = [
        "| law | RMSE (m) | ISE (m² s) | final E (m) | settling (s) | at speed/yaw/rim limits (robot-s) "
        "| at acceleration limits (robot-s) | peak yaw acceleration asked (rad/s²) | within limits |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for law, res in zip(REPRODUCE_LAWS, results(_turtlebot3_jobs())):
        m = res["metrics"]
        hw = m["hardware"]
        at = hw["time_at_limit_s"]
        settling = m["settling_time_s"]
        cells = [
            law,
            f"{m['indices']['integral']['RMSE']:.3f}",
            f"{m['indices']['integral']['ISE']:.2f}",
            f"{m['final_E']:.4f}",
            "never" if settling is None else f"{settling:.2f}",
            f"{sum(at[r][k] for r in followers for k in speed_limits):.1f}",
            f"{sum(at[r][k] for r in followers for k in accel_limits):.1f}",
            f"{hw['peak_demanded_yaw_accel_radps2']:.0f}",
            "yes" if hw["within_limits"] else "no",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
