"""``formation reproduce``: the paper's Table 1 from the in-process simulation, with figures.

Runs SOCA, DSMC, ADFOFTSMC (the consistent law) and ADFOFTSMC as printed on one scenario and seed,
writes each run into ``DIR/<controller>/`` and a comparison into ``DIR/table1.md`` and
``DIR/table1.json``: the project's indices (paper convention) beside the paper's printed ones, the
ratios to SOCA, and the control effort of every law (peak |u|, total variation of u).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from formation import scenario as scenario_mod
from formation.metrics import INDICES, PAPER_TABLE1
from formation.results import finite_or_null
from formation.simulation import simulate
from formation.tools.analysis.conventions import convention_note
from formation.tools.cli.progress import Progress

CONTROLLERS = ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")


def table(results: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Indices, the paper's values and the ratios to SOCA, per controller."""
    base = results["soca"]["indices"]["paper"]
    rows: dict[str, Any] = {}
    for c, m in results.items():
        idx = m["indices"]["paper"]
        paper = PAPER_TABLE1.get(c)
        rows[c] = {
            "measured": idx,
            "integral": m["indices"]["integral"],
            "paper": paper,
            "ratio_to_soca": {k: idx[k] / base[k] for k in INDICES},
            "paper_ratio_to_soca": {k: paper[k] / PAPER_TABLE1["soca"][k] for k in INDICES} if paper else None,
            "final_E": m["final_E"],
            "settling_time_s": m["settling_time_s"],
            "max_abs_u_mps2": m["max_abs_u_mps2"],
            "u_total_variation_mps2": m["u_total_variation_mps2"],
            "max_abs_torque_Nm": m["max_abs_torque_Nm"],
        }
    return rows


def is_papers_team(s: scenario_mod.Scenario) -> bool:
    """True when ``s`` is the paper's experiment (its team, graph, start and duration) at any rate:
    only then do the paper's printed Table 1 values belong beside the measured ones."""
    paper = scenario_mod.load("paper")
    return (s.leader, s.followers, s.duration_s) == (paper.leader, paper.followers, paper.duration_s)


def markdown(rows: dict[str, Any], s: scenario_mod.Scenario, sample_period_s: float | None = None) -> str:
    names = list(rows)
    papers = is_papers_team(s)
    budget = (
        f", every law's |u| capped at {s.agent.max_accel_mps2:g} m/s^2" if s.agent.max_accel_mps2 < float("inf") else ""
    )
    title = "Table 1 reproduced" if papers else "The four laws compared (not the paper's experiment: no Table 1 beside)"
    lines = [
        f"# {title}: scenario `{s.name}`, {s.duration_s:g} s, seed {s.seed}{budget}",
        "",
        f"Indices in the {convention_note('paper', sample_period_s)}."
        + (" `paper` columns are the values printed in Table 1." if papers else ""),
        "",
        "| index | " + " | ".join(f"{n} | paper" if papers else n for n in names) + " |",
        "|---|" + ("---|---|" if papers else "---|") * len(names),
    ]
    for k in INDICES:
        cells = []
        for n in names:
            r = rows[n]
            cells.append(f"{r['measured'][k]:.4g}")
            if papers:
                cells.append(f"{r['paper'][k]:.4g}" if r["paper"] else "-")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Ratio to SOCA (measured, and as printed in the paper):" if papers else "Ratio to SOCA:",
        "",
        "| index | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for k in INDICES:
        cells = []
        for n in names:
            r = rows[n]
            printed = f" ({r['paper_ratio_to_soca'][k]:.2f})" if papers and r["paper_ratio_to_soca"] else ""
            cells.append(f"{r['ratio_to_soca'][k]:.2f}{printed}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Control effort and convergence:",
        "",
        "| | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for key, label, fmt in (
        ("max_abs_u_mps2", "peak abs(u), m/s^2", "{:.2f}"),
        ("u_total_variation_mps2", "total variation of u, m/s^2", "{:.0f}"),
        ("max_abs_torque_Nm", "peak abs(torque), N m", "{:.2e}"),
        ("final_E", "final E, m", "{:.4f}"),
        ("settling_time_s", "settling time (E within 5% of E(0)), s", "{:.2f}"),
    ):
        cells = [("never" if rows[n][key] is None else fmt.format(rows[n][key])) for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def base_scenario(
    scenario_name: str = "paper",
    duration_s: float | None = None,
    seed: int | None = None,
    budget_mps2: float | None = None,
) -> scenario_mod.Scenario:
    """The scenario ``reproduce`` runs every law on (``with_overrides(controller=...)`` gives each run)."""
    base = scenario_mod.load(scenario_name).with_overrides(duration_s=duration_s, seed=seed)
    if budget_mps2 is not None:
        import dataclasses

        base = dataclasses.replace(base, agent=dataclasses.replace(base.agent, max_accel_mps2=float(budget_mps2)))
        base.agent.check("--budget")
    return base


def reproduce(
    out: Path,
    duration_s: float | None = None,
    seed: int | None = None,
    scenario_name: str = "paper",
    budget_mps2: float | None = None,
) -> int:
    """Run every law on one scenario; ``budget_mps2`` caps every law's |u| (a matched effort budget)."""
    out = Path(out)
    base = base_scenario(scenario_name, duration_s, seed, budget_mps2)
    results = {}
    records = {}
    for c in CONTROLLERS:
        s = base.with_overrides(controller=c)
        record = simulate(s, Progress(f"reproduce {s.name} {c:16s}"))
        results[c] = record.save(out / c)
        records[c] = record
    rows = table(results)
    (out / "table1.json").write_text(
        json.dumps(
            finite_or_null(
                {"scenario": base.name, "duration_s": base.duration_s, "seed": base.seed, "controllers": rows}
            ),
            indent=2,
        )
        + "\n"
    )
    (out / "table1.md").write_text(markdown(rows, base, results["soca"].get("sample_period_s")))
    (out / "scenario.toml").write_text(base.to_toml())
    try:
        from formation.tools.experiments import figures
    except ImportError:
        print("matplotlib is not installed: no figures (pip install '.[plots]')")
    else:
        for path in figures.paper_figures(records, out):
            print(f"wrote {path}")
    print((out / "table1.md").read_text())
    return 0
