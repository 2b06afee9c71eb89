"""What ``formation tune`` searches: per law, the gains it exposes to the tuner and their bounds.

One table for every law, so that the effort of the search is the same for each: every gain that
shapes the closed loop is searched over a range wide enough to hold both the documented default and
the gains a new user would try, log-uniformly when the gain is a rate or a scale (k_p 0.5 .. 100
spans two and a half decades). Structural choices stay fixed: the fractional order a = 0.78 and
b = 7/9 (the paper's), the switching and adaptation modes, the boundary-layer rule.
``leakage`` may be 0 (no sigma-modification), so it is searched linearly.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from formation.config import ScenarioError
from formation.controllers import LAWS


@dataclasses.dataclass(frozen=True)
class Bound:
    """One searched gain: ``low <= value <= high``, sampled log-uniformly when ``log``."""

    low: float
    high: float
    log: bool = True
    unit: str = ""


SPACES: dict[str, dict[str, Bound]] = {
    "soca": {
        "k_p": Bound(0.5, 100.0, unit="1/s^2"),
        "k_v": Bound(0.5, 30.0, unit="1/s"),
    },
    "dsmc": {
        "lam": Bound(0.2, 20.0, unit="1/s"),
        "k": Bound(0.01, 10.0, unit="m/s^2"),
    },
    "adfoftsmc": {
        "alpha1": Bound(0.1, 10.0),
        "alpha2": Bound(0.1, 10.0),
        "k_s": Bound(0.1, 20.0, unit="1/s"),
        "rho_max": Bound(0.5, 10.0, unit="m/s^2"),
        "leakage": Bound(0.0, 1.0, log=False),
    },
    "adfoftsmc-paper": {
        "alpha1": Bound(0.1, 10.0),
        "alpha2": Bound(0.1, 10.0),
        "gamma": Bound(0.5, 50.0),
    },
}


def check_space(law: str, space: dict[str, Bound], where: str = "search space") -> None:
    """A one-line ScenarioError for a law or bound the tuner cannot use."""
    if law not in LAWS:
        raise ScenarioError(f"{where}: --controller {law!r}: unknown law (known: {', '.join(LAWS)})")
    fields = {f.name for f in dataclasses.fields(LAWS[law][0])}
    for key, b in space.items():
        if key not in fields:
            raise ScenarioError(f"{where}: {law}.{key}: not a gain of {law} (gains: {', '.join(sorted(fields))})")
        ok = math.isfinite(b.low) and math.isfinite(b.high) and b.low < b.high and (not b.log or b.low > 0)
        if not ok:
            raise ScenarioError(
                f"{where}: {law}.{key} = [{b.low}, {b.high}]: need finite low < high"
                + (" and low > 0 for a log scale" if b.log else "")
            )
    if not space:
        raise ScenarioError(f"{where}: {law}: empty search space")


def parse_space(law: str, text: str | None) -> dict[str, Bound]:
    """The law's default space, or one given as ``"k_p=1:50,k_v=0.5:20"`` (log scale unless ``:lin``)."""
    if not text:
        space = dict(SPACES[law]) if law in SPACES else {}
        check_space(law, space)
        return space
    space = {}
    for item in text.split(","):
        key, sep, rng = item.strip().partition("=")
        parts = rng.split(":")
        try:
            if not sep or len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] not in ("log", "lin")):
                raise ValueError
            space[key.strip()] = Bound(float(parts[0]), float(parts[1]), log=len(parts) == 2 or parts[2] == "log")
        except ValueError:
            raise ScenarioError(f"--space {item!r}: expected GAIN=LOW:HIGH[:log|:lin]") from None
    check_space(law, space)
    return space


def defaults(law: str, gains: Any, space: dict[str, Bound]) -> dict[str, float]:
    """The scenario's gains for the searched keys, clipped into the bounds (the study's first trial)."""
    return {k: min(max(float(getattr(gains, k)), b.low), b.high) for k, b in space.items()}


def markdown_table() -> str:
    """The search spaces as a Markdown table (for docs/results.md)."""
    lines = ["| law | gain | low | high | scale | unit |", "|---|---|---|---|---|---|"]
    for law, space in SPACES.items():
        for key, b in space.items():
            lines.append(f"| `{law}` | `{key}` | {b.low:g} | {b.high:g} | {'log' if b.log else 'linear'} | {b.unit} |")
    return "\n".join(lines)
