"""What one control step of a participant produced: the one shape both cores return."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..controllers import LawOutput
from ..messages import NO_STATE, SharedState, WheelCommand

_ZERO2 = np.zeros(2)


@dataclass
class ControlStep:
    """One control step of a follower or of the leader (for sending, recording and diagnostics).

    ``u``, ``S`` and ``rho`` are always 2-vectors: zeros where the law has none (the leader, a
    follower waiting or braking). ``law`` is the law's full output, None when no law ran.
    """

    command: WheelCommand  # for the plant
    share: SharedState  # for the robots that hear this one (sent only at share ticks)
    u: np.ndarray = field(default_factory=lambda: np.zeros(2))  # head acceleration commanded, m/s^2
    S: np.ndarray = field(default_factory=lambda: np.zeros(2))  # sliding variable
    rho: np.ndarray = field(default_factory=lambda: np.zeros(2))  # adaptive gains
    law: LawOutput | None = None
    e: np.ndarray = field(default_factory=lambda: np.zeros(2))  # local formation error e_i, m
    ages_s: dict[int, float] = field(default_factory=dict)  # age of each input used, s


def idle_step(robot: int, step: int, now_s: float) -> ControlStep:
    """The step of a participant without a sensor sample yet: nothing is known, command nothing."""
    command = WheelCommand(robot, step, now_s, np.zeros(2))
    share = SharedState(robot, step, now_s, _ZERO2, _ZERO2, _ZERO2, _ZERO2, NO_STATE)
    return ControlStep(command, share)
