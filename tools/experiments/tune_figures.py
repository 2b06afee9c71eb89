"""Figures of ``formation tune``: the optimisation history and the laws' Pareto fronts (matplotlib)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from formation.tools.analysis.plot import save_figure  # noqa: E402

from .tune import PENALTY  # noqa: E402

COLOURS = {"soca": "tab:blue", "dsmc": "tab:orange", "adfoftsmc": "tab:green", "adfoftsmc-paper": "tab:red"}
LABELS = {"ise": "ISE (paper units)", "itae": "ITAE", "tv": "total variation of u (m/s^2)", "peak": "peak |u| (m/s^2)"}


def _value(row: dict[str, Any], k: int = 0) -> float | None:
    v = row.get("values")
    if not v or v[k] is None or v[k] >= PENALTY:
        return None
    return v[k]


def history(summary: dict[str, Any], path: Path) -> Path:
    """Each trial's (first) objective and the best so far; pruned trials hollow, the default trial starred."""
    rows = summary["trials"]
    fig, ax = plt.subplots(figsize=(7, 4))
    best, xs, ys = float("inf"), [], []
    for r in rows:
        v = _value(r)
        if v is None:
            continue
        hollow = r["state"] == "pruned"
        ax.scatter(r["number"], v, s=12, facecolors="none" if hollow else "tab:blue", edgecolors="tab:blue", lw=0.7)
        if r["state"] == "complete":
            best = min(best, v)
        xs.append(r["number"])
        ys.append(best)
    ax.step(xs, ys, where="post", color="k", lw=1.2, label="best so far")
    d = summary.get("default")
    if d and _value(d) is not None:
        ax.scatter(d["number"], _value(d), marker="*", s=120, color="tab:red", zorder=3, label="scenario's gains")
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel(summary["objective"].split(",")[0] + " (mean over the training seeds)")
    ax.set_title(
        f"{summary['controller']} on {summary['scenario']}, |u| <= {summary['budget_mps2']:g} m/s^2 (hollow: pruned)"
    )
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def pareto(summaries: dict[str, dict[str, Any]], path: Path) -> Path:
    """Every law's Pareto front on one figure, its scenario's gains (the defaults) marked."""
    fig, ax = plt.subplots(figsize=(7, 5))
    names = None
    for law, s in summaries.items():
        names = s["objective"].split(",")
        colour = COLOURS.get(law, "k")
        pts = [(_value(r, 0), _value(r, 1)) for r in s["trials"] if r["state"] == "complete"]
        pts = [p for p in pts if None not in p]
        ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=5, color=colour, alpha=0.25)
        front = sorted(tuple(r["values"]) for r in s["pareto_front"] or [] if r["values"][0] < PENALTY)
        ax.plot([p[0] for p in front], [p[1] for p in front], "o-", ms=3, color=colour, label=f"{law} front")
        d = s.get("default")
        if d and _value(d, 0) is not None:
            mark = "default = paper's gains" if law == "adfoftsmc-paper" else "default"
            ax.scatter(
                _value(d, 0), _value(d, 1), marker="*", s=160, color=colour, edgecolors="k", label=f"{law} {mark}"
            )
    if names:
        ax.set_xlabel(LABELS.get(names[0], names[0]) + ", mean over the training seeds")
        ax.set_ylabel(LABELS.get(names[1], names[1]))
    ax.set_xscale("log")
    ax.set_yscale("log")
    first = next(iter(summaries.values()))
    ax.set_title(f"Pareto fronts on {first['scenario']}, every law's |u| <= {first['budget_mps2']:g} m/s^2")
    ax.legend(fontsize=7)
    return save_figure(fig, path)


def trials_front(summary: dict[str, Any], names: tuple[str, str] = ("ise", "tv")) -> dict[str, Any]:
    """A single-objective study seen on two measures: each complete trial's seed means, its non-dominated set.

    Not a multi-objective search (the sampler aimed at the study's own objective), but every trial
    is a real evaluation, so the set is an upper bound on the law's true front.
    """
    rows = []
    for r in summary["trials"]:
        seeds = r.get("per_seed") or []
        if r["state"] != "complete" or not seeds or any(s.get(n) is None for s in seeds for n in names):
            continue
        rows.append({**r, "values": [sum(s[n] for s in seeds) / len(seeds) for n in names]})
    front = [r for r in rows if not any(o["values"][0] <= r["values"][0] and o["values"][1] <= r["values"][1]
                                        and o["values"] != r["values"] for o in rows)]  # fmt: skip
    default = next((r for r in rows if r["number"] == 0), None)
    return {**summary, "objective": ",".join(names), "trials": rows, "pareto_front": front, "default": default}


def pareto_from_dirs(dirs: list[Path], path: Path) -> Path:
    """``formation tune --pareto-figure DIR...``: DIRs are study folders (or folders of ``<law>/`` folders).

    A two-objective study draws its front; a single-objective one the non-dominated set of its trials
    on ISE and total variation of u (:func:`trials_front`).
    """
    summaries: dict[str, dict[str, Any]] = {}
    for d in dirs:
        found = [d / "tune.json"] if (d / "tune.json").exists() else sorted(d.glob("*/tune.json"))
        for f in found:
            s = json.loads(f.read_text())
            summaries[s["controller"]] = s if s.get("pareto_front") else trials_front(s)
    if not summaries:
        from formation.config import ScenarioError

        raise ScenarioError(f"--pareto-figure {' '.join(map(str, dirs))}: no tune.json found")
    return pareto(summaries, path)
