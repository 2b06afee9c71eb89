"""``formation compare | export | plot``: looking at finished runs (never writes into a run directory).

A run directory that cannot be read (RunDirError) or an output directory that cannot be used
(OutDirError) is a BadInput: ``run_command`` reports it in one line, exit 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from formation.errors import BadInput


def _cmd_compare(args: argparse.Namespace) -> int:
    from formation.outdir import prepare_out
    from formation.rundir import RunDirError, load_run
    from formation.tools.analysis.compare import compare
    from formation.tools.viewer import ViewerError

    if (args.a or args.b) and args.runs:
        raise RunDirError("give either runs (RUN_A RUN_B ...) or groups (--a DIR... --b DIR...), not both")
    if bool(args.a) != bool(args.b):
        raise RunDirError("groups need both --a DIR... and --b DIR...")
    if not args.a and len(args.runs) < 2:
        raise RunDirError("give at least two runs (or --a DIR... --b DIR...)")
    runs = [load_run(p) for p in args.runs]
    group_a = [load_run(p) for p in args.a or ()]
    group_b = [load_run(p) for p in args.b or ()]
    out = prepare_out(args.out, args.overwrite, reads_runs="formation compare")
    try:
        text, paths = compare(runs, out, group_a, group_b, convention=args.convention, rrd=not args.no_rrd)
    except ViewerError as exc:  # compare.rrd without the rerun executable: exit 2 here, as it always was
        raise BadInput(str(exc)) from None
    print(text)
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from formation.outdir import prepare_out
    from formation.rundir import load_run
    from formation.tools.analysis.export import export

    run = load_run(args.run)
    out = args.out if args.out is not None else run.path.parent / f"{run.path.name}-export"
    paths = export(run, prepare_out(out, args.overwrite, reads_runs="formation export"), args.format)
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from formation.outdir import prepare_out
    from formation.rundir import load_run

    try:
        from formation.tools.analysis.plot import plot_run
    except ImportError:
        raise BadInput("needs matplotlib: pip install 'formation-hil[plots]'") from None
    run = load_run(args.run)
    out = args.out if args.out is not None else run.path.parent / f"{run.path.name}-plots"
    paths = plot_run(run, prepare_out(out, args.overwrite, reads_runs="formation plot"))
    for p in paths:
        print(f"wrote {p}")
    return 0


def register(sub: argparse._SubParsersAction) -> dict[str, Callable[[argparse.Namespace], int]]:
    overwrite = {"action": "store_true", "help": "clear a non-empty output directory first"}
    p = sub.add_parser(
        "compare",
        help="runs side by side: index table with differences, overlaid E(t) and errors, one Rerun file",
        description="Compare runs (RUN_A RUN_B ...) or two groups over seeds (--a DIR... --b DIR...: "
        "mean, sd, paired tests). Writes DIR/compare.md, compare.json, compare.png and compare.rrd "
        "(one recording per run plus an overlay recording, one application id).",
    )
    p.add_argument("runs", nargs="*", type=Path, metavar="RUN", help="run directories (the first is the reference)")
    p.add_argument("--a", nargs="+", type=Path, metavar="DIR", help="group a: runs of one setting over seeds")
    p.add_argument("--b", nargs="+", type=Path, metavar="DIR", help="group b: the same seeds, another setting")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument(
        "--convention",
        choices=["paper", "integral"],
        default="paper",
        help="paper: sums over 1 ms samples as Table 1 prints them (default); integral: integrals over time",
    )
    p.add_argument("--no-rrd", action="store_true", help="skip compare.rrd")
    p.add_argument("--overwrite", **overwrite)

    e = sub.add_parser(
        "export",
        help="a run's time series, ground truth, events and metrics as tidy CSV or Parquet tables",
        description="Write RUN's data as long tables (time_s, robot, quantity, value): timeseries, "
        "ground_truth, events, and metrics (key, value), one file each.",
    )
    e.add_argument("run", type=Path, metavar="RUN")
    e.add_argument("--format", choices=["csv", "parquet"], default="csv")
    e.add_argument("--out", type=Path, default=None, metavar="DIR", help="default: RUN-export/ beside the run")
    e.add_argument("--overwrite", **overwrite)

    q = sub.add_parser(
        "plot",
        help="the paper-style figures of one run or simulation (paths, E(t), e_i, u, rho, S, torques)",
        description="Write PNG figures of RUN: formation.png, E.png, errors.png, u.png, rho.png, S.png, "
        "torques.png. Needs matplotlib (the plots extra).",
    )
    q.add_argument("run", type=Path, metavar="RUN")
    q.add_argument("--out", type=Path, default=None, metavar="DIR", help="default: RUN-plots/ beside the run")
    q.add_argument("--overwrite", **overwrite)
    return {"compare": _cmd_compare, "export": _cmd_export, "plot": _cmd_plot}
