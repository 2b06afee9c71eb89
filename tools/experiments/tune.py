"""``formation tune``: search a law's gains with Optuna under a fixed effort budget.

Every trial is a set of gains (from :mod:`tune_space`), scored by deterministic in-process runs
(:func:`formation.simulation.simulate`) on the training seeds with every law's |u| capped at the
same budget (``[agent] max_accel_mps2``). The sampler is Optuna's TPE, seeded; trials are asked in
batches of fixed size, evaluated in a process pool, and told back in the order they were asked, so
the trials of a study depend on its seed and batch size and not on the number of workers. The study
lives in ``DIR/study.db`` (SQLite): running the same command again with more ``--trials`` continues
it. Outputs: ``DIR/tune.json`` (every trial, the best gains), ``DIR/best.toml`` (the gains as a
scenario fragment), ``DIR/scenario.toml`` (the whole scenario with them, loadable) and
``DIR/history.png``; with two objectives (``ise,tv``) the Pareto front and ``DIR/pareto.png``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import statistics
import time
import tomllib
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from formation import scenario as scenario_mod
from formation.config import ScenarioError, as_table
from formation.controllers import LAWS
from formation.results import finite_or_null

from .tune_space import Bound, defaults, parse_space

# Per-seed measures a trial can be scored on (the paper convention for the indices).
MEASURES = ("ise", "itae", "tv", "peak")
SINGLE = ("ise", "itae", "ise+tv")
PENALTY = 1e9  # score of a trial whose gains are rejected or whose run diverges (non-finite indices)
TV_WEIGHT = 0.01  # ise+tv = ISE + TV_WEIGHT * TV: DSMC's default TV (~1.2e5) then weighs like its ISE (~2.5e3)


def parse_objective(text: str) -> tuple[str, ...]:
    """``ise``, ``itae``, ``ise+tv`` (one objective) or two of ``ise,itae,tv,peak`` (a Pareto front)."""
    parts = tuple(p.strip() for p in text.split(","))
    if len(parts) == 1 and parts[0] in SINGLE:
        return parts
    if len(parts) == 2 and all(p in MEASURES for p in parts) and parts[0] != parts[1]:
        return parts
    raise ScenarioError(
        f"--objective {text!r}: expected one of {', '.join(SINGLE)} or two of {', '.join(MEASURES)} (e.g. ise,tv)"
    )


def parse_seeds(text: str) -> tuple[int, ...]:
    """``1-5`` or ``1,3,7`` (non-negative, no repeats)."""
    try:
        seeds: list[int] = []
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            seeds += list(range(int(lo), int(hi) + 1)) if sep else [int(lo)]
    except ValueError:
        raise ScenarioError(f"seeds {text!r}: expected a range like 1-5 or a list like 1,3,7") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ScenarioError(f"seeds {text!r}: need at least one seed, all >= 0, none twice")
    return tuple(seeds)


def tuned_scenario(base: scenario_mod.Scenario, law: str, params: dict[str, float], budget: float):
    """``base`` running ``law`` with ``params`` over its gains and |u| capped at ``budget`` (checked)."""
    gains = dataclasses.replace(base.gains[law], **params)
    agent = dataclasses.replace(base.agent, max_accel_mps2=float(budget))
    s = dataclasses.replace(base, controller=law, gains={**base.gains, law: gains}, agent=agent)
    # the file validator holds every cross-check (e.g. k_s h < 0.5): a trial obeys what a file must
    return scenario_mod.parse(tomllib.loads(s.to_toml()), f"{law} trial")


def _measures(m: dict[str, Any]) -> dict[str, float]:
    idx = m["indices"]["paper"]
    return {
        "ise": idx["ISE"],
        "itae": idx["ITAE"],
        "tv": m["u_total_variation_mps2"],
        "peak": m["max_abs_u_mps2"],
        "final_E": m["final_E"],
        "rmse": idx["RMSE"],
    }


def score(objective: tuple[str, ...], per_seed: list[dict[str, float]], tv_weight: float = TV_WEIGHT) -> list[float]:
    """Mean over the seeds of each objective; PENALTY when a run is not finite."""
    out = []
    for name in objective:
        vals = [s["ise"] + tv_weight * s["tv"] if name == "ise+tv" else s[name] for s in per_seed]
        mean = sum(vals) / len(vals)
        out.append(mean if math.isfinite(mean) else PENALTY)
    return out


@functools.lru_cache(maxsize=4)
def _base(scenario_toml: str, name: str) -> scenario_mod.Scenario:
    """The study's base scenario, parsed once per worker process."""
    return scenario_mod.parse(tomllib.loads(scenario_toml), name)


def run_seed(job: dict[str, Any]) -> dict[str, Any]:
    """One training run of one trial (runs in a worker process): the measures of seed ``job["seed"]``."""
    from formation import compiled_physics
    from formation.simulation import simulate

    compiled_physics.enable()  # thousands of runs per worker: the compiled physics pays (same bits)
    s = tuned_scenario(_base(job["scenario_toml"], job["scenario_name"]), job["law"], job["params"], job["budget"])
    record = simulate(s.with_overrides(seed=job["seed"]))
    return {"seed": job["seed"], **_measures(record.metrics())}


def evaluate_batch(jobs: list[dict[str, Any]], pool: ProcessPoolExecutor | None = None) -> list[dict[str, Any]]:
    """Every trial of a batch, each on every training seed or, pruned, on the first alone.

    The unit of work is one run, not one trial, so the workers stay busy to the end of the batch
    (a trial of five runs beside pruned trials of one left a worker idle for seconds): first the
    first seed of every trial, then the other seeds of the trials not pruned. Each run is
    deterministic and pruning looks only at the first seed, so the results are those of one trial
    per job, in any order of completion."""
    run = pool.map if pool is not None else map
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    live = []
    for i, job in enumerate(jobs):
        try:  # gains the validator rejects: the trial fails here, without a run
            tuned_scenario(_base(job["scenario_toml"], job["scenario_name"]), job["law"], job["params"], job["budget"])
        except (ScenarioError, ValueError) as exc:
            results[i] = {"error": str(exc), "per_seed": []}
            continue
        live.append(i)
    firsts = list(run(run_seed, [{**jobs[i], "seed": jobs[i]["seeds"][0]} for i in live]))
    rest: list[tuple[int, int]] = []
    for i, first in zip(live, firsts):
        job = jobs[i]
        results[i] = {"per_seed": [first]}
        threshold = job.get("prune_above")
        if threshold is not None and score(job["objective"], [first], job["tv_weight"])[0] > threshold:
            results[i]["pruned"] = True
        else:
            rest += [(i, seed) for seed in job["seeds"][1:]]
    for (i, _), measures in zip(rest, run(run_seed, [{**jobs[i], "seed": seed} for i, seed in rest])):
        results[i]["per_seed"].append(measures)
    return results  # type: ignore[return-value]


@dataclasses.dataclass
class TuneSpec:
    controller: str
    scenario: str  # built-in name or file
    budget_mps2: float
    objective: tuple[str, ...]
    train_seeds: tuple[int, ...]
    trials: int
    out: Path
    seed: int = 0  # the sampler's seed
    batch: int = 8  # trials asked together (fixed: the trials do not depend on the worker count)
    workers: int = 0  # processes; 0: one per CPU
    space: dict[str, Bound] | None = None
    tv_weight: float = TV_WEIGHT
    prune_factor: float = 0.0  # single objective: stop after the first seed if worse than this x the best
    # single objective: stop after the first seed if worse than the median first-seed score of the
    # trials told so far (Optuna's MedianPruner rule at the first step), once startup_trials are told
    prune_median: bool = False
    latency_ms: float | None = None
    loss: float | None = None
    startup_trials: int = 16
    duration_s: float | None = None  # override of the scenario's duration (short runs for tests)

    def check(self) -> None:
        if not (math.isfinite(self.budget_mps2) and self.budget_mps2 > 0):
            raise ScenarioError(f"--budget-mps2 {self.budget_mps2}: must be a finite number > 0")
        if self.trials < 1 or self.batch < 1:
            raise ScenarioError(f"--trials {self.trials} / --batch {self.batch}: must be >= 1")
        if self.prune_factor and (len(self.objective) > 1 or self.prune_factor < 1):
            raise ScenarioError(f"--prune {self.prune_factor}: needs one objective and a factor >= 1")
        if self.prune_median and (len(self.objective) > 1 or self.prune_factor):
            raise ScenarioError("--prune median: needs one objective (and no factor)")


def _sampler(spec: TuneSpec, done: int):
    import optuna

    with warnings.catch_warnings():  # multivariate TPE is flagged experimental; it is what we want
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # the seed moves on with the trials already stored, so a resumed study does not replay its start
        return optuna.samplers.TPESampler(
            seed=spec.seed + done,
            n_startup_trials=spec.startup_trials,
            multivariate=True,
            constant_liar=True,  # the trials asked in one batch spread out instead of piling up
        )


def _distributions(space: dict[str, Bound]):
    import optuna

    return {k: optuna.distributions.FloatDistribution(b.low, b.high, log=b.log) for k, b in space.items()}


def _study_attrs(spec: TuneSpec, base: scenario_mod.Scenario) -> dict[str, Any]:
    return {
        "controller": spec.controller,
        "scenario": base.name,
        "budget_mps2": spec.budget_mps2,
        "objective": ",".join(spec.objective),
        "train_seeds": list(spec.train_seeds),
        "tv_weight": spec.tv_weight,
        "duration_s": base.duration_s,
        "latency_ms": spec.latency_ms,
        "loss": spec.loss,
        "space": {k: [b.low, b.high, "log" if b.log else "lin"] for k, b in (spec.space or {}).items()},
    }


def open_study(spec: TuneSpec, base: scenario_mod.Scenario):
    """Create or resume ``DIR/study.db``; a stored study with other settings is an error, not a silent mix."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec.out.mkdir(parents=True, exist_ok=True)
    storage = f"sqlite:///{(spec.out / 'study.db').resolve()}"
    attrs = _study_attrs(spec, base)
    try:
        study = optuna.load_study(study_name=spec.controller, storage=storage)
    except KeyError:
        study = optuna.create_study(
            study_name=spec.controller, storage=storage, directions=["minimize"] * len(spec.objective)
        )
        for k, v in attrs.items():
            study.set_user_attr(k, v)
    else:
        stored = {k: study.user_attrs.get(k) for k in attrs}
        if json.loads(json.dumps(stored)) != json.loads(json.dumps(attrs)):
            diff = [k for k in attrs if json.dumps(stored[k]) != json.dumps(attrs[k])]
            raise ScenarioError(
                f"{spec.out / 'study.db'}: the stored study differs in {', '.join(diff)}; use another --out"
            )
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)  # left by an interrupted batch
    finished = [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]
    study.sampler = _sampler(spec, len(finished))
    if not finished:  # the first trial is the scenario's own gains: the reference point on every figure
        study.enqueue_trial(defaults(spec.controller, base.gains[spec.controller], spec.space))
    return study


def _counted(study) -> int:
    import optuna

    ok = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return sum(t.state in ok for t in study.get_trials(deepcopy=False))


def _best_value(study) -> float | None:
    import optuna

    done = [t.value for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]
    return min(done) if done else None


def prune_threshold(spec: TuneSpec, study) -> float | None:
    """The first-seed score above which a trial of the next batch skips its other seeds (None: none
    is pruned). Only trials told before the batch count, so the study stays deterministic."""
    if spec.prune_median:
        firsts = []
        for t in study.get_trials(deepcopy=False):
            first = (t.user_attrs.get("per_seed") or [None])[0] if t.state.is_finished() else None
            if first is not None and all(isinstance(first.get(k), (int, float)) for k in ("ise", "itae", "tv")):
                firsts.append(score(spec.objective, [first], spec.tv_weight)[0])
        return statistics.median(firsts) if len(firsts) >= spec.startup_trials else None
    best = _best_value(study) if spec.prune_factor and len(spec.objective) == 1 else None
    return spec.prune_factor * best if best is not None else None


def run_study(spec: TuneSpec, progress: bool = True) -> dict[str, Any]:
    """Run (or continue) the study up to ``spec.trials`` finished trials; write DIR's files; return tune.json."""
    spec.space = spec.space if spec.space is not None else parse_space(spec.controller, None)
    spec.check()
    base = scenario_mod.load(spec.scenario).with_overrides(
        duration_s=spec.duration_s, latency_ms=spec.latency_ms, loss=spec.loss
    )
    study = open_study(spec, base)
    dists = _distributions(spec.space)
    scenario_toml = base.to_toml()
    workers = spec.workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        while (done := _counted(study)) < spec.trials:
            asked = [study.ask(dists) for _ in range(min(spec.batch, spec.trials - done))]
            threshold = prune_threshold(spec, study)
            jobs = [
                {
                    "scenario_toml": scenario_toml,
                    "scenario_name": base.name,
                    "law": spec.controller,
                    "params": t.params,
                    "seeds": spec.train_seeds,
                    "budget": spec.budget_mps2,
                    "objective": spec.objective,
                    "tv_weight": spec.tv_weight,
                    "prune_above": threshold,
                }
                for t in asked
            ]
            results = evaluate_batch(jobs, pool)
            for t, res in zip(asked, results):  # told in the order asked: the history does not depend on timing
                _tell(study, t, res, spec)
            if progress:
                best = _best_value(study) if len(spec.objective) == 1 else None
                note = f", best {best:.5g}" if best is not None else f", front {len(study.best_trials)}"
                print(f"tune {spec.controller}: {_counted(study)}/{spec.trials} trials{note}", flush=True)
    finally:
        if pool:
            pool.shutdown()
    elapsed = time.perf_counter() - t0
    summary = write_outputs(spec, study, base, elapsed)
    return summary


def _tell(study, trial, res: dict[str, Any], spec: TuneSpec) -> None:
    import optuna

    per_seed = res["per_seed"]
    trial.set_user_attr("per_seed", finite_or_null(per_seed))
    if "error" in res:
        trial.set_user_attr("error", res["error"])
        values = [PENALTY] * len(spec.objective)
    else:
        values = score(spec.objective, per_seed, spec.tv_weight)
    peaks = [s["peak"] for s in per_seed if math.isfinite(s["peak"])]
    trial.set_user_attr("max_abs_u_mps2", max(peaks) if peaks else None)
    if res.get("pruned"):
        trial.report(values[0], step=0)
        study.tell(trial, state=optuna.trial.TrialState.PRUNED)
    else:
        study.tell(trial, values)


def trials_table(study) -> list[dict[str, Any]]:
    rows = []
    for t in study.get_trials(deepcopy=False):
        if not t.state.is_finished():
            continue
        values = t.values if t.values is not None else ([t.intermediate_values[0]] if t.intermediate_values else None)
        rows.append(
            {
                "number": t.number,
                "state": t.state.name.lower(),
                "params": t.params,
                "values": values,
                "max_abs_u_mps2": t.user_attrs.get("max_abs_u_mps2"),
                "per_seed": t.user_attrs.get("per_seed"),
                **({"error": t.user_attrs["error"]} if "error" in t.user_attrs else {}),
            }
        )
    return rows


def write_outputs(spec: TuneSpec, study, base: scenario_mod.Scenario, elapsed_s: float) -> dict[str, Any]:
    rows = trials_table(study)
    if len(spec.objective) == 1:
        bt = study.best_trial
        best = {"number": bt.number, "params": bt.params, "value": bt.value}
        front = None
    else:
        front = sorted(({"number": t.number, "params": t.params, "values": t.values} for t in study.best_trials),
                       key=lambda r: r["values"][0])  # fmt: skip
        best = {"number": front[0]["number"], "params": front[0]["params"], "values": front[0]["values"]}
    summary = {
        **_study_attrs(spec, base),
        "sampler": "optuna TPESampler(multivariate, constant_liar)",
        "sampler_seed": spec.seed,
        "batch": spec.batch,
        "trials": rows,
        "best": best,
        "default": rows[0] if rows else None,
        "pareto_front": front,
        "elapsed_s_this_call": elapsed_s,
    }
    (spec.out / "tune.json").write_text(json.dumps(finite_or_null(summary), indent=1) + "\n")
    tuned = tuned_scenario(base, spec.controller, best["params"], spec.budget_mps2)
    (spec.out / "best.toml").write_text(fragment(spec, tuned))
    (spec.out / "scenario.toml").write_text(tuned.to_toml())
    try:
        from . import tune_figures
    except ImportError:
        print("matplotlib is not installed: no figures (pip install '.[tune]')")
    else:
        tune_figures.history(summary, spec.out / "history.png")
        if front is not None:
            tune_figures.pareto({spec.controller: summary}, spec.out / "pareto.png")
    return summary


def fragment(spec: TuneSpec, tuned: scenario_mod.Scenario) -> str:
    """``[gains.<law>]`` with the best gains: paste it into a scenario (and set the same budget)."""
    from formation.scenario_toml import toml_table

    head = [
        f"# formation tune: best gains of {spec.controller} on {tuned.name}, objective {','.join(spec.objective)},",
        f"# train seeds {list(spec.train_seeds)}, |u| capped at {spec.budget_mps2:g} m/s^2 "
        f"([agent] max_accel_mps2 = {spec.budget_mps2:g} to run them as tuned)",
    ]
    return "\n".join(head + toml_table(f"gains.{spec.controller}", as_table(tuned.gains[spec.controller]))) + "\n"


def all_laws(spec: TuneSpec) -> dict[str, dict[str, Any]]:
    """``--controller all``: one study per law in ``DIR/<law>/``, timed."""
    out = {}
    for law in LAWS:
        one = dataclasses.replace(spec, controller=law, out=spec.out / law, space=None)
        t0 = time.perf_counter()
        out[law] = run_study(one)
        print(f"tune {law}: {time.perf_counter() - t0:.1f} s")
    return out
