"""Writing a scenario back as TOML: every key, defaults included, that
:func:`formation.scenario.parse` reads back to an equal scenario."""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING, Any

from .config import as_table
from .process_faults import process_faults_table
from .robot import RobotParams

if TYPE_CHECKING:
    from .scenario import Scenario


def toml_value(v: Any) -> str:
    """One TOML value (bool, int, float with +-inf, string, list)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are valid TOML basic-string escapes
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def toml_table(header: str, table: dict[str, Any]) -> list[str]:
    """The lines of ``[header]`` (none for ``""``: top-level keys or an array table's body) and its keys."""
    lines = [f"[{header}]"] if header else []
    lines += [f"{k} = {toml_value(v)}" for k, v in table.items()]
    return lines


def dump_toml(s: Scenario) -> str:
    """Write a scenario as TOML that :func:`~formation.scenario.parse` reads back to an equal scenario."""
    out = [f"# formation-hil scenario (resolved from {s.source})", ""]
    out += toml_table(
        "",
        {
            "name": s.name,
            "description": s.description,
            "duration_s": s.duration_s,
            "seed": s.seed,
            "controller": s.controller,
        },
    )
    out += [""] + toml_table("rates", as_table(s.rates))
    out += [""] + toml_table("plant", as_table(s.plant))
    out += [""] + toml_table("agent", as_table(s.agent))
    out += ["", "# parameters every robot shares; a [leader] or [[followers]] table may override any of them"]
    out += toml_table("robot", as_table(s.robot))

    def overrides(p: RobotParams) -> dict[str, Any]:
        base = as_table(s.robot)
        return {k: v for k, v in as_table(p).items() if base[k] != v}

    out += [""] + toml_table(
        "leader",
        {
            "id": s.leader.id,
            "initial_pose": s.leader.initial_pose,
            **({"command": s.leader.command} if s.leader.command is not None else {}),
            **overrides(s.leader.params),
        },
    )
    out += toml_table("leader.reference", as_table(s.leader.reference))
    out += toml_table("leader.tracking", as_table(s.leader.tracking))
    for f in s.followers:
        out += ["", "[[followers]]"]
        out += toml_table(
            "",
            {
                "id": f.id,
                "initial_pose": f.initial_pose,
                "offset_m": f.offset_m,
                "hears": f.hears,
                **({"command": f.command} if f.command is not None else {}),
                **overrides(f.params),
            },
        )
    for law, gains in s.gains.items():
        key = law if law.replace("-", "").replace("_", "").isalnum() else json.dumps(law)  # "module:Class" quoted
        out += [""] + toml_table(f"gains.{key}", as_table(gains))
    net = s.network.as_table()
    out += ["", "# injected network faults (all zero: none)"]
    for channel in ("sensor", "actuation", "share"):
        out += toml_table(f"network.{channel}", net[channel])
    for section in ("links", "outages"):
        for row in net[section]:
            out += ["", f"[[network.{section}]]"] + toml_table("", row)
    for row in process_faults_table(s.process_faults):
        out += ["", "[[process_faults]]"] + toml_table("", row)
    return "\n".join(out) + "\n"
