"""The formation laws, by name. Each entry: (gains dataclass, law class)."""

from __future__ import annotations

from typing import Any

from .adfoftsmc import Adfoftsmc, AdfoftsmcGains
from .adfoftsmc_paper import AdfoftsmcPaper, PaperGains
from .base import FormationLaw, LawOutput
from .baselines import Dsmc, DsmcGains, Soca, SocaGains

LAWS: dict[str, tuple[type, type[FormationLaw]]] = {
    "adfoftsmc": (AdfoftsmcGains, Adfoftsmc),
    "adfoftsmc-paper": (PaperGains, AdfoftsmcPaper),
    "dsmc": (DsmcGains, Dsmc),
    "soca": (SocaGains, Soca),
}


def make_law(name: str, gains: Any, kappa: float, h: float) -> FormationLaw:
    """Instantiate the law ``name`` for one follower."""
    return LAWS[name][1](gains, kappa, h)


__all__ = ["LAWS", "FormationLaw", "LawOutput", "make_law"]
