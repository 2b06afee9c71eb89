"""The generators of the docs' tables (registered by name; see :mod:`.tables`).

Every generator runs in-process simulations (equal to lockstep networked runs) with fixed seeds.
The experiments tables run the points of examples/sweep-delay-loss.toml they show, through the
sweep's own ``point_scenario``, so they are the numbers ``formation sweep`` writes.
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .tables import table

REPO = Path(__file__).resolve().parents[2]
SWEEP_SPEC = REPO / "examples" / "sweep-delay-loss.toml"
LAWS = ("soca", "dsmc", "adfoftsmc")
LAW_TITLES = {"soca": "SOCA", "dsmc": "DSMC", "adfoftsmc": "ADFOFTSMC"}

_cache: dict[Any, dict[str, Any]] = {}


def _simulate_point(args: tuple[str, Any]) -> dict[str, Any]:
    """Worker: one sweep point in-process -> its metrics, E(t) and events."""
    spec_path, point = args
    from formation import scenario as scenario_mod
    from formation.simulation import simulate
    from formation.tools.experiments.sweep import load_spec, point_scenario

    spec = load_spec(Path(spec_path))
    record = simulate(point_scenario(scenario_mod.load(spec.base), spec, point))
    m = record.metrics()
    events = sorted(
        (e for body in (m.get("faults") or {}).values() if isinstance(body, dict) for e in body.get("events") or []),
        key=lambda e: e["t_s"],
    )
    return {"metrics": m, "t": np.asarray(record.t), "E": np.asarray(record.E), "events": events}


def run_points(points: list[Any], spec_path: Path = SWEEP_SPEC) -> list[dict[str, Any]]:
    """Results of sweep ``points`` (cached per process), computed in parallel over the cores."""
    todo = [p for p in dict.fromkeys(points) if (str(spec_path), p) not in _cache]
    if todo:
        jobs = max(1, min(len(todo), os.cpu_count() or 1))
        if jobs == 1:
            results = [_simulate_point((str(spec_path), p)) for p in todo]
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                results = list(pool.map(_simulate_point, [(str(spec_path), p) for p in todo]))
        for p, r in zip(todo, results):
            _cache[(str(spec_path), p)] = r
    return [_cache[(str(spec_path), p)] for p in points]


def _spec():
    from formation.tools.experiments.sweep import load_spec

    return load_spec(SWEEP_SPEC)


def _point(controller: str, seed: int, outage: bool = False, **faults: float):
    from formation.tools.experiments.sweep import Point

    return Point(controller, seed, tuple(sorted(faults.items())), outage=outage)


def _mean_sd(values: list[float], digits: int = 3) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1):.{digits}f}" if v.size > 1 else f"{v.mean():.{digits}f}"


def _prefetch(settings: list[dict[str, Any]], laws: tuple[str, ...] = LAWS) -> None:
    """Run every (law, seed, setting) of a table at once (one pool), before it is formatted."""
    spec = _spec()
    run_points([_point(c, s, **f) for f in settings for c in laws for s in spec.seeds])


def _over_seeds(key: str, *, controller: str, outage: bool = False, **faults: float) -> list[float]:
    spec = _spec()
    res = run_points([_point(controller, s, outage, **faults) for s in spec.seeds])
    if key == "RMSE":
        return [r["metrics"]["indices"]["paper"]["RMSE"] for r in res]
    return [r["metrics"][key] for r in res]


def _seed_note() -> str:
    spec = _spec()
    return (
        f"Mean ± standard deviation over seeds {', '.join(map(str, spec.seeds))}; "
        f"{spec.duration_s:g} s runs of `{spec.base}`; RMSE in m."
    )


@table("experiments-delay", slow=True)
def experiments_delay() -> str:
    """RMSE against the delay on every share link, per law (sweep points)."""
    delays = (0.0, 20.0, 40.0, 80.0)
    _prefetch([{"delay_ms": d, "loss": 0.0} for d in delays])
    lines = ["| delay on every link | SOCA | DSMC | ADFOFTSMC |", "|---|---|---|---|"]
    for delay in delays:
        cells = [_mean_sd(_over_seeds("RMSE", controller=c, delay_ms=delay, loss=0.0)) for c in LAWS]
        lines.append(f"| {delay:g} ms | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", _seed_note()])


@table("experiments-loss", slow=True)
def experiments_loss() -> str:
    """RMSE and final E of every law against Bernoulli loss on every share link."""
    losses = (0.0, 0.2, 0.4, 0.6)
    _prefetch([{"delay_ms": 0.0, "loss": x} for x in losses])
    head = "| loss on every link | " + " | ".join(f"{LAW_TITLES[c]} RMSE" for c in LAWS)
    head += " | " + " | ".join(f"{LAW_TITLES[c]} final E (m)" for c in LAWS) + " |"
    lines = [head, "|---" * (1 + 2 * len(LAWS)) + "|"]
    for loss in losses:
        cells = [_mean_sd(_over_seeds("RMSE", controller=c, delay_ms=0.0, loss=loss)) for c in LAWS]
        cells += [_mean_sd(_over_seeds("final_E", controller=c, delay_ms=0.0, loss=loss)) for c in LAWS]
        lines.append(f"| {loss:g} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", _seed_note()])


@table("experiments-burst", slow=True)
def experiments_burst() -> str:
    """Gilbert-Elliott burst loss: RMSE and final E of every law per (p, r)."""
    spec = _spec()
    grid = next(g for g in spec.grids if "ge_p" in g)
    _prefetch([{"ge_p": p, "ge_r": r} for p in grid["ge_p"] for r in grid["ge_r"]])
    head = "| p | r | mean loss | mean burst | " + " | ".join(f"{LAW_TITLES[c]} RMSE" for c in LAWS)
    head += " | " + " | ".join(f"{LAW_TITLES[c]} final E (m)" for c in LAWS) + " |"
    lines = [head, "|---" * (4 + 2 * len(LAWS)) + "|"]
    for p in grid["ge_p"]:
        for r in grid["ge_r"]:
            rmse = [np.mean(_over_seeds("RMSE", controller=c, ge_p=p, ge_r=r)) for c in LAWS]
            final = [np.mean(_over_seeds("final_E", controller=c, ge_p=p, ge_r=r)) for c in LAWS]
            cells = [f"{p:g}", f"{r:g}", f"{p / (p + r):.0%}", f"{1 / r:.3g} msgs"]
            cells += [f"{v:.3f}" for v in rmse] + [f"{v:.2f}" for v in final]
            lines.append("| " + " | ".join(cells) + " |")
    note = f"Means over seeds {', '.join(map(str, spec.seeds))}; {spec.duration_s:g} s runs of `{spec.base}`."
    return "\n".join([*lines, "", note])


def _E_at(res: dict[str, Any], t_s: float) -> float:
    return float(res["E"][int(np.searchsorted(res["t"], t_s - 1e-9))])


@table("experiments-outage", slow=True)
def experiments_outage() -> str:
    """The cut link: E(t) during and after the window, per law, range over seeds."""
    spec = _spec()
    start, end = spec.outage["start_s"], spec.outage["end_s"]
    lines = [
        f"| law | peak E in the window (m) | E at {end + 2:g} s (m) | E at {end + 3:g} s (m) | final E (m) |",
        "|---|---|---|---|---|",
    ]
    run_points([_point(c, s, outage=True) for c in LAWS for s in spec.seeds])
    for c in LAWS:
        res = run_points([_point(c, s, outage=True) for s in spec.seeds])

        def rng(vals: list[float]) -> str:
            return f"{min(vals):.2f}-{max(vals):.2f}"

        peak = [float(r["E"][(r["t"] >= start) & (r["t"] <= end + 1)].max()) for r in res]
        after2 = [_E_at(r, end + 2) for r in res]
        after3 = [_E_at(r, end + 3) for r in res]
        final = [r["metrics"]["final_E"] for r in res]
        lines.append(f"| {LAW_TITLES[c]} | {rng(peak)} | {rng(after2)} | {rng(after3)} | {rng(final)} |")
    note = f"Range (min-max) over seeds {', '.join(map(str, spec.seeds))}; window {start:g}-{end:g} s."
    return "\n".join([*lines, "", note])


@table("experiments-outage-events")
def experiments_outage_events() -> str:
    """Safe stops and resumes of the cut-link run, seed 1, per law (cheap: three runs)."""
    spec = _spec()
    seed = spec.seeds[0]
    lines = ["| law | safe stops | first stop | last stop | first resume | last resume |", "|---|---|---|---|---|---|"]
    run_points([_point(c, seed, outage=True) for c in LAWS])
    for c in LAWS:
        (res,) = run_points([_point(c, seed, outage=True)])
        stops = [e["t_s"] for e in res["events"] if e["kind"] == "safe_stop"]
        resumes = [e["t_s"] for e in res["events"] if e["kind"] == "resume"]

        def t(vals: list[float], pick) -> str:
            return f"{pick(vals):.2f} s" if vals else "-"

        cells = [str(len(stops)), t(stops, min), t(stops, max), t(resumes, min), t(resumes, max)]
        lines.append(f"| {LAW_TITLES[c]} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", f"Seed {seed}; times are simulated time from the start of the run."])


# ---------------------------------------------------------------- tutorial: formation compare

TUTORIAL_SCENARIO = "paper-100hz"
TUTORIAL_DURATION_S = 5.0
_tutorial_records: dict[tuple[str, int], Any] = {}


def _tutorial_runs(tmp: Path, runs: dict[str, tuple[str, int]]) -> dict[str, Any]:
    """Simulate each (law, seed) as ``formation simulate`` does and read it back with load_run."""
    from formation import scenario as scenario_mod
    from formation.rundir import load_run
    from formation.simulation import simulate

    base = scenario_mod.load(TUTORIAL_SCENARIO)
    out = {}
    for name, (law, seed) in runs.items():
        if (law, seed) not in _tutorial_records:  # the two tutorial tables share their seed-1 runs
            s = base.with_overrides(controller=law, seed=seed, duration_s=TUTORIAL_DURATION_S)
            _tutorial_records[(law, seed)] = simulate(s)
        _tutorial_records[(law, seed)].save(tmp / name)
        out[name] = load_run(tmp / name)
    return out


@table("tutorial-compare")
def tutorial_compare() -> str:
    """`formation compare runs/soca5 runs/adf5`: the table it prints."""
    from formation.tools.analysis.compare import side_by_side, side_by_side_markdown

    with tempfile.TemporaryDirectory() as tmp:
        runs = _tutorial_runs(Path(tmp), {"soca5": ("soca", 1), "adf5": ("adfoftsmc", 1)})
        return side_by_side_markdown(side_by_side(list(runs.values())))


@table("tutorial-compare-seeds")
def tutorial_compare_seeds() -> str:
    """`formation compare --a runs/soca-s{1,2,3} --b runs/adf-s{1,2,3}`: the table it prints."""
    from formation.tools.analysis.compare import groups, groups_markdown

    with tempfile.TemporaryDirectory() as tmp:
        names = {f"soca-s{s}": ("soca", s) for s in (1, 2, 3)} | {f"adf-s{s}": ("adfoftsmc", s) for s in (1, 2, 3)}
        runs = _tutorial_runs(Path(tmp), names)
        a = [runs[f"soca-s{s}"] for s in (1, 2, 3)]
        b = [runs[f"adf-s{s}"] for s in (1, 2, 3)]
        text = groups_markdown(groups(a, b))
        # the group lines name the temporary directories: print them as the tutorial's paths
        return text.replace(str(Path(tmp)), "runs")


# ---------------------------------------------------------------- results.md (placed by its owner)


@table("results-table1", slow=True)
def results_table1() -> str:
    """Table 1 on the paper's scenario (15 s, seed 1), paper convention, beside the printed values."""
    from formation import scenario as scenario_mod
    from formation.metrics import PAPER_TABLE1
    from formation.simulation import simulate
    from formation.tools.analysis.conventions import INDEX_NAMES, convention_note

    base = scenario_mod.load("paper")
    laws = ("soca", "dsmc", "adfoftsmc", "adfoftsmc-paper")
    idx = {c: simulate(base.with_overrides(controller=c)).metrics()["indices"]["paper"] for c in laws}
    head = "| index | " + " | ".join(f"{c} | printed" if c in PAPER_TABLE1 else c for c in laws) + " |"
    cols = sum(2 if c in PAPER_TABLE1 else 1 for c in laws)
    lines = [head, "|---" * (cols + 1) + "|"]
    for k in INDEX_NAMES:
        cells = []
        for c in laws:
            digits = 4 if k == "RMSE" else 1  # as Table 1 prints them
            cells.append(f"{idx[c][k]:.{digits}f}")
            if c in PAPER_TABLE1:
                cells.append(f"{PAPER_TABLE1[c][k]:.{digits}f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    period = 1.0 / base.rates.sensor_hz
    return "\n".join([*lines, "", f"{convention_note('paper', period)}; {base.duration_s:g} s, seed {base.seed}."])
