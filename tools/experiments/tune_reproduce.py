"""``formation reproduce --tuned DIR``: Table 1 with every law at its tuned gains, on held-out seeds.

Each law runs at the gains ``formation tune`` found (``DIR/<law>/scenario.toml``, or a shipped
``DIR/<law>.toml`` such as ``examples/tuned/``) and, for reference, at its documented defaults, both
under the budget the gains were tuned with, on seeds the tuner never saw (6-25 by default), on a
clean network and with 20 ms delay and 20 % loss on every share link. Per index: mean ± standard
deviation over the seeds, and a paired comparison of ADFOFTSMC against each other law on the same
seeds: an exact two-sided sign-flip permutation test on the per-seed differences (numpy only, so the
p-values do not depend on whether scipy is installed, and no normality is assumed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from formation import scenario as scenario_mod
from formation.config import ScenarioError
from formation.controllers import LAWS
from formation.results import finite_or_null

from .reproduce import CONTROLLERS, INDICES
from .tune import parse_seeds
from .tune_space import SPACES

EFFORT = ("max_abs_u_mps2", "u_total_variation_mps2", "final_E")
NETWORKS = {"clean": {}, "faulty (20 ms delay, 20 % loss)": {"latency_ms": 20.0, "loss": 0.2}}
REFERENCE = "adfoftsmc"  # the proposed law, compared with each other one


def load_tuned(directory: Path) -> dict[str, scenario_mod.Scenario]:
    """The tuned scenario of every law found in ``directory``."""
    out = {}
    for law in CONTROLLERS:
        for path in (directory / law / "scenario.toml", directory / f"{law}.toml"):
            if path.exists():
                s = scenario_mod.load(path)
                if s.controller != law:
                    raise ScenarioError(f"{path}: controller = {s.controller!r}, expected {law!r}")
                out[law] = s
                break
    if not out:
        raise ScenarioError(f"reproduce --tuned {directory}: no <law>/scenario.toml or <law>.toml found")
    return out


def defaults_of(tuned: scenario_mod.Scenario, law: str) -> scenario_mod.Scenario:
    """The same scenario and budget with the law's documented default gains."""
    gains = dict(tuned.gains)
    gains[law] = LAWS[law][0]()
    return dataclasses.replace(tuned, gains=gains)


def run_one(job: tuple[str, int, dict[str, float], str | None]) -> dict[str, float]:
    """One evaluation run; with a cache folder, a run already made (same scenario, seed, faults) is read back."""
    from formation import compiled_physics
    from formation.simulation import simulate

    compiled_physics.enable()  # many runs per worker: the compiled physics pays (same bits)
    text, seed, net, cache = job
    path = None
    if cache is not None:
        body = "\n".join(line for line in text.splitlines() if not line.startswith("#"))  # not the source comment
        key = hashlib.sha1(json.dumps([body, seed, net], sort_keys=True).encode()).hexdigest()[:20]
        path = Path(cache) / f"{key}.json"
        if path.exists():
            return json.loads(path.read_text())
    s = scenario_mod.parse(tomllib.loads(text), "tuned").with_overrides(seed=seed, **net)
    m = simulate(s).metrics()
    row = {**m["indices"]["paper"], **{k: m[k] for k in EFFORT}}
    if path is not None:
        path.write_text(json.dumps(row))  # non-finite values stay readable: json writes NaN/Infinity
    return row


def evaluation_jobs(
    scenarios: dict[str, scenario_mod.Scenario],
    seeds: tuple[int, ...],
    net: dict[str, float],
    cache: Path | None = None,
) -> list[tuple[str, int, dict[str, float], str | None]]:
    """The :func:`run_one` jobs of an evaluation: every law's scenario on every seed, law by law."""
    where = None if cache is None else str(cache)
    # the name and description do not change a run: leave them out of the cache key
    texts = [dataclasses.replace(s, name="evaluation", description="").to_toml() for s in scenarios.values()]
    return [(text, seed, net, where) for text in texts for seed in seeds]


def evaluate(
    scenarios: dict[str, scenario_mod.Scenario],
    seeds: tuple[int, ...],
    net: dict[str, float],
    workers: int,
    cache: Path | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """Per law, per measure: the values over ``seeds`` (in seed order)."""
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
    jobs = evaluation_jobs(scenarios, seeds, net, cache)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        results = list(pool.map(run_one, jobs, chunksize=2))
    return per_law(scenarios, seeds, results)


def per_law(
    scenarios: dict[str, scenario_mod.Scenario], seeds: tuple[int, ...], results: list[dict[str, float]]
) -> dict[str, dict[str, np.ndarray]]:
    """The results of :func:`evaluation_jobs` (in their order), per law and measure, over ``seeds``."""
    out = {}
    for k, law in enumerate(scenarios):
        rows = results[k * len(seeds) : (k + 1) * len(seeds)]
        out[law] = {key: np.array([r[key] for r in rows], dtype=float) for key in (*INDICES, *EFFORT)}
    return out


def paired_permutation_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p of mean(a - b) = 0 by exact sign flips of the paired differences (n <= 20), else 2e5 draws."""
    d = np.asarray(a, float) - np.asarray(b, float)
    if not np.all(np.isfinite(d)):
        return math.nan
    n = len(d)
    observed = abs(d.sum())
    if n <= 20:
        signs = 1 - 2 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)
    else:
        signs = np.random.default_rng(0).choice((-1, 1), size=(200_000, n))
    sums = np.abs(signs @ d)
    return float(np.mean(sums >= observed - 1e-12 * max(1.0, observed)))


def _num(v: float, sig: int) -> str:
    """``sig`` significant digits, but never in exponent form for numbers >= 1 (1.98e+04 reads badly)."""
    return f"{v:.0f}" if abs(v) >= 10 ** (sig - 1) else f"{v:.{sig}g}"


def _cell(v: np.ndarray) -> str:
    if not np.all(np.isfinite(v)):
        return "diverged"
    return f"{_num(v.mean(), 4)} ± {_num(v.std(ddof=1), 2)}" if len(v) > 1 else _num(v.mean(), 4)


def markdown(title: str, tuned: dict, default: dict, gains: dict[str, dict], seeds: tuple[int, ...]) -> str:
    laws = list(tuned)
    comparisons = [law for law in laws if law != REFERENCE]
    alpha = 0.05 / max(1, len(comparisons) * len(INDICES))
    lines = [
        f"### {title}",
        "",
        f"Mean ± standard deviation over seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} seeds, held out from tuning), "
        "paper convention. Top: tuned gains; bottom: documented defaults, same budget.",
        "",
        "| index | " + " | ".join(f"{law} tuned" for law in laws) + " |",
        "|---|" + "---|" * len(laws),
    ]
    for key in (*INDICES, *EFFORT):
        lines.append(f"| {key} | " + " | ".join(_cell(tuned[law][key]) for law in laws) + " |")
    lines += ["", "| index | " + " | ".join(f"{law} default" for law in laws) + " |", "|---|" + "---|" * len(laws)]
    for key in (*INDICES, *EFFORT):
        lines.append(f"| {key} | " + " | ".join(_cell(default[law][key]) for law in laws) + " |")
    if REFERENCE in tuned and comparisons:
        lines += [
            "",
            f"Paired comparison, tuned {REFERENCE} minus tuned other law, same seeds: mean difference "
            f"(negative: {REFERENCE} better) and two-sided sign-flip permutation p; ** marks p < {alpha:.4f} "
            f"(0.05 Bonferroni-corrected for {len(comparisons) * len(INDICES)} comparisons).",
            "",
            "| index | " + " | ".join(f"vs {law}" for law in comparisons) + " |",
            "|---|" + "---|" * len(comparisons),
        ]
        for key in INDICES:
            cells = []
            for law in comparisons:
                d = tuned[REFERENCE][key] - tuned[law][key]
                p = paired_permutation_p(tuned[REFERENCE][key], tuned[law][key])
                mark = " **" if p < alpha else ""
                cells.append(
                    "n/a"
                    if math.isnan(p)
                    else f"{'+' if d.mean() >= 0 else '-'}{_num(abs(d.mean()), 3)} (p = {p:.2g}){mark}"
                )
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def reproduce_tuned(
    directory: Path, out: Path, seeds: str = "6-25", scenario_name: str | None = None, workers: int = 0
) -> int:
    """Evaluate the tuned and the default gains of every law; write DIR_OUT/tuned_table.{md,json}."""
    del scenario_name  # the scenario is the one the gains were tuned on (inside each tuned file)
    directory, out = Path(directory), Path(out)
    eval_seeds = parse_seeds(seeds)
    tuned = load_tuned(directory)
    defaults = {law: defaults_of(s, law) for law, s in tuned.items()}
    gains = {law: {k: getattr(s.gains[law], k) for k in vars(s.gains[law])} for law, s in tuned.items()}
    workers = workers or os.cpu_count() or 1
    out.mkdir(parents=True, exist_ok=True)
    doc = ["# Table 1 at matched tuning effort", ""]
    data: dict[str, Any] = {"seeds": list(eval_seeds), "gains": gains, "networks": {}}
    budget = next(iter(tuned.values())).agent.max_accel_mps2
    doc.append(f"Every law's |u| capped at {budget:g} m/s^2 (the tuning budget). Tuned gains:")
    doc.append("")
    for law, g in gains.items():
        shown = ", ".join(f"{k} = {g[k]:.4g}" for k in SPACES.get(law, {}))
        doc.append(f"- `{law}`: {shown}")
    doc.append("")
    for title, net in NETWORKS.items():
        t = evaluate(tuned, eval_seeds, net, workers, out / "runs")
        d = evaluate(defaults, eval_seeds, net, workers, out / "runs")
        doc.append(markdown(title, t, d, gains, eval_seeds))
        data["networks"][title] = {
            "tuned": {law: {k: v.tolist() for k, v in m.items()} for law, m in t.items()},
            "default": {law: {k: v.tolist() for k, v in m.items()} for law, m in d.items()},
            "paired_p": {
                law: {k: paired_permutation_p(t[REFERENCE][k], t[law][k]) for k in INDICES}
                for law in t
                if law != REFERENCE and REFERENCE in t
            },
        }
    text = "\n".join(doc)
    (out / "tuned_table.md").write_text(text)
    (out / "tuned_table.json").write_text(json.dumps(finite_or_null(data), indent=1) + "\n")
    print(text)
    return 0


__all__ = [
    "defaults_of",
    "evaluate",
    "evaluation_jobs",
    "load_tuned",
    "markdown",
    "paired_permutation_p",
    "per_law",
    "reproduce_tuned",
    "run_one",
]
