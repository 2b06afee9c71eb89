"""The generators of the docs' tables (registered by name; see :mod:`.tables`).

Every generator runs in-process simulations (equal to lockstep networked runs) with fixed seeds,
through the code of the command that produces the numbers, so a table is what that command prints:

- the experiments tables run the points of examples/sweep-delay-loss.toml they show, through the
  sweep's own ``point_scenario`` (the numbers ``formation sweep`` writes);
- the results tables at the hand-picked gains run ``formation reproduce``'s scenarios
  (:func:`~formation.tools.experiments.reproduce.base_scenario`, its ``table`` of rows);
- the held-out tables run ``formation reproduce --tuned examples/tuned`` (its ``evaluation_jobs``,
  ``run_one`` and ``markdown``): the shipped tuned gains and the defaults on seeds 6-25;
- results.md's tables are in :mod:`.results_tables`; control.md's and robots.md's
  (:mod:`.control_tables`, :mod:`.vehicle_tables`) run ``formation simulate``'s runs of
  the scenarios they describe, sharing ``reproduce``'s where they are the same run.

A generator declares the runs it needs (``needs``); :func:`prefetch` makes every run that the
tables being processed need at once, in one process pool over the cores (the longest first), with
the compiled physics in the workers (the same bits, ~40 % less CPU), and keeps the results for
the life of the process, so tables that share runs (Table 1, its ratios, the claim) make them once.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from .tables import table

REPO = Path(__file__).resolve().parents[2]
SWEEP_SPEC = REPO / "examples" / "sweep-delay-loss.toml"
TUNED_DIR = REPO / "examples" / "tuned"
LAWS = ("soca", "dsmc", "adfoftsmc")
LAW_TITLES = {"soca": "SOCA", "dsmc": "DSMC", "adfoftsmc": "ADFOFTSMC", "adfoftsmc-paper": "as printed"}

# A job is a hashable tuple naming one run; its first item is its kind (see _work):
#   ("sweep", spec_path, point)                        -> metrics, E(t), events of a sweep point
#   ("reproduce", scenario, seed, budget, controller)  -> the summary (see _summary) of a `formation reproduce` run
#   ("scenario", toml_text)                            -> the summary of `formation simulate` of that scenario
#   ("evaluation", toml_text, seed, net_items)         -> the row `formation reproduce --tuned` keeps
Job = tuple[Any, ...]
_cache: dict[Job, Any] = {}


def _simulate_point(args: tuple[str, Any]) -> dict[str, Any]:
    """One sweep point in-process -> its metrics, E(t) and events."""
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


def _summary(record: Any) -> dict[str, Any]:
    """What the tables read of a run: metrics.json's content and a few time series (small to send back).

    ``t``, ``E``: the ground-truth samples; per control tick ``t_control``, the largest component of
    |u| (``u_peak``), the largest |u| of a follower (``u_norm_peak``), the largest and the mean rho
    over the followers' axes (``rho_max``, ``rho_mean``) and the followers' largest wheel torque
    (``torque_peak``)."""
    u, rho, torques = (np.asarray(x, float) for x in (record.u, record.rho, record.torques))
    followers = [record.scenario.robot_ids.index(f.id) for f in record.scenario.followers]
    empty = np.zeros(0)
    return {
        "metrics": record.metrics(),
        "t": np.asarray(record.t, float),
        "E": np.asarray(record.E, float),
        "t_control": np.asarray(record.t_control, float),
        "u_peak": np.abs(u).max(axis=(1, 2)) if u.size else empty,
        "u_norm_peak": np.linalg.norm(u, axis=2).max(axis=1) if u.size else empty,
        "rho_max": rho.max(axis=(1, 2)) if rho.size else empty,
        "rho_mean": rho.mean(axis=(1, 2)) if rho.size else empty,
        "torque_peak": np.abs(torques[:, followers]).max(axis=(1, 2)) if torques.size else empty,
    }


def _work(job: Job) -> Any:
    """Worker: one job (any kind), on the compiled physics when Numba is installed (same bits)."""
    from formation import compiled_physics

    compiled_physics.enable()
    kind = job[0]
    if kind == "sweep":
        return _simulate_point((job[1], job[2]))
    if kind == "reproduce":
        from formation.simulation import simulate
        from formation.tools.experiments.reproduce import base_scenario

        _, name, seed, budget, controller = job
        return _summary(simulate(base_scenario(name, None, seed, budget).with_overrides(controller=controller)))
    if kind == "scenario":
        import tomllib

        from formation import scenario as scenario_mod
        from formation.simulation import simulate

        with np.errstate(over="ignore", invalid="ignore"):  # a table may show a run that diverges
            return _summary(simulate(scenario_mod.parse(tomllib.loads(job[1]), "docs-tables")))
    if kind == "evaluation":
        from formation.tools.experiments.tune_reproduce import run_one

        _, text, seed, net = job
        return run_one((text, seed, dict(net), None))
    raise ValueError(f"unknown job kind {kind!r}")


def _cost(job: Job) -> float:
    """A rough relative cost, to start the longest runs first (1 kHz control costs ~10 times 100 Hz)."""
    if job[0] == "scenario":
        import tomllib

        data = tomllib.loads(job[1])
        return data["duration_s"] / 15.0 * (10.0 if data["rates"]["control_hz"] >= 1000 else 1.0)
    return 10.0 if job[0] == "reproduce" and job[1] == "paper" else 1.0


def prefetch(jobs: Iterable[Job]) -> None:
    """Make every job not yet made, in parallel over the cores, and keep the results."""
    todo = sorted((j for j in dict.fromkeys(jobs) if j not in _cache), key=_cost, reverse=True)
    if not todo:
        return
    workers = max(1, min(len(todo), os.cpu_count() or 1))
    if workers == 1:
        from formation import compiled_physics

        was = compiled_physics.enabled()
        try:
            results = [_work(j) for j in todo]
        finally:
            compiled_physics.enable(was)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_work, todo))
    _cache.update(zip(todo, results))


def results(jobs: list[Job]) -> list[Any]:
    """The results of ``jobs`` (made now if not made yet), in their order."""
    prefetch(jobs)
    return [_cache[j] for j in jobs]


# ---------------------------------------------------------------- experiments.md: the sweep's points


def _sweep_job(point: Any, spec_path: Path = SWEEP_SPEC) -> Job:
    return ("sweep", str(spec_path), point)


def run_points(points: list[Any], spec_path: Path = SWEEP_SPEC) -> list[dict[str, Any]]:
    """Results of sweep ``points`` (made once per process, in parallel over the cores)."""
    return results([_sweep_job(p, spec_path) for p in points])


def _spec():
    from formation.tools.experiments.sweep import load_spec

    return load_spec(SWEEP_SPEC)


def _point(controller: str, seed: int, outage: bool = False, **faults: float):
    from formation.tools.experiments.sweep import Point

    return Point(controller, seed, tuple(sorted(faults.items())), outage=outage)


def _mean_sd(values: list[float], digits: int = 3) -> str:
    v = np.asarray(values, float)
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1):.{digits}f}" if v.size > 1 else f"{v.mean():.{digits}f}"


def _settings_jobs(settings: list[dict[str, Any]], laws: tuple[str, ...] = LAWS) -> list[Job]:
    """Every (law, seed, setting) of a table: the sweep points it shows."""
    spec = _spec()
    return [_sweep_job(_point(c, s, **f)) for f in settings for c in laws for s in spec.seeds]


def _outage_jobs(seeds: tuple[int, ...] | None = None) -> list[Job]:
    spec = _spec()
    return [_sweep_job(_point(c, s, outage=True)) for c in LAWS for s in (seeds or spec.seeds)]


DELAYS = (0.0, 20.0, 40.0, 80.0)
LOSSES = (0.0, 0.2, 0.4, 0.6)


def _burst_settings() -> list[dict[str, float]]:
    grid = next(g for g in _spec().grids if "ge_p" in g)
    return [{"ge_p": p, "ge_r": r} for p in grid["ge_p"] for r in grid["ge_r"]]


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


@table("experiments-delay", needs=lambda: _settings_jobs([{"delay_ms": d, "loss": 0.0} for d in DELAYS]))
def experiments_delay() -> str:
    """RMSE against the delay on every share link, per law (sweep points)."""
    delays = DELAYS
    lines = ["| delay on every link | SOCA | DSMC | ADFOFTSMC |", "|---|---|---|---|"]
    for delay in delays:
        cells = [_mean_sd(_over_seeds("RMSE", controller=c, delay_ms=delay, loss=0.0)) for c in LAWS]
        lines.append(f"| {delay:g} ms | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", _seed_note()])


@table("experiments-loss", needs=lambda: _settings_jobs([{"delay_ms": 0.0, "loss": x} for x in LOSSES]))
def experiments_loss() -> str:
    """RMSE and final E of every law against Bernoulli loss on every share link."""
    losses = LOSSES
    head = "| loss on every link | " + " | ".join(f"{LAW_TITLES[c]} RMSE" for c in LAWS)
    head += " | " + " | ".join(f"{LAW_TITLES[c]} final E (m)" for c in LAWS) + " |"
    lines = [head, "|---" * (1 + 2 * len(LAWS)) + "|"]
    for loss in losses:
        cells = [_mean_sd(_over_seeds("RMSE", controller=c, delay_ms=0.0, loss=loss)) for c in LAWS]
        cells += [_mean_sd(_over_seeds("final_E", controller=c, delay_ms=0.0, loss=loss)) for c in LAWS]
        lines.append(f"| {loss:g} | " + " | ".join(cells) + " |")
    return "\n".join([*lines, "", _seed_note()])


@table("experiments-burst", needs=lambda: _settings_jobs(_burst_settings()))
def experiments_burst() -> str:
    """Gilbert-Elliott burst loss: RMSE and final E of every law per (p, r)."""
    spec = _spec()
    grid = next(g for g in spec.grids if "ge_p" in g)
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


@table("experiments-outage", needs=_outage_jobs)
def experiments_outage() -> str:
    """The cut link: E(t) during and after the window, per law, range over seeds."""
    spec = _spec()
    start, end = spec.outage["start_s"], spec.outage["end_s"]
    lines = [
        f"| law | peak E in the window (m) | E at {end + 2:g} s (m) | E at {end + 3:g} s (m) | final E (m) |",
        "|---|---|---|---|---|",
    ]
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


@table("experiments-outage-events", needs=lambda: _outage_jobs(_spec().seeds[:1]))
def experiments_outage_events() -> str:
    """Safe stops and resumes of the cut-link run, seed 1, per law (cheap: three runs)."""
    spec = _spec()
    seed = spec.seeds[0]
    lines = ["| law | safe stops | first stop | last stop | first resume | last resume |", "|---|---|---|---|---|---|"]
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


# the other docs' tables register themselves when imported (after this module's names exist)
from . import control_tables, results_tables, vehicle_tables  # noqa: E402, F401
