"""``formation tune`` (Optuna search of a law's gains under an effort budget) and ``reproduce --tuned``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


def _prune_factor(text: str) -> float:
    from formation.config import ScenarioError

    try:
        return float(text)
    except ValueError:
        raise ScenarioError(f"--prune {text!r}: a factor like 1.25, or median") from None


def _cmd_tune(args: argparse.Namespace) -> int:
    import os
    import resource
    import time

    from formation.tools.experiments import tune

    if args.pareto_figure:
        from formation.tools.experiments import tune_figures

        out = args.out if args.out and args.out.suffix == ".png" else (args.out or Path(".")) / "pareto.png"
        print(f"wrote {tune_figures.pareto_from_dirs(args.pareto_figure, out)}")
        return 0
    if args.out is None or args.controller is None:
        from formation.errors import BadInput

        raise BadInput("--controller and --out are required (or --pareto-figure DIR...)")
    from formation.outdir import prepare_out

    # a study continues in its own directory (more --trials); any other non-empty one is refused
    has_study = lambda out: (out / "study.db").exists() or any(out.glob("*/study.db"))  # noqa: E731
    prepare_out(args.out, args.overwrite, resumable=has_study)
    objective = tune.parse_objective("ise,tv" if args.pareto and args.objective == "ise" else args.objective)
    from formation.tools.experiments.tune_space import parse_space

    spec = tune.TuneSpec(
        controller=args.controller,
        scenario=args.scenario,
        budget_mps2=args.budget_mps2,
        objective=objective,
        train_seeds=tune.parse_seeds(args.train_seeds),
        trials=args.trials,
        out=args.out,
        seed=args.seed,
        batch=args.batch,
        workers=args.workers,
        space=None if args.controller == "all" else parse_space(args.controller, args.space),
        tv_weight=args.tv_weight,
        prune_factor=0.0 if args.prune == "median" else _prune_factor(args.prune),
        prune_median=args.prune == "median",
        latency_ms=args.latency_ms,
        loss=args.loss,
        duration_s=args.duration,
    )
    t0 = time.perf_counter()
    cpu0 = sum(resource.getrusage(resource.RUSAGE_CHILDREN)[:2])
    if args.controller == "all":
        summaries = tune.all_laws(spec)
        if len(objective) == 2:
            from formation.tools.experiments import tune_figures

            print(f"wrote {tune_figures.pareto(summaries, args.out / 'pareto.png')}")
    else:
        s = tune.run_study(spec)
        print(f"best {s['best']}")
    # the workers' CPU (ended children), which other jobs on a shared machine inflate less than wall time
    cpu = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = cpu.ru_utime + cpu.ru_stime - cpu0
    print(
        f"tune: {time.perf_counter() - t0:.1f} s wall, {cpu_s:.1f} s CPU in worker processes"
        f" (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores) -> {args.out}"
    )
    return 0


def _cmd_reproduce_tuned(args: argparse.Namespace) -> int:
    if args.tuned is None:
        from formation.tools.cli.main import _cmd_reproduce

        return _cmd_reproduce(args)
    from formation.outdir import prepare_out
    from formation.tools.experiments.tune_reproduce import reproduce_tuned

    # its runs are cached in DIR/runs/ and reused: that directory is resumed, any other refused
    prepare_out(args.out, getattr(args, "overwrite", False), resumable=lambda out: (out / "runs").is_dir())
    return reproduce_tuned(args.tuned, args.out, seeds=args.eval_seeds, scenario_name=args.scenario)


def register(sub: argparse._SubParsersAction) -> dict[str, Callable[[argparse.Namespace], int]]:
    p = sub.add_parser(
        "tune",
        help="search a law's gains with Optuna under one effort budget",
        description="Tune a law's gains (TPE, seeded) on training seeds with every trial's |u| capped at "
        "--budget-mps2; write DIR/tune.json, DIR/best.toml, DIR/scenario.toml, DIR/history.png "
        "(and DIR/pareto.png with two objectives). Run again with more --trials to continue a study.",
    )
    p.add_argument("--controller", metavar="NAME", help="a law, or 'all' (one study per law in DIR/<law>/)")
    p.add_argument("--scenario", default="paper-100hz", metavar="NAME|FILE")
    p.add_argument("--budget-mps2", type=float, default=4.0, metavar="B", help="|u| cap of every trial (m/s^2)")
    p.add_argument(
        "--objective", default="ise", metavar="OBJ", help="ise | itae | ise+tv, or two of ise,itae,tv,peak (Pareto)"
    )
    p.add_argument("--pareto", action="store_true", help="shorthand for --objective ise,tv")
    p.add_argument("--tv-weight", type=float, default=0.01, metavar="W", help="ise+tv = ISE + W * TV")
    p.add_argument("--train-seeds", default="1-5", metavar="SEEDS", help="e.g. 1-5 or 1,3,7")
    p.add_argument("--trials", type=int, default=200, metavar="N", help="finished trials wanted in the study")
    p.add_argument("--out", type=Path, default=None, metavar="DIR")
    p.add_argument(
        "--overwrite", action="store_true", help="clear DIR first (without it, DIR must be empty or hold a study)"
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="the sampler's seed")
    p.add_argument("--batch", type=int, default=8, metavar="K", help="trials asked together (part of the seed)")
    p.add_argument("--workers", type=int, default=0, metavar="P", help="processes (0: one per CPU)")
    p.add_argument("--space", default=None, metavar="SPEC", help="override: GAIN=LOW:HIGH[:log|:lin],...")
    p.add_argument(
        "--prune",
        default="0",
        metavar="F|median",
        help="skip the other seeds when seed 1 scores > F x the best, or (median) worse than the median "
        "seed-1 score of the trials so far",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="override the scenario's duration")
    p.add_argument("--latency-ms", type=float, default=None, metavar="MS", help="delay on every share link")
    p.add_argument("--loss", type=float, default=None, metavar="P", help="loss probability on every share link")
    p.add_argument(
        "--pareto-figure", type=Path, nargs="+", default=None, metavar="DIR", help="draw DIRs' fronts into pareto.png"
    )
    commands: dict[str, Callable[[argparse.Namespace], int]] = {"tune": _cmd_tune}
    reproduce = sub.choices.get("reproduce")
    if reproduce is not None:  # `reproduce --tuned DIR` is handled here, beside the tuner
        reproduce.add_argument(
            "--tuned",
            type=Path,
            default=None,
            metavar="DIR",
            help="each law at its tuned gains: DIR/<law>/scenario.toml (formation tune) or DIR/<law>.toml",
        )
        reproduce.add_argument(
            "--eval-seeds", default="6-25", metavar="SEEDS", help="--tuned: held-out evaluation seeds"
        )
        commands["reproduce"] = _cmd_reproduce_tuned
    return commands
