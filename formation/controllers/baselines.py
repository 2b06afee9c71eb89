"""The two baselines of the paper's comparison, in their standard distributed forms.

The paper cites them ([31], [32]) without giving their equations or gains; these are the usual
forms, named as such. Default gains are each law's best found under the same peak-effort budget
as the sliding laws (max |u| <= 4 m/s^2) at 1 kHz and 100 Hz; they are not tuned down.

- SOCA, second-order consensus with a time-varying reference (Ren 2007 form):
  u_i = (1/kappa_i) [ sum_j a_ij u_j + b_i u_n - k_p e_i - k_v e_i' ]
- DSMC, distributed sliding mode control: s_i = e_i' + lambda e_i,
  u_i = (1/kappa_i) [ sum_j a_ij u_j + b_i u_n - lambda e_i' - k sign(s_i) ]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import require
from ..scalar import as_floats, sign
from .base import FormationLaw, LawOutput

_ZERO = np.zeros(2)


@dataclass(frozen=True)
class SocaGains:
    k_p: float = 6.0  # position gain, 1/s^2
    k_v: float = 4.0  # velocity gain, 1/s

    def check(self, where: str) -> None:
        require(self.k_p > 0, where, "k_p", self.k_p, "must be > 0")
        require(self.k_v > 0, where, "k_v", self.k_v, "must be > 0")


class Soca(FormationLaw):
    name = "soca"

    def step(self, e, edot, coupling, neighbour_abs_s):
        # per axis on Python floats (the same operations in the same order as the formula above)
        k_p, k_v, kappa = self.gains.k_p, self.gains.k_v, self.kappa
        (e0, e1), (ed0, ed1), (c0, c1) = as_floats(e), as_floats(edot), as_floats(coupling)
        u = np.array(((c0 - k_p * e0 - k_v * ed0) / kappa, (c1 - k_p * e1 - k_v * ed1) / kappa))
        return LawOutput(u=u, u_shared=u, S=_ZERO, rho=_ZERO)


@dataclass(frozen=True)
class DsmcGains:
    lam: float = 2.5  # sliding surface slope lambda, 1/s
    k: float = 1.0  # switching gain, m/s^2

    def check(self, where: str) -> None:
        require(self.lam > 0, where, "lam", self.lam, "must be > 0")
        require(self.k >= 0, where, "k", self.k, "must be >= 0")


class Dsmc(FormationLaw):
    name = "dsmc"

    def step(self, e, edot, coupling, neighbour_abs_s):
        lam, k, kappa = self.gains.lam, self.gains.k, self.kappa
        (e0, e1), (ed0, ed1), (c0, c1) = as_floats(e), as_floats(edot), as_floats(coupling)
        s0, s1 = ed0 + lam * e0, ed1 + lam * e1
        u = np.array(((c0 - lam * ed0 - k * sign(s0)) / kappa, (c1 - lam * ed1 - k * sign(s1)) / kappa))
        return LawOutput(u=u, u_shared=u, S=np.array((s0, s1)), rho=_ZERO)
