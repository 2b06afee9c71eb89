"""An example formation law written against the documented interface (docs/laws.md): PD consensus.

This is a teaching example, not a law from the paper and not tuned: it shows the shape of a law a
user's package adds. Per axis, with e_i the formation error (m), e_i' its rate (m/s) and the
coupling term c_i = sum_j a_ij u_j + b_i u_n (m/s^2) built from the neighbours' shared accelerations:

    w_i = -k_p e_i - k_d e_i'                  the PD feedback, clipped to |w_i| <= max_feedback_mps2
    u_i = (feedforward c_i + w_i) / kappa_i    kappa_i = d_i + b_i, the number of inputs used

With ``feedforward = 1`` and no clip it is the same law as the built-in ``soca`` (second-order
consensus), which the tests use to check the plug-in path number for number. ``feedforward = 0``
gives plain PD consensus, which lags a moving leader: the residual error grows with the leader's
acceleration.

Use it from a scenario file (the module must be importable by every process)::

    controller = "pd_consensus:PdConsensus"      # with PYTHONPATH=examples/laws

    [gains."pd_consensus:PdConsensus"]
    k_p = 6.0
    k_d = 4.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from formation.config import require
from formation.controllers import FormationLaw, LawOutput

_ZERO = np.zeros(2)


@dataclass(frozen=True)
class PdConsensusGains:
    """Gains of the PD consensus law; every one has a default (an empty gains table is valid)."""

    k_p: float = 6.0  # position gain, 1/s^2
    k_d: float = 4.0  # velocity gain, 1/s
    feedforward: float = 1.0  # weight of the neighbours' accelerations (1: full, 0: none)
    max_feedback_mps2: float = math.inf  # clip of the PD feedback per axis, m/s^2 (inf: none)

    INFINITE_OK: ClassVar[tuple[str, ...]] = ("max_feedback_mps2",)  # inf means "no clip" (files may say inf)

    def check(self, where: str) -> None:
        """Called when a scenario file is read: a bad value is a one-line error naming the key."""
        require(self.k_p > 0, where, "k_p", self.k_p, "must be > 0")
        require(self.k_d > 0, where, "k_d", self.k_d, "must be > 0")
        require(0.0 <= self.feedforward <= 1.0, where, "feedforward", self.feedforward, "must be in [0, 1]")
        require(self.max_feedback_mps2 > 0, where, "max_feedback_mps2", self.max_feedback_mps2, "must be > 0")


class PdConsensus(FormationLaw):
    """PD consensus with an optional acceleration feed-forward (see the module docstring)."""

    name = "pd-consensus"
    Gains = PdConsensusGains  # how the registry finds the gains of a plug-in law

    def step(self, e, edot, coupling, neighbour_abs_s):
        g = self.gains
        if math.isinf(g.max_feedback_mps2):
            u = (g.feedforward * coupling - g.k_p * e - g.k_d * edot) / self.kappa
        else:
            feedback = np.clip(-g.k_p * e - g.k_d * edot, -g.max_feedback_mps2, g.max_feedback_mps2)
            u = (g.feedforward * coupling + feedback) / self.kappa
        # neighbours couple to the acceleration this robot applies; no sliding variable, no adaptation
        return LawOutput(u=u, u_shared=u, S=_ZERO, rho=_ZERO)
