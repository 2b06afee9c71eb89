"""ADFOFTSMC, the consistent fractional-order law (the project's resolution of the paper).

Sliding variable (eq. 22, Caputo derivative):  S = D^a e + alpha1 e + alpha2 sig^b(e),  b = beta1/beta2.
With Caputo, dS/dt = I^(1-a)[e''] + d/dt[alpha1 e + alpha2 sig^b(e)], so the control reaches S
only through the fractional integral I^(1-a). The paper's eq. (25) sets dS/dt = 0 as if e''
entered directly (true only for a = 1). The consistent law inverts I^(1-a) with D^(1-a):

    w = d/dt[alpha1 e + alpha2 sig^b(e)] + k_s S + (rho + eta) sat(S / phi)
    u = (1 / kappa) [ sum_j a_ij u_j + b_i u_n - D^(1-a)_RL w ]

which gives dS/dt = -k_s S - (rho + eta) sat(S/phi) + disturbance. For a = 1 it is the
integer-order law (25) + (26), with D^1 e taken as the measured e' and D^0 the identity.

Adaptation (default "leaky"): rho' = gamma [(|S| - eps)_+ - leakage rho], projected onto
[0, rho_max]; the paper's law (28) is available as ``adaptation = "paper"``.
Switching: a boundary layer sat(S/phi) by default, ``switching = "sign"`` for the printed sign().
With a < 1, S = 0 gives D^a e = -g(e), whose solutions decay as a power law: no finite-time claim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..config import require
from ..fractional import MEMORIES, CaputoL1, GrunwaldLetnikov
from ..scalar import as_floats, clip, maximum, sign
from .base import FormationLaw, LawOutput, boundary_layer, terminal_scalar


@dataclass(frozen=True)
class SurfaceGains:
    """Gains of the fractional fast-terminal sliding surface (paper, Section 4)."""

    alpha1: float = 0.5
    alpha2: float = 1.0
    beta1: int = 7
    beta2: int = 9
    order: float = 0.78  # a, the Caputo order of D^a e
    gamma: float = 10.0  # adaptation rate
    terminal_patch: float = 1e-3  # |e| (m) below which sig^b is replaced by its C1 patch
    memory_s: float = math.inf  # fractional memory window; inf keeps every sample
    # "full": every sample weighted exactly (cost grows with the run); "bounded": an exact window of
    # 64 samples + an exponential-sum tail (constant cost; weights within 1e-6, see fractional.py)
    memory: str = "full"

    INFINITE_OK: ClassVar[tuple[str, ...]] = ("memory_s",)

    @property
    def power(self) -> float:
        return self.beta1 / self.beta2

    def check(self, where: str) -> None:
        require(self.alpha1 > 0, where, "alpha1", self.alpha1, "must be > 0")
        require(self.alpha2 > 0, where, "alpha2", self.alpha2, "must be > 0")
        for key in ("beta1", "beta2"):
            v = getattr(self, key)
            require(v > 0 and v % 2 == 1, where, key, v, "must be a positive odd integer")
        require(
            self.beta1 < self.beta2 < 2 * self.beta1,
            where,
            "beta2",
            self.beta2,
            f"need beta1 < beta2 < 2 beta1 (beta1 = {self.beta1})",
        )
        require(0.0 < self.order <= 1.0, where, "order", self.order, "the fractional order must be in (0, 1]")
        require(self.gamma > 0, where, "gamma", self.gamma, "must be > 0")
        require(self.terminal_patch > 0, where, "terminal_patch", self.terminal_patch, "must be > 0")
        require(self.memory_s > 0, where, "memory_s", self.memory_s, "must be > 0 (inf: full memory)")
        require(self.memory in MEMORIES, where, "memory", self.memory, f"must be one of {', '.join(MEMORIES)}")
        require(
            self.memory == "full" or math.isinf(self.memory_s),
            where,
            "memory",
            self.memory,
            "a bounded memory keeps the whole past: it takes no memory_s window",
        )

    def window(self, h: float) -> int | None:
        return None if math.isinf(self.memory_s) else max(1, int(round(self.memory_s / h)))


@dataclass(frozen=True)
class AdfoftsmcGains(SurfaceGains):
    """Consistent fractional-order law. "auto" widths follow CONTROL design notes (tied to the rate)."""

    k_s: float = 2.0  # linear reaching gain
    eta: float = 0.2  # constant part of the switching gain
    rho0: float = 0.0  # initial adaptive gain
    rho_max: float = 5.0  # projection bound of the adaptive gain
    leakage: float = 0.1  # sigma-modification of the leaky adaptation (1/s per unit gamma)
    boundary_layer: float | str = "auto"  # phi; "auto": max(0.05, (rho_max+eta) h / (0.5 - k_s h))
    dead_zone: float | str = "auto"  # eps of the adaptation; "auto": 0.2 phi
    switching: str = "sat"  # "sat" (boundary layer) or "sign" (as printed)
    adaptation: str = "leaky"  # "leaky" (projected, with dead zone) or "paper" (eq. 28)

    def check(self, where: str) -> None:
        super().check(where)
        for key in ("k_s", "eta", "rho_max"):
            v = getattr(self, key)
            require(v >= 0, where, key, v, "must be >= 0")
        require(0 <= self.rho0 <= self.rho_max, where, "rho0", self.rho0, f"must be in [0, rho_max = {self.rho_max}]")
        require(self.leakage >= 0, where, "leakage", self.leakage, "must be >= 0")
        for key in ("boundary_layer", "dead_zone"):
            v = getattr(self, key)
            require(v == "auto" or (isinstance(v, float) and v >= 0), where, key, v, 'must be "auto" or a number >= 0')
        require(
            not (self.boundary_layer == 0.0 and self.switching == "sat"),
            where,
            "boundary_layer",
            0.0,
            'a zero boundary layer is sign(); say switching = "sign"',
        )
        require(self.switching in ("sat", "sign"), where, "switching", self.switching, 'must be "sat" or "sign"')
        require(
            self.adaptation in ("leaky", "paper"), where, "adaptation", self.adaptation, 'must be "leaky" or "paper"'
        )

    def widths(self, h: float) -> tuple[float, float]:
        """(phi, eps) for control period ``h`` (s)."""
        if self.boundary_layer == "auto":
            phi = boundary_layer(self.rho_max, self.eta, self.k_s, h)
        else:
            phi = float(self.boundary_layer)
        eps = 0.2 * phi if self.dead_zone == "auto" else float(self.dead_zone)
        return phi, eps


def sliding_surface(g: SurfaceGains, e, ed0: float, ed1: float, caputo: CaputoL1 | None):
    """Per axis, ``(S, d sig^b / de)`` of eq. (22): ``S = D^a e + alpha1 e + alpha2 sig^b(e)``
    (``D^a e = edot`` at integer order, ``caputo`` None). Python floats, one operation order for
    both fractional laws."""
    e0, e1 = as_floats(e)
    term0, slope0 = terminal_scalar(e0, g.power, g.terminal_patch)
    term1, slope1 = terminal_scalar(e1, g.power, g.terminal_patch)
    da0, da1 = (ed0, ed1) if caputo is None else caputo.step(e).tolist()
    a1, a2 = g.alpha1, g.alpha2
    return (da0 + a1 * e0 + a2 * term0, slope0), (da1 + a1 * e1 + a2 * term1, slope1)


class Adfoftsmc(FormationLaw):
    name = "adfoftsmc"

    def __init__(self, gains: AdfoftsmcGains, kappa: float, h: float):
        super().__init__(gains, kappa, h)
        g = gains
        self.integer_order = g.order == 1.0
        self._memory_kappa = kappa  # the number of inputs the fractional memory belongs to
        self.memory_restarts = 0  # steps at which a change of the input set restarted the memory
        self._new_memory()
        self.phi, self.eps = g.widths(h)
        self.rho = np.full(2, g.rho0)

    def _new_memory(self) -> None:
        """Fresh fractional operators: the memory starts at the next sample, as at the law's start."""
        g, h = self.gains, self.h
        window = g.window(h)
        self._caputo = None if self.integer_order else CaputoL1(g.order, h, 2, window, g.memory)
        self._rl = None if self.integer_order else GrunwaldLetnikov(1.0 - g.order, h, 2, window, g.memory)

    def _check_inputs(self) -> None:
        """Restart the memory when the number of inputs used (``kappa``, set by the follower) changes.

        e_i is a sum over the inputs used: when one becomes usable after the law started (a later
        first message, an input back from an outage) or stops being usable, e_i jumps by that
        input's term, and the L1 scheme would multiply the jump by h^-a / Gamma(2-a) (39 at 100 Hz)
        in S and then in u. After the change e_i is another signal; its memory starts with it.
        """
        if self.kappa != self._memory_kappa:
            self._memory_kappa = self.kappa
            if not self.integer_order:
                self._new_memory()
                self.memory_restarts += 1

    def _switch(self, s: float) -> float:
        if self.gains.switching == "sign":
            return sign(s)
        return clip(s / self.phi, -1.0, 1.0)

    def step(self, e, edot, coupling, neighbour_abs_s):
        # Per axis on Python floats (see base.as_floats), the same operations in the same order as
        # the vector formulas of the module docstring; the fractional operators stay on arrays.
        g = self.gains
        self._check_inputs()
        ed0, ed1 = as_floats(edot)
        (s0, slope0), (s1, slope1) = sliding_surface(g, e, ed0, ed1, self._caputo)
        a1, a2 = g.alpha1, g.alpha2
        rho_now = self.rho
        rho0, rho1 = as_floats(rho_now)
        w0 = (a1 + a2 * slope0) * ed0 + g.k_s * s0 + (rho0 + g.eta) * self._switch(s0)
        w1 = (a1 + a2 * slope1) * ed1 + g.k_s * s1 + (rho1 + g.eta) * self._switch(s1)
        wf0, wf1 = (w0, w1) if self.integer_order else self._rl.step((w0, w1)).tolist()
        c0, c1 = as_floats(coupling)
        u = np.array(((c0 - wf0) / self.kappa, (c1 - wf1) / self.kappa))
        self._adapt(s0, s1, rho0, rho1, neighbour_abs_s)  # a new self.rho: rho_now is not changed
        self._last = (u, rho_now)  # for actuator_limited
        return LawOutput(u=u, u_shared=u, S=np.array((s0, s1)), rho=rho_now)

    def actuator_limited(self, u_applied: np.ndarray) -> None:
        """Anti-windup while the actuator is saturated (no effect on a step that was not cut).

        - rho: on an axis whose u was cut, the adaptation of this step may not raise rho (leakage may
          still lower it): a larger gain cannot get more out of a saturated robot.
        - the memory of D^(1-a)_RL w: its newest sample is replaced by the w that gives the realised
          u (back-calculation, as for a PI's integrator), so the memory holds what the robot did and
          no stored excess comes back as a kick when the saturation ends. (The Caputo memory of e
          holds measurements, which cannot wind up.)
        """
        u, rho_before = self._last
        cut = np.abs(np.asarray(u_applied) - u) > 1e-12 * (1.0 + np.abs(u))
        if not cut.any():
            return
        self.rho = np.where(cut, np.minimum(self.rho, rho_before), self.rho)
        if not self.integer_order:
            # u = (coupling - D w) / kappa, and D weighs the newest sample by h^-q (w_0 = 1)
            delta_w = -self.kappa * (np.asarray(u_applied) - u) * self.h ** (1.0 - self.gains.order)
            self._rl.amend_newest(delta_w)

    def _adapt(self, s0: float, s1: float, rho0: float, rho1: float, neighbour_abs_s: np.ndarray) -> None:
        g, h = self.gains, self.h
        if g.adaptation == "paper":
            # eq. (28) per agent: 2 gamma [kappa_i |S_i| - sum_j a_ij |S_j|]; unbounded, may go negative
            n0, n1 = as_floats(neighbour_abs_s)
            rate = h * 2.0 * g.gamma
            self.rho = np.array((rho0 + rate * (self.kappa * abs(s0) - n0), rho1 + rate * (self.kappa * abs(s1) - n1)))
            return
        rate, eps = h * g.gamma, self.eps
        drive0 = maximum(abs(s0) - eps, 0.0) - g.leakage * rho0
        drive1 = maximum(abs(s1) - eps, 0.0) - g.leakage * rho1
        self.rho = np.array((clip(rho0 + rate * drive0, 0.0, g.rho_max), clip(rho1 + rate * drive1, 0.0, g.rho_max)))
