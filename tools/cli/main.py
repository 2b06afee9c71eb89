"""``formation``: the one command-line entry point, a thin layer on :mod:`formation.api` and the
processes' ``main(options)``. Options are defined in :mod:`formation.tools.cli.options`; failures
(:mod:`formation.errors`) become one line on stderr and their exit code here, and nowhere below.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from formation.errors import EXIT_INTERRUPTED, BadInput, FormationError
from formation.tools.cli.options import add_scenario_options, scenario_choice
from formation.tools.cli.parser import OneLineParser

EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for `cmd | head` when cmd is killed by it

DESCRIPTION = """\
Distributed formation control of wheeled robots (ADFOFTSMC and two baselines), run in one
process or as separate processes talking over Zenoh.

Start here:
  formation scenario show paper        print the paper's scenario as a file to copy and edit
  formation simulate --out runs/sim    the whole team in one process (reference simulation)
  formation reproduce --out runs/t1    the paper's Table 1, with figures
  formation run --out runs/team        the team as processes over Zenoh (plant, leader, agents, monitor)
  formation sweep examples/sweep-delay-loss.toml --out runs/sweep    network-fault experiments
  formation view runs/team --web       look at a run's Rerun recording
  formation bench core|loop|monitor    speed and latency figures

By hand (e.g. on several hosts), every process in one namespace, then one start:
  formation plant --namespace demo --listen tcp/127.0.0.1:7447 --out runs/demo
  formation agent --robot 1 --namespace demo --connect tcp/127.0.0.1:7447     (one per follower)
  formation leader --namespace demo --connect tcp/127.0.0.1:7447
  formation monitor --namespace demo --connect tcp/127.0.0.1:7447 --out runs/demo
  formation start --namespace demo --connect tcp/127.0.0.1:7447 \
      --roles plant,leader,agent/1,agent/2,agent/3,agent/4,agent/5,monitor
"""


def load_scenario(args: argparse.Namespace):
    """The scenario named by --scenario with the command line's overrides."""
    return scenario_choice(args).load()


def _cmd_scenario(args: argparse.Namespace) -> int:
    from formation import scenario

    if args.action == "generate":
        from formation.tools.experiments.scenario_gen import team

        if args.followers is None:
            raise BadInput("give --followers N")
        try:
            s = team(
                args.followers,
                control_hz=args.control_hz,
                graph=args.graph,
                formation=args.formation,
                spacing_m=args.spacing_m,
            )
        except ValueError as exc:
            raise BadInput(str(exc)) from None
        sys.stdout.write(s.to_toml())
        return 0
    if args.action == "list":
        for name in scenario.BUILTIN:
            print(f"{name:14s} {scenario.load(name).description}")
        return 0
    if args.target is None:
        raise BadInput("give a scenario name or file")
    s = scenario.load(args.target)
    if args.action == "show":
        sys.stdout.write(s.to_toml())
    else:
        print(
            f"{s.source}: ok ({len(s.followers)} followers, leader {s.leader.id}, controller {s.controller}, "
            f"{s.duration_s:g} s, control at {s.rates.control_hz} Hz)"
        )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from formation import api
    from formation.outdir import prepare_out
    from formation.tools.analysis.conventions import console_line
    from formation.tools.cli.progress import Progress

    s = load_scenario(args)
    prepare_out(args.out, args.overwrite)
    record = api.simulate(s, Progress(f"simulate {s.name} {s.controller}"))
    m = record.save(args.out)
    (args.out / "scenario.toml").write_text(s.to_toml())  # the run's own scenario, beside its results
    if args.rerun:
        from formation.tools.recording import record_run

        record_run(record, args.out / "recording.rrd")
    print(f"{s.controller}: {console_line(m)}  -> {args.out}/metrics.json")
    if (m.get("hardware") or {}).get("limits_declared"):
        from formation.hardware_report import verdict

        print(verdict(m["hardware"]))
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from formation.outdir import prepare_out
    from formation.tools.experiments.reproduce import reproduce

    prepare_out(args.out, args.overwrite)
    return reproduce(
        args.out, duration_s=args.duration, seed=args.seed, scenario_name=args.scenario, budget_mps2=args.budget
    )


def _cmd_sweep(args: argparse.Namespace) -> int:
    from formation import api
    from formation.outdir import prepare_out
    from formation.tools.experiments.sweep import holds_results_of, load_spec

    spec = load_spec(args.spec)  # a bad spec is named before anything is written
    prepare_out(args.out, args.overwrite, resumable=lambda out: holds_results_of(out, spec))
    api.sweep(
        args.spec, args.out, args.clock, networked=args.networked, jobs=args.jobs, rerun=args.rerun, dask=args.dask
    )
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from formation.tools.viewer import view

    return view(args.target, web=args.web, port=args.port)  # a ViewerError: exit 1 (run_command)


def _cmd_snapshot(args: argparse.Namespace) -> int:
    from formation.tools.viewer.snapshot import snapshot

    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise BadInput(f"--size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x900") from None
    path = snapshot(args.target, args.png, width=w, height=h, timeout_s=args.timeout)
    print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "secure":  # its options are its own (bench.main passes only the shared ones)
        from formation.tools.bench.secure import bench_secure

        given = {"n": args.pings, "rounds": args.rounds, "rate_hz": args.rate_hz}
        bench_secure(**{k: v for k, v in given.items() if v is not None})  # unset: bench_secure's defaults
        return 0
    from formation.tools.bench import bench

    return bench.main(args.what, args.duration, profile=args.profile, robots=args.robots, minutes=args.minutes)


# Commands defined in their own module under formation.tools.cli.commands: each module has
# ``register(sub) -> dict[str, handler]`` that adds its subparsers (heavy imports inside handlers,
# so that ``formation --help`` stays fast).
OVERWRITE_HELP = "clear a non-empty DIR first (without it, a non-empty DIR is refused: runs are never mixed)"
COMMAND_MODULES: tuple[str, ...] = ("router", "certs", "analysis", "docs", "ros2", "tune")


def build_parser() -> argparse.ArgumentParser:
    from pathlib import Path

    parser = OneLineParser(
        prog="formation", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    commands: dict[str, Callable[[argparse.Namespace], int]] = {}

    p = sub.add_parser("scenario", help="list, show or check scenario files")
    p.add_argument(
        "action",
        choices=["show", "check", "list", "generate"],
        help="show NAME|FILE: print it complete; check FILE: validate; list: the built-ins; "
        "generate --followers N: a team of any size (V formation, tree graph)",
    )
    p.add_argument("target", nargs="?", metavar="NAME|FILE")
    p.add_argument("--followers", type=int, default=None, metavar="N", help="generate: number of followers")
    p.add_argument("--control-hz", type=int, default=100, metavar="HZ", help="generate: sensor/control/share rate")
    p.add_argument(
        "--graph",
        choices=["tree", "chain", "ring", "random-spanning"],
        default="tree",
        help="generate: who hears whom (a spanning tree rooted at the leader, plus cross links)",
    )
    p.add_argument(
        "--formation",
        choices=["wedge", "line", "grid", "circle"],
        default="wedge",
        help="generate: the shape of the followers' slots",
    )
    p.add_argument(
        "--spacing-m", type=float, default=0.25, metavar="M", help="generate: distance between neighbouring slots"
    )
    commands["scenario"] = _cmd_scenario

    p = sub.add_parser(
        "simulate",
        help="run the whole team in one process (the reference simulation)",
        description="Run the team in-process with the networked system's information pattern "
        "and write DIR/metrics.json and DIR/timeseries.npz.",
    )
    add_scenario_options(p, "paper")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    p.add_argument("--rerun", action="store_true", help="also write DIR/recording.rrd (the monitor's layout)")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    commands["simulate"] = _cmd_simulate

    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Table 1 (and figures)",
        description="Run SOCA, DSMC, ADFOFTSMC and the paper-literal variant on the paper's "
        "scenario; write DIR/table1.md, DIR/table1.json and PNG figures.",
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--scenario", default="paper", metavar="NAME|FILE")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument("--seed", type=int, default=None, metavar="N")
    p.add_argument(
        "--budget",
        type=float,
        default=None,
        metavar="MPS2",
        help="cap every law's |u| at this (m/s^2): compare the laws under one effort budget",
    )
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    commands["reproduce"] = _cmd_reproduce

    from formation.tools.cli.commands import processes

    commands.update(processes.register_run(sub))
    commands.update(processes.register_processes(sub))

    p = sub.add_parser(
        "sweep",
        help="network-fault experiments over a grid (results.csv, summary.json, figures)",
        description="Run a grid of controllers x fault settings x seeds over a base scenario "
        "(lockstep, in parallel) and write DIR/results.csv, DIR/summary.json and figures. "
        "Re-running skips the points already in DIR. Example spec: "
        "examples/sweep-delay-loss.toml.",
    )
    p.add_argument("spec", type=Path, metavar="SPEC.toml")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument(
        "--clock",
        choices=["lockstep", "wall"],
        default="lockstep",
        help="lockstep (default; in-process, equal to the networked lockstep run) or wall (real time, "
        "one networked run at a time)",
    )
    p.add_argument("--networked", action="store_true", help="lockstep: run every point as processes over Zenoh")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="parallel runs (default: number of cores)")
    p.add_argument("--rerun", action="store_true", help="also write DIR/runs/<point>/recording.rrd for every run")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="clear DIR first (without it, DIR must be empty or hold this spec's earlier results, which are kept)",
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run the points on a Dask distributed cluster: a scheduler address (tcp://HOST:8786) or 'local' "
        "(a LocalCluster); needs the extra 'dask'. Default: the local process pool",
    )
    commands["sweep"] = _cmd_sweep

    commands.update(processes.register_start(sub))

    p = sub.add_parser(
        "view",
        help="open a recording (native viewer with a display, or --web on 127.0.0.1)",
        description="Open DIR/recording.rrd (or a .rrd file) in Rerun. Without a display, use --web: "
        "it serves the web viewer on 127.0.0.1 and prints the URL (forward the port with "
        "ssh -L to look from another machine).",
    )
    p.add_argument("target", type=Path, metavar="DIR|FILE")
    p.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 instead")
    p.add_argument("--port", type=int, default=None, help="--web: the web viewer's port (default: a free one)")
    commands["view"] = _cmd_view

    p = sub.add_parser(
        "snapshot",
        help="render a PNG of a recording without a display (Rerun's headless viewer)",
        description="Render DIR/recording.rrd (or a .rrd file) to a PNG with Rerun's headless viewer. "
        "Needs Vulkan: on Debian, the package mesa-vulkan-drivers.",
    )
    p.add_argument("target", type=Path, metavar="DIR|FILE")
    p.add_argument("--png", type=Path, required=True, metavar="FILE")
    p.add_argument("--size", default="1600x900", metavar="WxH")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S")
    commands["snapshot"] = _cmd_snapshot

    p = sub.add_parser("bench", help="print speed and latency figures (core, loop, monitor)")
    p.add_argument(
        "what",
        choices=["core", "loop", "monitor", "scale", "wire", "secure", "flood", "soak", "bridge"],
        help="core: the in-process simulation; loop: latency and pacing of the networked team; "
        "monitor: whether the monitor keeps up with a 20-robot team at 100 Hz; scale: the team at "
        "N = 6, 20, 50, 100 robots, wall clock and lockstep; wire: decoding cost per message; secure: "
        "round trip over TCP, mutual TLS, the policy, a router; flood: cost per refused message and the "
        "flood a process absorbs; soak: a long run's memory, recording size and latency drift (--minutes); "
        "bridge: latency through the ROS 2 bridge against the emulator's, CPU per bridged robot",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.add_argument(
        "--profile", action="store_true", help="loop: CPU per tick per process and thread (py-spy too if installed)"
    )
    p.add_argument("--robots", type=int, default=None, metavar="N", help="monitor: robots of the replayed team (20)")
    p.add_argument("--minutes", type=float, default=30.0, metavar="M", help="soak: length of the run (default 30)")
    p.add_argument("--pings", type=int, default=None, metavar="N", help="secure: pings per configuration, round (300)")
    p.add_argument("--rounds", type=int, default=None, metavar="R", help="secure: interleaved rounds (3)")
    p.add_argument("--rate-hz", type=float, default=None, metavar="HZ", help="secure: ping rate (100, the loop's rate)")
    commands["bench"] = _cmd_bench

    import importlib

    for name in COMMAND_MODULES:
        commands.update(importlib.import_module(f"formation.tools.cli.commands.{name}").register(sub))

    parser.set_defaults(_commands=commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return run_command(args)
    except BrokenPipeError:
        # `formation bench core | head -1`: the reader left. Not an error of ours: no traceback, and
        # stdout goes to /dev/null so that the interpreter's final flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


def run_command(args: argparse.Namespace) -> int:
    """Run the parsed command; a failure is one line on stderr and its exit code (formation.errors).

    This is the one place failures become exit codes: every error type of the project is a
    :class:`~formation.errors.FormationError` (scenario files, run directories, output directories,
    viewers, docs tables, ROS 2 options and sessions included). The line starts with the command's
    name (``_prog`` where a sub-command sets one, e.g. ``formation bridge ros2``).
    """
    name = getattr(args, "_prog", None) or f"formation {args.command}"
    try:
        return args._commands[args.command](args)
    except FormationError as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        raise  # main() handles it: the reader left, nothing to report
    except OSError as exc:
        # a path the user gave that is a directory, unreadable, on a full or read-only disk...:
        # one line naming it (a file named: the user's input, exit 2; otherwise a failure, exit 1)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"{name}: {where}{exc.strerror or exc}", file=sys.stderr)
        return BadInput.exit_code if exc.filename else 1


if __name__ == "__main__":
    sys.exit(main())
