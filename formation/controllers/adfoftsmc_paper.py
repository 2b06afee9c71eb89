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
from .adfoftsmc import SurfaceGains
from .base import FormationLaw, LawOutput, terminal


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
        g = self.gains
        self._check_inputs()
        term, slope = terminal(e, g.power, g.terminal_patch)
        d_a_e = edot if self._caputo is None else self._caputo.step(e)
        s = d_a_e + g.alpha1 * e + g.alpha2 * term
        u_eq = (coupling - (g.alpha1 + g.alpha2 * slope) * edot) / self.kappa
        u = u_eq - self.rho * np.sign(s)
        rho_now = self.rho.copy()
        self.rho = self.rho + self.h * 2.0 * g.gamma * (self.kappa * np.abs(s) - neighbour_abs_s)
        return LawOutput(u=u, u_shared=u_eq, S=s, rho=rho_now)
