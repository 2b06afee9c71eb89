"""ADFOFTSMC exactly as printed (eqs. 22, 25, 28, 29), kept for comparison.

    S    = D^a e + alpha1 e + alpha2 sig^b(e)                       (22, Caputo D^a)
    u_eq = (L+B)^-1 [ B 1 u_n - alpha1 e' - alpha2 b e' |e|^(b-1) ]   (25, integer order)
    u    = u_eq - Dhat sign(S)                                       (29, no inverse on the switch)
    Dhat' = 2 gamma [ (L+B) |S| ]_i = 2 gamma [kappa_i |S_i| - sum_j a_ij |S_j|]   (28)

Distributed, (L+B)^-1 is the Jacobi iteration on the neighbours' shared u_eq, so this law shares
u_eq (not the applied u). Its inconsistencies are kept on purpose: u_eq ignores the fractional
order, the adaptation is unbounded and may go negative, and sign(S) chatters when sampled
(at 100 Hz this law diverges after about 30 s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..fractional import CaputoL1
from ..scalar import as_floats, sign
from .adfoftsmc import SurfaceGains, sliding_surface
from .base import FormationLaw, LawOutput


@dataclass(frozen=True)
class PaperGains(SurfaceGains):
    """The paper's gains (Section 4); Dhat starts at ``rho0``."""

    rho0: float = 0.0


class AdfoftsmcPaper(FormationLaw):
    name = "adfoftsmc-paper"

    def __init__(self, gains: PaperGains, kappa: float, h: float):
        super().__init__(gains, kappa, h)
        self._memory_kappa = kappa
        self.memory_restarts = 0
        self._new_memory()
        self.rho = np.full(2, gains.rho0)

    def _new_memory(self) -> None:
        g = self.gains
        self._caputo = None if g.order == 1.0 else CaputoL1(g.order, self.h, 2, g.window(self.h), g.memory)

    def _check_inputs(self) -> None:
        """As in the consistent law: a change of the input set restarts the Caputo memory of e.

        Not part of the printed law, which assumes every input from t = 0; without it S (and so
        sign(S) and the adaptation) would see the jump of e times h^-a / Gamma(2-a).
        """
        if self.kappa != self._memory_kappa:
            self._memory_kappa = self.kappa
            if self._caputo is not None:
                self._new_memory()
                self.memory_restarts += 1

    def step(self, e, edot, coupling, neighbour_abs_s):
        # per axis on Python floats, the same operations in the same order as the formulas above
        g = self.gains
        self._check_inputs()
        ed0, ed1 = as_floats(edot)
        (s0, slope0), (s1, slope1) = sliding_surface(g, e, ed0, ed1, self._caputo)
        a1, a2, kappa = g.alpha1, g.alpha2, self.kappa
        c0, c1 = as_floats(coupling)
        ueq0 = (c0 - (a1 + a2 * slope0) * ed0) / kappa
        ueq1 = (c1 - (a1 + a2 * slope1) * ed1) / kappa
        rho_now = self.rho
        rho0, rho1 = as_floats(rho_now)
        n0, n1 = as_floats(neighbour_abs_s)
        rate = self.h * 2.0 * g.gamma
        self.rho = np.array((rho0 + rate * (kappa * abs(s0) - n0), rho1 + rate * (kappa * abs(s1) - n1)))
        u = np.array((ueq0 - rho0 * sign(s0), ueq1 - rho1 * sign(s1)))
        return LawOutput(u=u, u_shared=np.array((ueq0, ueq1)), S=np.array((s0, s1)), rho=rho_now)
