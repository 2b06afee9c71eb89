"""``formation sweep SPEC.toml --out DIR``: network-fault experiments over a grid, with figures.

A spec names a base scenario and a grid: controllers x seeds x one or more ``[[grids]]`` tables,
each the Cartesian product of fault settings applied to every inter-robot (share) link
(``delay_ms``, ``jitter_ms``, ``loss``, ``ge_p``, ``ge_r``, ``ge_1_h``, ``ge_1_k``, ``duplicate``,
``reorder``) and, optionally, the followers' ``stale_policy``. An optional ``[outage]`` table adds
one run per controller and seed with a scheduled cut, for the E(t)-with-fault-window figure.

Lockstep (the default) runs every point in-process with :func:`formation.simulation.simulate`,
in parallel over the machine's cores: a lockstep run over Zenoh gives the same numbers (to the
bit, which the test suite checks), only slower. ``--networked`` runs each point as a lockstep team
of processes instead, and ``--clock wall`` runs the grid in real time, one run at a time. Points
already in DIR (their ``metrics.json`` exists) are skipped, so an interrupted sweep resumes.

Output: ``DIR/results.csv`` (one row per run: parameters and all indices in both conventions),
``DIR/summary.json`` (mean and standard deviation over seeds), ``DIR/runs/<point>/`` per run, and
with matplotlib ``DIR/index_vs_delay.png``, ``DIR/index_vs_loss.png``, ``DIR/ge_heatmap_<law>.png``,
``DIR/outage_E.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import itertools
import json
import multiprocessing
import os
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation import scenario as scenario_mod
from formation.config import ScenarioError, coerce, fail, require
from formation.controllers import LAWS
from formation.faults import LinkFaultSpec
from formation.metrics import INDICES
from formation.scenario import STALE_POLICIES, Scenario
from formation.tools.cli.progress import Progress

from . import sweep_run

GRID_KEYS = ("delay_ms", "jitter_ms", "loss", "ge_p", "ge_r", "ge_1_h", "ge_1_k", "duplicate", "reorder")


@dataclass(frozen=True)
class Point:
    controller: str
    seed: int
    faults: tuple[tuple[str, Any], ...]  # share-link settings (and stale_policy)
    outage: bool = False
    process_faults: str = ""  # name of the spec's [[process_faults]] variant ("": the base's)

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.faults)

    @property
    def id(self) -> str:
        parts = [self.controller, f"seed{self.seed}"] + [f"{k}{v}" for k, v in self.faults]
        if self.outage:
            parts.append("outage")
        if self.process_faults:
            parts.append(f"pf-{self.process_faults}")
        text = "_".join(parts)
        digest = hashlib.sha1(text.encode()).hexdigest()[:6]
        return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)[:100] + f"_{digest}"


@dataclass(frozen=True)
class SweepSpec:
    source: Path
    base: str
    duration_s: float | None
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    grids: tuple[dict[str, tuple[Any, ...]], ...]
    outage: dict[str, Any] | None
    # [[process_faults]] variants: name -> the rows of the scenario's [[process_faults]] (wall clock)
    process_faults: tuple[tuple[str, tuple[dict[str, Any], ...]], ...] = ()

    def points(self) -> list[Point]:
        seen: dict[Point, None] = {}
        variants = [name for name, _ in self.process_faults] or [""]
        for grid in self.grids:
            keys = sorted(grid)
            for values in itertools.product(*(grid[k] for k in keys)):
                faults = tuple(zip(keys, values))
                for variant in variants:
                    for c in self.controllers:
                        for seed in self.seeds:
                            seen.setdefault(Point(c, seed, faults, process_faults=variant), None)
        if self.outage is not None:
            for c in self.controllers:
                for seed in self.seeds:
                    seen.setdefault(Point(c, seed, (), outage=True), None)
        return list(seen)


def load_spec(path: Path) -> SweepSpec:
    """Read and check a sweep spec; errors name the file, key and value."""
    where = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{where}: no such sweep spec") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{where}: not valid TOML: {exc}") from None
    known = ("base", "duration_s", "controllers", "seeds", "grids", "outage", "process_faults")
    for k in data:
        if k not in known:
            fail(where, k, data[k], f"unknown key (known keys: {', '.join(known)})")
    base = coerce(str, data.get("base", "paper-100hz"), where, "base")
    if base not in scenario_mod.BUILTIN:
        candidate = (Path(path).parent / base).resolve()
        if not candidate.is_file():
            fail(
                where,
                "base",
                base,
                f"neither a built-in scenario ({', '.join(scenario_mod.BUILTIN)}) nor a file ({candidate})",
            )
        base = str(candidate)
    duration = data.get("duration_s")
    if duration is not None:
        duration = coerce(float, duration, where, "duration_s")
    controllers = coerce(tuple[str, ...], data.get("controllers", list(LAWS)), where, "controllers")
    for c in controllers:
        require(c in LAWS, where, "controllers", c, f"unknown law (known: {', '.join(LAWS)})")
    seeds = coerce(tuple[int, ...], data.get("seeds", [1]), where, "seeds")
    require(len(seeds) > 0, where, "seeds", list(seeds), "need at least one seed")
    grids = []
    raw_grids = data.get("grids", [{}])
    if not isinstance(raw_grids, list):
        fail(where, "grids", raw_grids, "expected [[grids]] tables")
    for n, g in enumerate(raw_grids):
        w = f"{where}: grids[{n}]"
        if not isinstance(g, dict):
            fail(w, "", g, "expected a table")
        grid: dict[str, tuple[Any, ...]] = {}
        for k, values in g.items():
            if k == "stale_policy":
                vals = coerce(tuple[str, ...], values, w, k)
                for v in vals:
                    require(v in STALE_POLICIES, w, k, v, f"unknown policy (known: {', '.join(STALE_POLICIES)})")
            elif k in GRID_KEYS:
                vals = coerce(tuple[float, ...], values, w, k)
                for v in vals:  # the fault model's own checks, with this file's name
                    LinkFaultSpec(**{k: v}).check(w)
            else:
                fail(w, k, values, f"unknown grid key (known: {', '.join((*GRID_KEYS, 'stale_policy'))})")
            require(len(vals) > 0, w, k, list(vals), "needs at least one value")
            grid[k] = vals
        grids.append(grid)
    outage = data.get("outage")
    if outage is not None:
        w = f"{where}: outage"
        if not isinstance(outage, dict):
            fail(w, "", outage, "expected a table")
        for k in outage:
            if k not in ("channel", "robot", "sender", "receiver", "start_s", "end_s"):
                fail(w, k, outage[k], "unknown key (known: channel, robot, sender, receiver, start_s, end_s)")
        require("start_s" in outage and "end_s" in outage, w, "", outage, "needs start_s and end_s")
    variants = _process_fault_variants(data.get("process_faults"), where)
    spec = SweepSpec(Path(path), base, duration, controllers, seeds, tuple(grids), outage, variants)
    # the base scenario must load, and the outage must be valid for it
    try:
        base_scenario = scenario_mod.load(base)
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: base = {data.get('base')!r}: {exc}") from None
    point_scenario(base_scenario, spec, Point(controllers[0], seeds[0], (), outage=outage is not None))
    for name, _ in variants:  # each variant's roles must be the base team's
        point_scenario(base_scenario, spec, Point(controllers[0], seeds[0], (), process_faults=name))
    return spec


def _process_fault_variants(raw: Any, where: str) -> tuple[tuple[str, tuple[dict[str, Any], ...]], ...]:
    """``[[process_faults]]`` of a spec: tables ``name`` (unique) and ``faults`` (a list of
    ``[[process_faults]]`` rows of a scenario; ``[]`` for none)."""
    if raw is None:
        return ()
    if not isinstance(raw, list) or not raw:
        fail(where, "process_faults", raw, "expected [[process_faults]] tables (name, faults)")
    out: list[tuple[str, tuple[dict[str, Any], ...]]] = []
    for n, v in enumerate(raw):
        w = f"{where}: process_faults[{n}]"
        if not isinstance(v, dict):
            fail(w, "", v, "expected a table with name and faults")
        for k in v:
            if k not in ("name", "faults"):
                fail(w, k, v[k], "unknown key (known: name, faults)")
        require("name" in v and "faults" in v, w, "", v, "needs name and faults")
        name = coerce(str, v["name"], w, "name")
        require(
            bool(name) and all(c.isalnum() or c in "-_." for c in name), w, "name", name, "letters, digits, - _ . only"
        )
        require(name not in [m for m, _ in out], w, "name", name, "used by another variant")
        faults = v["faults"]
        if not isinstance(faults, list) or not all(isinstance(f, dict) for f in faults):
            fail(w, "faults", faults, "expected a list of [[process_faults]] tables ([] for none)")
        out.append((name, tuple(dict(f) for f in faults)))
    return tuple(out)


def varies_process_faults(spec: SweepSpec, base: Scenario) -> str | None:
    """Why the spec's runs need process faults (None: they need none): the base's or the spec's."""
    if any(faults for _, faults in spec.process_faults):
        return "its [[process_faults]] variants"
    if base.process_faults and not spec.process_faults:
        return f"the base scenario's [[process_faults]] ({base.source})"
    return None


def holds_results_of(out: Path, spec: SweepSpec) -> bool:
    """True when ``out`` is this spec's sweep directory (a run of one of its points, or its summary):
    a sweep resumes there; any other non-empty directory is refused (formation.outdir)."""
    summary = Path(out) / "summary.json"
    try:
        if json.loads(summary.read_text()).get("spec") == str(spec.source):
            return True
    except (OSError, ValueError, AttributeError):
        pass
    return any((Path(out) / "runs" / p.id / "metrics.json").exists() for p in spec.points())


def point_scenario(base: Scenario, spec: SweepSpec, point: Point) -> Scenario:
    """The base scenario with one point's controller, seed and faults applied."""
    s = base.with_overrides(controller=point.controller, duration_s=spec.duration_s, seed=point.seed)
    params = point.params
    policy = params.pop("stale_policy", None)
    net = s.network
    if params:
        # every inter-robot link: the channel's defaults and any per-link share override alike
        links = tuple(
            dataclasses.replace(o, settings=tuple({**dict(o.settings), **params}.items()))
            if o.channel == "share"
            else o
            for o in net.links
        )
        net = dataclasses.replace(net, share=dataclasses.replace(net.share, **params), links=links)
        net.share.check(f"{spec.source}: grids")
    if point.outage and spec.outage is not None:
        from formation.faults import parse_network

        table = net.as_table()
        table["outages"] = [*table["outages"], dict(spec.outage)]
        net = parse_network(table, f"{spec.source}: outage", s.robot_ids)
    changes: dict[str, Any] = {"network": net}
    if point.process_faults:
        from formation.process_faults import parse_process_faults

        rows = list(dict(spec.process_faults)[point.process_faults])
        where = f"{spec.source}: process_faults {point.process_faults!r}: faults"
        changes["process_faults"] = parse_process_faults(rows, where, s.robot_ids, s.leader.id)
    if policy is not None:
        changes["agent"] = dataclasses.replace(s.agent, stale_policy=policy)
    return dataclasses.replace(s, **changes)


def row(point: Point, m: dict[str, Any]) -> dict[str, Any]:
    r: dict[str, Any] = {"point": point.id, "controller": point.controller, "seed": point.seed, "outage": point.outage}
    r["process_faults"] = point.process_faults
    for k in (*GRID_KEYS, "stale_policy"):
        r[k] = point.params.get(k, "")
    for conv in ("paper", "integral"):
        for k in INDICES:
            r[f"{k}_{conv}"] = m["indices"][conv][k]
    for k in ("final_E", "settling_time_s", "max_abs_u_mps2", "u_total_variation_mps2", "max_abs_torque_Nm"):
        r[k] = m.get(k)
    return r


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and standard deviation over seeds of every index, per controller and fault setting."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        key = (r["controller"], r["outage"], r.get("process_faults", ""), *(r[k] for k in (*GRID_KEYS, "stale_policy")))
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        entry: dict[str, Any] = {"controller": key[0], "outage": key[1], "seeds": len(rs)}
        if key[2]:
            entry["process_faults"] = key[2]
        for k, v in zip((*GRID_KEYS, "stale_policy"), key[3:]):
            if v != "":
                entry[k] = v
        for k in (*(f"{i}_paper" for i in INDICES), "final_E"):
            vals = np.array([r[k] for r in rs if r[k] is not None], dtype=float)
            entry[k] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)) if len(vals) > 1 else 0.0}
        out.append(entry)
    return out


def run_sweep(
    spec_path: Path,
    out: Path,
    clock: str = "lockstep",
    networked: bool = False,
    jobs: int | None = None,
    rerun: bool = False,
    dask: str | None = None,
) -> int:
    """Run (or resume) a sweep; ``rerun`` also writes each run's ``recording.rrd``.

    ``dask``: run the in-process points on a Dask distributed cluster instead of the local process
    pool (``"local"`` starts a LocalCluster; else a scheduler address such as ``tcp://host:8786``).
    The results are the same: every point is a deterministic run of its own scenario.
    """
    if dask is not None and (clock != "lockstep" or networked):
        raise ScenarioError(
            "--dask runs the in-process lockstep points: it does not combine with --networked or --clock wall"
        )
    spec = load_spec(spec_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = scenario_mod.load(spec.base)
    needs = varies_process_faults(spec, base)
    if needs and clock != "wall":
        raise ScenarioError(
            f"{spec.source}: {needs} need --clock wall (process faults are real-time events of a team of "
            "processes: an in-process or lockstep run cannot apply them)"
        )
    base_text = base.to_toml()
    points = spec.points()
    done: dict[Point, dict[str, Any]] = {}
    todo = []
    for p in points:
        m = sweep_run.finished(out / "runs" / p.id, point_scenario(base, spec, p))
        if m is not None:
            done[p] = m
        else:
            todo.append(p)
    print(
        f"sweep {spec.source.name}: {len(points)} runs ({len(done)} already in {out}), clock {clock}"
        f"{' networked' if networked or clock == 'wall' else ' in-process'}"
        f"{f' on Dask ({dask})' if dask else ''}"
    )
    progress = Progress("sweep", unit="runs")
    t0 = time.monotonic()
    if todo and dask is not None:
        for p, m in sweep_run.run_on_dask(dask, base_text, spec, todo, out, rerun, progress):
            done[p] = m
    elif todo and clock == "lockstep" and not networked:
        jobs = jobs or os.cpu_count() or 1
        ctx = multiprocessing.get_context("spawn")  # never fork a process that may hold a Zenoh session
        with ctx.Pool(jobs) as pool:
            args = [(base_text, str(spec.source), p, str(out), rerun) for p in todo]
            for n, (p, m) in enumerate(zip(todo, pool.imap(sweep_run.run_point, args)), 1):
                done[p] = m
                progress(n, len(todo))
    else:
        for n, p in enumerate(todo, 1):
            done[p] = sweep_run.run_networked(base, spec, p, out, clock, rerun)
            progress(n, len(todo))
    rows = [row(p, done[p]) for p in points]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {
        "spec": str(spec.source),
        "base": spec.base,
        "clock": clock,
        "runs": len(rows),
        "wall_time_s": time.monotonic() - t0,
        "groups": summarise(rows),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {out / 'results.csv'} and {out / 'summary.json'}")
    try:
        from formation.tools.experiments import sweep_figures
    except ImportError:
        print("matplotlib is not installed: no figures (pip install '.[plots]')")
    else:
        for p in sweep_figures.all_figures(rows, spec, base, out):
            print(f"wrote {p}")
    return 0
