"""The interface every formation law implements, and helpers the sliding laws share.

A law runs inside one follower and sees only that follower's data: its formation error e_i and
its derivative (computed from its own state and its neighbours' shared states), the coupling
term ``sum_j a_ij u_j + b_i u_n`` built from its neighbours' shared accelerations, and
``sum_j a_ij |S_j|`` (used only by the paper's adaptation law). Everything is per axis (x, y).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..scalar import as_floats


@dataclass
class LawOutput:
    """One control step of one follower."""

    u: np.ndarray  # head acceleration to apply, m/s^2 (x, y)
    u_shared: np.ndarray  # the acceleration neighbours use in their coupling term, m/s^2
    S: np.ndarray  # sliding variable (zeros for laws without one)
    rho: np.ndarray  # adaptive switching gain per axis (zeros for laws without adaptation)


class FormationLaw(ABC):
    """A per-agent formation law. ``h`` is the control period (s); ``kappa`` = d_i + b_i."""

    name: str = ""

    def __init__(self, gains: Any, kappa: float, h: float):
        self.gains, self.kappa, self.h = gains, kappa, h

    @abstractmethod
    def step(self, e: np.ndarray, edot: np.ndarray, coupling: np.ndarray, neighbour_abs_s: np.ndarray) -> LawOutput:
        """Advance one control period and return the control."""

    def actuator_limited(self, u_applied: np.ndarray) -> None:  # noqa: B027 (a no-op by default)
        """The robot realises ``u_applied`` (m/s^2) instead of the ``u`` the last :meth:`step` returned.

        Called after a step whose u was cut: by the effort budget, the torque limit, or the speed
        and acceleration limits of a velocity-commanded robot. A law with integrators or adaptive
        gains corrects them here so that they do not wind up while the actuator is saturated; a law
        without internal state has nothing to do (the default).
        """


def sig(x: np.ndarray, power: float) -> np.ndarray:
    """|x|^power sign(x): the odd power that stays real for negative x (numpy's x**(7/9) is NaN)."""
    return np.abs(x) ** power * np.sign(x)


def terminal(e: np.ndarray, power: float, patch: float) -> tuple[np.ndarray, np.ndarray]:
    """The fast-terminal term sig^b(e) and its slope d/de, with a C1 patch for |e| < ``patch``.

    sig^b has an infinite slope at 0 for b < 1, which makes d/dt sig^b(e) = b |e|^(b-1) e' blow
    up. Inside the patch the term is ``l1 e + l2 sig^2(e)`` with ``l1 = (2-b) eps^(b-1)`` and
    ``l2 = (b-1) eps^(b-2)``, which matches value and slope at |e| = eps.
    """
    (v0, s0), (v1, s1) = (terminal_scalar(x, power, patch) for x in as_floats(e))
    return np.array((v0, v1)), np.array((s0, s1))


def terminal_scalar(x: float, power: float, patch: float) -> tuple[float, float]:
    """:func:`terminal` of one axis on a Python float: (value, slope)."""
    a = abs(x)
    if a < patch:
        l1 = (2.0 - power) * patch ** (power - 1.0)
        l2 = (power - 1.0) * patch ** (power - 2.0)
        return l1 * x + l2 * a * x, l1 + 2.0 * l2 * a
    return math.copysign(a**power, x), power * a ** (power - 1.0)


def boundary_layer(rho_max: float, eta: float, k_s: float, h: float) -> float:
    """Boundary-layer width phi tied to the control period so that the switching gain K h stays <= 0.5.

    phi = max(0.05, (rho_max + eta) h / (0.5 - k_s h)): 0.05 at 1 kHz, about 0.11 at 100 Hz.
    """
    denom = 0.5 - k_s * h
    if denom <= 0:
        raise ValueError(f"k_s = {k_s} is too large for the control period {h} s (need k_s h < 0.5)")
    return max(0.05, (rho_max + eta) * h / denom)
