"""The generators of the docs' tables (registered by name; see :mod:`.tables`).

Every generator runs in-process simulations (equal to lockstep networked runs) with fixed seeds,
through the code of the command that produces the numbers, so a table is what that command prints:

- the experiments tables run the points of examples/sweep-delay-loss.toml they show, through the
  sweep's own ``point_scenario`` (the numbers ``formation sweep`` writes);
- the results tables at the hand-picked gains run ``formation reproduce``'s scenarios
  (:func:`~formation.tools.experiments.reproduce.base_scenario`, its ``table`` of rows);
- the held-out tables run ``formation reproduce --tuned examples/tuned`` (its ``evaluation_jobs``,
  ``run_one`` and ``markdown``): the shipped tuned gains and the defaults on seeds 6-25;
- control.md's and robots.md's tables (:mod:`.control_tables`) run ``formation simulate``'s runs of
  the scenarios they describe, sharing ``reproduce``'s where they are the same run.

A generator declares the runs it needs (``needs``); :func:`prefetch` makes every run that the
tables being processed need at once, in one process pool over the cores (the longest first), with
the compiled physics in the workers (the same bits, ~40 % less CPU), and keeps the results for
the life of the process, so tables that share runs (Table 1, its ratios, the claim) make them once.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from formation.tools.experiments.reproduce import CONTROLLERS as REPRODUCE_LAWS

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


# ---------------------------------------------------------------- results.md: formation reproduce

FIVE_SEEDS = (1, 2, 3, 4, 5)
BUDGET_MPS2 = 4.0


def _reproduce_jobs(scenario: str = "paper", seed: int | None = None, budget: float | None = None) -> list[Job]:
    """The runs of ``formation reproduce [--scenario S] [--seed N] [--budget B]``, one per law.

    The seed is always explicit, so that ``--seed 1`` and the scenario's own seed 1 are one run."""
    if seed is None:
        seed = _scenario_seed(scenario)
    return [("reproduce", scenario, seed, budget, c) for c in REPRODUCE_LAWS]


@functools.cache
def _scenario_seed(name: str) -> int:
    from formation import scenario as scenario_mod

    return scenario_mod.load(name).seed


def _reproduce(scenario: str = "paper", seed: int | None = None, budget: float | None = None) -> dict[str, Any]:
    """``reproduce``'s rows (its ``table``: indices, ratios to SOCA, effort) of those runs."""
    from formation.tools.experiments.reproduce import table as reproduce_table

    return reproduce_table(dict(zip(REPRODUCE_LAWS, _metrics(_reproduce_jobs(scenario, seed, budget)))))


def _metrics(jobs: list[Job]) -> list[dict[str, Any]]:
    """metrics.json of each run of ``jobs`` (reproduce or scenario jobs)."""
    return [r["metrics"] for r in results(jobs)]


def _grouped(v: float) -> str:
    """A whole number, its thousands set off by a space from 10 000 on (117 831; 8393)."""
    return f"{v:,.0f}".replace(",", " ") if abs(v) >= 10_000 else f"{v:.0f}"


def _sig(v: float, digits: int) -> str:
    """``digits`` significant digits, never in exponent form for numbers >= 1."""
    return f"{v:.0f}" if abs(v) >= 10 ** (digits - 1) else f"{v:.{digits}g}"


def _law_header(first: str = "index", laws: tuple[str, ...] = REPRODUCE_LAWS) -> list[str]:
    return [
        f"| {first} | ".replace("|  |", "| |") + " | ".join(LAW_TITLES[c] for c in laws) + " |",
        "|---" * (len(laws) + 1) + "|",
    ]


@table("results-table1", slow=True, needs=_reproduce_jobs)
def results_table1() -> str:
    """Table 1 on the paper's scenario (15 s, seed 1), paper convention, beside the printed values."""
    from formation import scenario as scenario_mod
    from formation.metrics import PAPER_TABLE1
    from formation.tools.analysis.conventions import INDEX_NAMES, convention_note

    base = scenario_mod.load("paper")
    rows = _reproduce()
    idx = {c: rows[c]["measured"] for c in REPRODUCE_LAWS}
    head = "| index | " + " | ".join(f"{c} | printed" if c in PAPER_TABLE1 else c for c in REPRODUCE_LAWS) + " |"
    cols = sum(2 if c in PAPER_TABLE1 else 1 for c in REPRODUCE_LAWS)
    lines = [head, "|---" * (cols + 1) + "|"]
    for k in INDEX_NAMES:
        cells = []
        for c in REPRODUCE_LAWS:
            digits = 4 if k == "RMSE" else 1  # as Table 1 prints them
            cells.append(f"{idx[c][k]:.{digits}f}")
            if c in PAPER_TABLE1:
                cells.append(f"{PAPER_TABLE1[c][k]:.{digits}f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    period = 1.0 / base.rates.sensor_hz
    return "\n".join([*lines, "", f"{convention_note('paper', period)}; {base.duration_s:g} s, seed {base.seed}."])


@table("results-table1-ratios", slow=True, needs=_reproduce_jobs)
def results_table1_ratios() -> str:
    """Table 1's ratios to SOCA, measured (and as printed in the paper), `paper`, seed 1."""
    from formation.metrics import INDICES

    rows = _reproduce()
    others = REPRODUCE_LAWS[1:]
    lines = _law_header("index", others)
    for k in INDICES:
        cells = []
        for c in others:
            printed = rows[c]["paper_ratio_to_soca"]
            cells.append(f"{rows[c]['ratio_to_soca'][k]:.2f}" + (f" ({printed[k]:.2f})" if printed else ""))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@table("results-table1-effort", slow=True, needs=_reproduce_jobs)
def results_table1_effort() -> str:
    """Control effort and convergence of the Table 1 runs (`paper`, seed 1)."""
    from formation.results import SETTLING_FRACTION

    rows = _reproduce()
    metrics = dict(zip(REPRODUCE_LAWS, _metrics(_reproduce_jobs())))
    e0 = {metrics[c]["settling_band_m"] / SETTLING_FRACTION for c in REPRODUCE_LAWS}
    assert len(e0) == 1, "every law starts from the same formation"
    lines = _law_header("")
    for key, label, fmt in (
        ("max_abs_u_mps2", "peak abs(u), m/s²", "{:.2f}".format),
        ("u_total_variation_mps2", "total variation of u, m/s²", _grouped),
        ("final_E", "final E, m", "{:.3f}".format),
        (
            "settling_time_s",
            f"settling time (E within {SETTLING_FRACTION:.0%} of E(0) = {e0.pop():.2f} m), s".replace("%", " %"),
            "{:.2f}".format,
        ),
    ):
        cells = ["never" if rows[c][key] is None else fmt(rows[c][key]) for c in REPRODUCE_LAWS]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


@table("results-five-seeds", slow=True, needs=lambda: [j for s in FIVE_SEEDS for j in _reproduce_jobs(seed=s)])
def results_five_seeds() -> str:
    """Table 1's indices over seeds 1-5 (`formation reproduce --seed N`), mean ± standard deviation."""
    from formation.metrics import INDICES

    per_seed = [_reproduce(seed=s) for s in FIVE_SEEDS]
    lines = _law_header()
    for k in INDICES:
        cells = []
        for c in REPRODUCE_LAWS:
            v = np.array([rows[c]["measured"][k] for rows in per_seed])
            fmt = "{:.3f}".format if k == "RMSE" else _grouped
            cells.append(f"{fmt(v.mean())} ± {fmt(v.std(ddof=1))}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    seeds = f"{FIVE_SEEDS[0]}-{FIVE_SEEDS[-1]}"
    return "\n".join([*lines, "", f"Mean ± standard deviation over seeds {seeds}; `paper`, 15 s; paper convention."])


@table("results-budget", slow=True, needs=lambda: _reproduce_jobs(budget=BUDGET_MPS2))
def results_budget() -> str:
    """`formation reproduce --budget 4`: Table 1 with every law's |u| capped, and the ratio to SOCA."""
    from formation.metrics import INDICES

    rows = _reproduce(budget=BUDGET_MPS2)
    lines = [
        "| index | " + " | ".join(LAW_TITLES[c] for c in REPRODUCE_LAWS) + " | ADFOFTSMC / SOCA |",
        "|---" * (len(REPRODUCE_LAWS) + 2) + "|",
    ]
    for k in INDICES:
        cells = [
            f"{rows[c]['measured'][k]:.4f}" if k == "RMSE" else _grouped(rows[c]["measured"][k]) for c in REPRODUCE_LAWS
        ]
        cells.append(f"{rows['adfoftsmc']['ratio_to_soca'][k]:.2f}")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    note = f"`paper`, 15 s, seed 1, every law's |u| ≤ {BUDGET_MPS2:g} m/s²; paper convention."
    return "\n".join([*lines, "", note])


@table("results-100hz", needs=lambda: _reproduce_jobs("paper-100hz"))
def results_100hz() -> str:
    """`formation reproduce --scenario paper-100hz`: the laws at deployment rates, hand-picked gains."""
    rows = _reproduce("paper-100hz")
    lines = _law_header()
    for label, get, fmt in (
        ("RMSE", lambda r: r["measured"]["RMSE"], "{:.4f}".format),
        ("ISE", lambda r: r["measured"]["ISE"], _grouped),
        ("ITAE", lambda r: r["measured"]["ITAE"], _grouped),
        ("final E, m", lambda r: r["final_E"], "{:.3f}".format),
        ("peak abs(u), m/s²", lambda r: r["max_abs_u_mps2"], lambda v: _sig(v, 3)),
    ):
        lines.append(f"| {label} | " + " | ".join(fmt(get(rows[c])) for c in REPRODUCE_LAWS) + " |")
    return "\n".join([*lines, "", "15 s, seed 1, paper convention (E sampled at 100 Hz)."])


# ---------------------------------------------------------------- results.md: formation reproduce --tuned

HELD_OUT = "6-25"  # reproduce --tuned's default seeds
TRAIN = "1-5"  # the seeds the shipped gains were tuned on (the tune command in results.md)


def _tuned() -> tuple[dict[str, Any], dict[str, Any]]:
    """The shipped tuned scenarios (examples/tuned) and the same with each law's documented defaults."""
    from formation.tools.experiments.tune_reproduce import defaults_of, load_tuned

    tuned = load_tuned(TUNED_DIR)
    return tuned, {law: defaults_of(s, law) for law, s in tuned.items()}


def _networks() -> dict[str, dict[str, float]]:
    from formation.tools.experiments.tune_reproduce import NETWORKS

    return NETWORKS


def _evaluation_jobs(which: str, net: dict[str, float], seeds: str = HELD_OUT) -> list[Job]:
    """``reproduce --tuned``'s runs of the tuned (or default) gains of every law on ``seeds``."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import evaluation_jobs

    scenarios = _tuned()[0 if which == "tuned" else 1]
    jobs = evaluation_jobs(scenarios, parse_seeds(seeds), net)
    return [("evaluation", text, seed, tuple(sorted(n.items()))) for text, seed, n, _ in jobs]


def _evaluate(which: str, net: dict[str, float], seeds: str = HELD_OUT) -> dict[str, dict[str, np.ndarray]]:
    """Per law and measure, the values over ``seeds`` (reproduce --tuned's ``evaluate``)."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import per_law

    scenarios = _tuned()[0 if which == "tuned" else 1]
    return per_law(scenarios, parse_seeds(seeds), results(_evaluation_jobs(which, net, seeds)))


def _held_out_jobs(title: str) -> list[Job]:
    net = _networks()[title]
    return _evaluation_jobs("tuned", net) + _evaluation_jobs("default", net)


def _held_out(title: str) -> str:
    """``reproduce --tuned examples/tuned``'s table of one network, without its heading."""
    from formation.tools.experiments.tune import parse_seeds
    from formation.tools.experiments.tune_reproduce import markdown

    net = _networks()[title]
    text = markdown(title, _evaluate("tuned", net), _evaluate("default", net), {}, parse_seeds(HELD_OUT))
    heading, blank, *rest = text.split("\n")
    assert heading == f"### {title}" and blank == "", "tune_reproduce.markdown starts with its heading"
    return "\n".join(rest)


CLEAN, FAULTY = "clean", "faulty (20 ms delay, 20 % loss)"


@table("results-held-out-clean", slow=True, needs=lambda: _held_out_jobs(CLEAN))
def results_held_out_clean() -> str:
    """`formation reproduce --tuned examples/tuned`: tuned and default gains, seeds 6-25, clean network."""
    return _held_out(CLEAN)


@table("results-held-out-faulty", slow=True, needs=lambda: _held_out_jobs(FAULTY))
def results_held_out_faulty() -> str:
    """The same, with 20 ms delay and 20 % loss on every share link."""
    return _held_out(FAULTY)


@table("results-search-space")
def results_search_space() -> str:
    """What `formation tune` searches: every law's gains and their bounds (tune_space.SPACES)."""
    from formation.tools.experiments.tune_space import markdown_table

    return markdown_table()


def _tuned_gains_jobs() -> list[Job]:
    return _evaluation_jobs("default", {}, TRAIN) + _evaluation_jobs("tuned", {}, TRAIN)


@table("results-tuned-gains", slow=True, needs=_tuned_gains_jobs)
def results_tuned_gains() -> str:
    """The shipped tuned gains (examples/tuned) beside the defaults, with their training ISE (seeds 1-5)."""
    from formation.tools.experiments.tune_space import SPACES

    tuned, defaults = _tuned()
    ise = {"default": _evaluate("default", {}, TRAIN), "tuned": _evaluate("tuned", {}, TRAIN)}

    def gains(s: Any, law: str, fmt: str) -> str:
        return ", ".join(f"{k} {getattr(s.gains[law], k):{fmt}}" for k in SPACES[law])

    lines = ["| law | default gains (training ISE) | tuned gains (training ISE) |", "|---|---|---|"]
    for law in tuned:
        d = f"{gains(defaults[law], law, 'g')} ({ise['default'][law]['ISE'].mean():.0f})"
        t = f"{gains(tuned[law], law, '.3g')} ({ise['tuned'][law]['ISE'].mean():.0f})"
        lines.append(f"| `{law}` | {d} | {t} |")
    note = (
        f"Training ISE: the mean ISE (paper convention) over seeds {TRAIN}, |u| ≤ "
        f"{next(iter(tuned.values())).agent.max_accel_mps2:g} m/s², the tuner's objective."
    )
    return "\n".join([*lines, "", note])


def _claim_jobs() -> list[Job]:
    return _reproduce_jobs() + _held_out_jobs(CLEAN) + _held_out_jobs(FAULTY)


@table("results-claim", slow=True, needs=_claim_jobs)
def results_claim() -> str:
    """The claim, four ways: ADFOFTSMC's ISE ratios and the ranking on ISE in every setting."""
    from formation.metrics import PAPER_TABLE1

    def ratio(r: float) -> str:
        return f"{r:.2f}" + (f" ({r:.3f})" if abs(r - 1) < 0.02 else "")

    def row(setting: str, ise: dict[str, float]) -> str:
        ranking = ", ".join(LAW_TITLES[c] for c in sorted(ise, key=ise.__getitem__))
        a = ise["adfoftsmc"]
        return f"| {setting} | {ratio(a / ise['soca'])} | {ratio(a / ise['dsmc'])} | {ranking} |"

    def held_out(which: str, title: str) -> dict[str, float]:
        return {c: float(v["ISE"].mean()) for c, v in _evaluate(which, _networks()[title]).items()}

    rows = _reproduce()
    budget = next(iter(_tuned()[0].values())).agent.max_accel_mps2
    cap = f"\\|u\\| ≤ {budget:g} m/s²"
    seeds = f"held-out seeds {HELD_OUT}"
    lines = [
        "| setting | ADFOFTSMC / SOCA, ISE | ADFOFTSMC / DSMC, ISE | ranking on ISE (best first) |",
        "|---|---|---|---|",
        row("as printed in the paper (Table 1)", {c: PAPER_TABLE1[c]["ISE"] for c in LAWS}),
        row(
            "the paper's gains and our documented defaults, `paper` (1 kHz), no cap, seed 1",
            {c: rows[c]["measured"]["ISE"] for c in REPRODUCE_LAWS},
        ),
        row(f"the same gains, `paper-100hz`, {cap}, {seeds}", held_out("default", CLEAN)),
        row(
            f"**every law tuned the same way** (200 trials each), `paper-100hz`, {cap}, {seeds}, clean network",
            held_out("tuned", CLEAN),
        ),
        row("the same tuned gains, 20 ms delay and 20 % loss on every share link", held_out("tuned", FAULTY)),
    ]
    return "\n".join(lines)


from . import control_tables  # noqa: E402, F401  (registers the tables of control.md and robots.md)
