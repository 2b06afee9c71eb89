"""Divergence checks: a law's output, a command or a state that cannot be true any more.

A control step whose command or acceleration is non-finite, or beyond the physical range the wire
accepts for its field (``formation.net.wire_schema``), is a law gone unstable. Sending it would only
get it rejected by every receiver (the team would then stall until a timeout); the caller raises
:class:`~formation.errors.Diverged` instead, naming the robot and the time, so the run stops loudly
within the control period it happened in.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import Diverged
from ..messages import WheelCommand
from ..net.wire_schema import ACCEL_MPS2, POS_M, SPEED_MPS, TORQUE_NM, YAW_RATE_RADPS
from .control_step import ControlStep

__all__ = ["check_command", "check_state", "check_step"]


def _bad(values: np.ndarray, limit: float) -> str | None:
    """What is wrong with ``values`` (None: finite and within +-limit)."""
    arr = np.asarray(values, dtype=float)
    if not np.isfinite(arr).all():
        return "not finite"
    if (np.abs(arr) > limit).any():
        return f"beyond +-{limit:g}"
    return None


def check_command(cmd: WheelCommand, role: str) -> None:
    """Raise Diverged when ``cmd`` is non-finite or beyond the wire's range for its field."""
    if cmd.mode == "velocity" and cmd.velocity is not None:
        v, w = cmd.velocity
        problem = _bad(np.array([v]), SPEED_MPS) or _bad(np.array([w]), YAW_RATE_RADPS)
        what = f"velocity set-point ({v:g} m/s, {w:g} rad/s)"
    else:
        problem = _bad(cmd.tau, TORQUE_NM)
        what = f"wheel torques {np.asarray(cmd.tau).tolist()} N m"
    if problem:
        raise Diverged(
            f"{role}: robot {cmd.robot} diverged at t = {cmd.t_s:.3f} s: {what} {problem}; stopping the run",
            robot=cmd.robot,
            t_s=cmd.t_s,
            what="command",
        )


def check_step(res: ControlStep, role: str) -> None:
    """Raise Diverged when a control step's law output (u, S) or command cannot be sent."""
    cmd = res.command
    for name, values, limit in (("acceleration u", res.u, ACCEL_MPS2), ("sliding variable S", res.S, 1e6)):
        problem = _bad(values, limit)
        if problem:
            raise Diverged(
                f"{role}: robot {cmd.robot} diverged at t = {cmd.t_s:.3f} s: the law's {name} "
                f"{np.asarray(values).tolist()} is {problem}; stopping the run",
                robot=cmd.robot,
                t_s=cmd.t_s,
                what="law output",
            )
    check_command(cmd, role)


def check_state(state: np.ndarray) -> bool:
    """True when a robot's state (x, y, theta, v, omega) is finite and within the wire's ranges."""
    x, y, theta, v, w = state.tolist() if isinstance(state, np.ndarray) else (float(s) for s in state)
    # the ranges are finite, so a NaN or an infinite x, y, v or w fails its comparison; theta has none
    return (
        math.isfinite(theta)
        and abs(x) <= POS_M
        and abs(y) <= POS_M
        and abs(v) <= SPEED_MPS
        and abs(w) <= YAW_RATE_RADPS
    )
