"""formation tune: deterministic for a seed, resumable, every trial under the budget, clear errors."""

from __future__ import annotations

import argparse
import json
import tomllib

import numpy as np
import pytest

pytest.importorskip("optuna")

from formation import scenario as sc  # noqa: E402
from formation.config import ScenarioError  # noqa: E402
from formation.tools.cli.commands import tune as tune_cmd  # noqa: E402
from formation.tools.experiments import tune  # noqa: E402
from formation.tools.experiments.tune_reproduce import paired_permutation_p  # noqa: E402
from formation.tools.experiments.tune_space import parse_space  # noqa: E402


def _spec(out, **kw) -> tune.TuneSpec:
    args = dict(
        controller="soca",
        scenario="paper-100hz",
        budget_mps2=4.0,
        objective=("ise",),
        train_seeds=(1,),
        trials=4,
        out=out,
        seed=3,
        batch=2,
        workers=1,
        duration_s=0.5,
        startup_trials=2,
    )
    args.update(kw)
    return tune.TuneSpec(**args)


def _trials(summary):
    return [(r["number"], r["state"], r["params"], r["values"]) for r in summary["trials"]]


def test_same_seed_same_trials_whatever_the_number_of_workers(tmp_path):
    one = tune.run_study(_spec(tmp_path / "a", workers=1), progress=False)
    two = tune.run_study(_spec(tmp_path / "b", workers=2), progress=False)
    assert len(one["trials"]) == 4
    assert _trials(one) == _trials(two)
    assert one["trials"][0]["params"] == {"k_p": 6.0, "k_v": 4.0}  # the scenario's gains come first
    other = tune.run_study(_spec(tmp_path / "c", seed=4), progress=False)
    assert _trials(other)[1:] != _trials(one)[1:]  # the seed matters


def test_a_resumed_study_continues(tmp_path):
    first = tune.run_study(_spec(tmp_path, trials=3), progress=False)
    more = tune.run_study(_spec(tmp_path, trials=5), progress=False)
    assert [r["number"] for r in more["trials"]] == [0, 1, 2, 3, 4]
    assert _trials(more)[:3] == _trials(first)  # kept, not re-run
    assert json.loads((tmp_path / "tune.json").read_text())["best"] == more["best"]
    with pytest.raises(ScenarioError, match="differs in budget_mps2"):
        tune.run_study(_spec(tmp_path, trials=6, budget_mps2=3.0), progress=False)


def test_every_trial_respects_the_budget(tmp_path):
    spec = _spec(tmp_path, budget_mps2=1.0, trials=4, train_seeds=(1, 2))
    summary = tune.run_study(spec, progress=False)
    peaks = [s["peak"] for r in summary["trials"] for s in r["per_seed"]]
    assert len(peaks) == 8
    assert max(peaks) <= 1.0 + 1e-9
    assert max(peaks) > 0.99  # the cap binds here, so the check is not vacuous
    # the best gains come back as a loadable scenario with the same cap, and a fragment
    tuned = sc.load(tmp_path / "scenario.toml")
    assert tuned.agent.max_accel_mps2 == 1.0 and tuned.controller == "soca"
    fragment = tomllib.loads((tmp_path / "best.toml").read_text())
    assert fragment["gains"]["soca"]["k_p"] == summary["best"]["params"]["k_p"]
    assert (tmp_path / "history.png").stat().st_size > 0


def test_two_objectives_give_a_pareto_front(tmp_path):
    summary = tune.run_study(_spec(tmp_path, objective=("ise", "tv")), progress=False)
    front = summary["pareto_front"]
    assert front and all(len(r["values"]) == 2 for r in front)
    vals = [tuple(r["values"]) for r in summary["trials"]]
    for f in front:  # nothing dominates a front member
        assert not any(v[0] <= f["values"][0] and v[1] <= f["values"][1] and v != tuple(f["values"]) for v in vals)
    assert (tmp_path / "pareto.png").exists()


def test_a_single_objective_study_seen_on_ise_and_tv(tmp_path):
    from formation.tools.experiments import tune_figures

    summary = tune.run_study(_spec(tmp_path), progress=False)
    seen = tune_figures.trials_front(summary)
    vals = [tuple(r["values"]) for r in seen["trials"]]
    assert seen["default"]["number"] == 0 and len(vals) == 4
    for f in seen["pareto_front"]:
        assert not any(v[0] <= f["values"][0] and v[1] <= f["values"][1] and v != tuple(f["values"]) for v in vals)
    assert tune_figures.pareto_from_dirs([tmp_path], tmp_path / "p.png").stat().st_size > 0


@pytest.mark.parametrize(
    "text,fragment",
    [("k_x=1:2", "not a gain of soca"), ("k_p=5:1", "need finite low < high"), ("k_p=0:5", "low > 0"), ("k_p", "")],
)
def test_a_bad_search_space_is_a_one_line_error(text, fragment):
    with pytest.raises(ScenarioError) as info:
        parse_space("soca", text)
    assert fragment in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["rmse", "ise,ise", "ise,tv,peak", ""])
def test_a_bad_objective_is_a_one_line_error(text):
    with pytest.raises(ScenarioError, match="--objective") as info:
        tune.parse_objective(text)
    assert "\n" not in str(info.value)


def test_cli_rejects_a_bad_objective_and_a_bad_law(tmp_path):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    handlers = tune_cmd.register(sub)
    for argv, fragment in (
        (["tune", "--controller", "soca", "--objective", "mse", "--out", str(tmp_path)], "--objective 'mse'"),
        (["tune", "--controller", "pid", "--out", str(tmp_path)], "unknown law"),
        (["tune", "--controller", "soca", "--train-seeds", "5-x", "--out", str(tmp_path)], "seeds '5-x'"),
    ):
        args = parser.parse_args(argv)
        with pytest.raises(ScenarioError, match=fragment):
            handlers["tune"](args)


def test_paired_permutation_test():
    rng = np.random.default_rng(0)
    a = rng.normal(size=12)
    assert paired_permutation_p(a, a) == 1.0
    assert paired_permutation_p(a + 5.0, a) == pytest.approx(2 / 2**12)  # only the all-same signs are as extreme


def test_median_pruning_cuts_trials_above_the_median_first_seed_and_stays_deterministic(tmp_path):
    spec = dict(trials=10, train_seeds=(1, 2), startup_trials=4, batch=2, prune_median=True)
    one = tune.run_study(_spec(tmp_path / "a", workers=1, **spec), progress=False)
    two = tune.run_study(_spec(tmp_path / "b", workers=2, **spec), progress=False)
    assert _trials(one) == _trials(two)
    rows = one["trials"]
    assert all(len(r["per_seed"]) == 2 for r in rows[:4])  # before startup_trials are told: no pruning
    pruned = [r for r in rows if r["state"] == "pruned"]
    assert pruned, "no trial pruned: the test would not see the rule"
    for r in pruned:
        # its first seed was worse than the median first-seed ISE of the trials told before its batch
        before = [q["per_seed"][0]["ise"] for q in rows if q["number"] < r["number"] - r["number"] % 2]
        assert len(r["per_seed"]) == 1 and r["per_seed"][0]["ise"] > float(np.median(before))
    assert all(len(r["per_seed"]) == 2 for r in rows if r["state"] == "complete")


def test_median_pruning_needs_one_objective(tmp_path):
    with pytest.raises(ScenarioError, match="--prune median: needs one objective"):
        tune.run_study(_spec(tmp_path, objective=("ise", "tv"), prune_median=True), progress=False)
