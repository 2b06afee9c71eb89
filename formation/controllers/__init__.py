"""The formation laws, by name: the built-ins, installed plug-ins and ``module:Class`` paths.

A scenario's ``controller`` (and ``--controller``) names a law one of three ways (docs/laws.md):

- a built-in: ``soca``, ``dsmc``, ``adfoftsmc``, ``adfoftsmc-paper`` (:data:`LAWS`);
- an installed plug-in: a name in the entry point group ``formation.laws`` (a package's
  ``[project.entry-points."formation.laws"] mylaw = "mypkg.laws:MyLaw"``);
- a ``module:Class`` path to a :class:`FormationLaw` subclass importable by every process
  (installed, or on ``PYTHONPATH``).

A law class other than a built-in carries its gains type as the class attribute ``Gains`` (a frozen
dataclass with ``check(where)``). Every failure to find a law is a :class:`LawError`: one line
naming the law and what is missing.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from importlib import metadata
from typing import Any

from ..config import ScenarioError
from .adfoftsmc import Adfoftsmc, AdfoftsmcGains
from .adfoftsmc_paper import AdfoftsmcPaper, PaperGains
from .base import FormationLaw, LawOutput
from .baselines import Dsmc, DsmcGains, Soca, SocaGains

ENTRY_POINT_GROUP = "formation.laws"

LAWS: dict[str, tuple[type, type[FormationLaw]]] = {
    "adfoftsmc": (AdfoftsmcGains, Adfoftsmc),
    "adfoftsmc-paper": (PaperGains, AdfoftsmcPaper),
    "dsmc": (DsmcGains, Dsmc),
    "soca": (SocaGains, Soca),
}


class LawError(ScenarioError):
    """A law cannot be found or is not a usable law; ``reason`` is the message without the name."""

    def __init__(self, name: str, reason: str):
        super().__init__(f"law {name!r}: {reason}")
        self.law, self.reason = name, reason


@functools.cache
def plugins() -> dict[str, metadata.EntryPoint]:
    """The installed laws: entry points of the group ``formation.laws`` (built-in names win)."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP) if ep.name not in LAWS}


def law_names() -> tuple[str, ...]:
    """Every law known by name: the built-ins, then the installed plug-ins."""
    return (*LAWS, *sorted(plugins()))


def _checked(name: str, law: Any) -> tuple[type, type[FormationLaw]]:
    if not (isinstance(law, type) and issubclass(law, FormationLaw)):
        raise LawError(name, f"{law!r} is not a FormationLaw subclass (formation.controllers.FormationLaw)")
    gains = getattr(law, "Gains", None)
    if not (isinstance(gains, type) and dataclasses.is_dataclass(gains)):
        raise LawError(name, f"class {law.__name__} has no Gains dataclass (a class attribute: Gains = MyGains)")
    if not gains.__dataclass_params__.frozen:
        raise LawError(name, f"{law.__name__}.Gains ({gains.__name__}) must be a frozen dataclass")
    try:
        gains()
    except TypeError:
        raise LawError(name, f"{law.__name__}.Gains ({gains.__name__}) needs a default for every gain") from None
    return gains, law


def _import(name: str, module: str, attr: str) -> Any:
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        missing = exc.name or module
        raise LawError(name, f"no module named {missing!r} (install it, or put it on PYTHONPATH)") from None
    except Exception as exc:  # the user's module itself is broken: say where, in one line
        raise LawError(name, f"importing {module!r} failed: {type(exc).__name__}: {exc}") from None
    obj: Any = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise LawError(name, f"module {module!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


@functools.cache
def resolve_law(name: str) -> tuple[type, type[FormationLaw]]:
    """(gains dataclass, law class) of ``name``: a built-in, a plug-in or ``module:Class``."""
    if not isinstance(name, str) or not name:
        raise LawError(str(name), "a law is named by a string")
    if name in LAWS:
        return LAWS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        if not module or not attr:
            raise LawError(name, "a path is module:Class, e.g. mypkg.laws:MyLaw")
        return _checked(name, _import(name, module, attr))
    ep = plugins().get(name)
    if ep is None:
        raise LawError(name, f"unknown law (known: {', '.join(law_names())}; or a module:Class path)")
    try:
        law = ep.load()
    except Exception as exc:
        raise LawError(name, f"entry point {ep.value!r} failed to load: {type(exc).__name__}: {exc}") from None
    return _checked(name, law)


def gains_type(name: str) -> type:
    """The gains dataclass of law ``name``."""
    return resolve_law(name)[0]


def make_law(name: str, gains: Any, kappa: float, h: float) -> FormationLaw:
    """Instantiate the law ``name`` for one follower (``kappa`` = d_i + b_i, ``h`` the control period, s)."""
    return resolve_law(name)[1](gains, kappa, h)


__all__ = [
    "ENTRY_POINT_GROUP",
    "LAWS",
    "FormationLaw",
    "LawError",
    "LawOutput",
    "gains_type",
    "law_names",
    "make_law",
    "plugins",
    "resolve_law",
]
