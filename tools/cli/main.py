"""``formation``: the one command-line entry point. Each subcommand lives in its own module."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from formation.config import ScenarioError
from formation.net.shell import add_scenario_options, add_zenoh_options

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
    from formation.net.shell import scenario_from_args

    return scenario_from_args(args)


def _cmd_scenario(args: argparse.Namespace) -> int:
    from formation import scenario

    if args.action == "generate":
        from formation.tools.experiments.scenario_gen import team

        if args.followers is None:
            raise ScenarioError("formation scenario generate: give --followers N")
        sys.stdout.write(team(args.followers, control_hz=args.control_hz).to_toml())
        return 0
    if args.action == "list":
        for name in scenario.BUILTIN:
            print(f"{name:14s} {scenario.load(name).description}")
        return 0
    if args.target is None:
        raise ScenarioError(f"formation scenario {args.action}: give a scenario name or file")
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
    from formation.simulation import simulate
    from formation.tools.cli.progress import Progress

    s = load_scenario(args)
    record = simulate(s, Progress(f"simulate {s.name} {s.controller}"))
    m = record.save(args.out)
    if args.rerun:
        from formation.tools.recording.recording import record_run

        record_run(record, args.out / "recording.rrd")
    idx = m["indices"]["paper"]
    print(
        f"{s.controller}: RMSE {idx['RMSE']:.4f}  ISE {idx['ISE']:.1f}  IAE {idx['IAE']:.1f}  "
        f"final E {m['final_E']:.4f} m  -> {args.out}/metrics.json"
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from formation.tools.experiments.reproduce import reproduce

    return reproduce(
        args.out, duration_s=args.duration, seed=args.seed, scenario_name=args.scenario, budget_mps2=args.budget
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from formation.tools.launcher.launcher import Launcher, default_out

    s = load_scenario(args)  # a bad scenario is rejected before any process starts
    out = args.out or default_out(s)
    extra: dict[str, list[str]] = {}
    if args.lockstep_timeout is not None:
        for sub_name in ("plant", "agent", "leader", "monitor"):
            extra[sub_name] = ["--lockstep-timeout", str(args.lockstep_timeout)]
    monitor = list(extra.get("monitor", []))
    if args.no_rerun:
        monitor.append("--no-rerun")
    if args.rerun_serve is not None:
        monitor += ["--rerun-serve", str(args.rerun_serve)]
    if args.rerun_connect:
        monitor += ["--rerun-connect", args.rerun_connect]
    bridged = tuple(int(x) for x in args.bridge.split(",")) if args.bridge else ()
    try:
        launcher = Launcher(
            s,
            out,
            args.clock,
            namespace=args.namespace,
            extra_args={**extra, "monitor": monitor},
            bridged=bridged,
            listen_port=args.port,
        )
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return launcher.run()


def _process_command(module: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        import importlib

        from formation.net.shell import LockstepTimeout

        try:
            return importlib.import_module(module).main(args)
        except LockstepTimeout as exc:
            print(f"formation {args.command}: {exc}", file=sys.stderr)
            return 3
        except RuntimeError as exc:
            if type(exc).__name__ != "PlantDiverged":
                raise
            print(f"formation {args.command}: {exc}", file=sys.stderr)
            return 4

    return run


def _cmd_sweep(args: argparse.Namespace) -> int:
    from formation.tools.experiments.sweep import run_sweep

    return run_sweep(args.spec, args.out, clock=args.clock, networked=args.networked, jobs=args.jobs, rerun=args.rerun)


def _cmd_start(args: argparse.Namespace) -> int:
    from formation.tools.launcher.launcher import start_run

    roles = [r.strip() for r in args.roles.split(",") if r.strip()]
    return start_run(args.namespace, roles, args.clock, args.listen, args.connect, args.zenoh_config, args.timeout)


def _cmd_view(args: argparse.Namespace) -> int:
    from formation.tools.viewer import viewer

    try:
        return viewer.view(args.target, web=args.web, port=args.port)
    except viewer.ViewerError as exc:
        print(f"formation view: {exc}", file=sys.stderr)
        return 1


def _cmd_snapshot(args: argparse.Namespace) -> int:
    from formation.tools.viewer import viewer

    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        print(f"formation snapshot: --size {args.size!r}: expected WIDTHxHEIGHT, e.g. 1600x900", file=sys.stderr)
        return 2
    try:
        path = viewer.snapshot(args.target, args.png, width=w, height=h, timeout_s=args.timeout)
    except viewer.ViewerError as exc:
        print(f"formation snapshot: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from formation.tools.bench import bench

    return bench.main(args)


# Commands defined in their own module under formation.tools.cli.commands: each module has
# ``register(sub) -> dict[str, handler]`` that adds its subparsers (heavy imports inside handlers,
# so that ``formation --help`` stays fast).
COMMAND_MODULES: tuple[str, ...] = ("router", "certs", "analysis")


def build_parser() -> argparse.ArgumentParser:
    from pathlib import Path

    parser = argparse.ArgumentParser(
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
    commands["reproduce"] = _cmd_reproduce

    p = sub.add_parser(
        "run",
        help="run the team as separate processes over Zenoh (the main job)",
        description="Start the plant emulator, the leader, one agent per follower and the monitor "
        "as processes talking over Zenoh on 127.0.0.1; run the scenario; write "
        "DIR/metrics.json, DIR/timeseries.npz, DIR/ground_truth.npz, DIR/scenario.toml "
        "and DIR/logs/.",
    )
    add_scenario_options(p, "paper-100hz")
    p.add_argument(
        "--clock",
        choices=["wall", "lockstep"],
        default="wall",
        help="wall: real time, as on robots (default); lockstep: deterministic, as fast as the CPU allows",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (default: runs/<time>-<scenario>-<controller>/)",
    )
    p.add_argument("--namespace", default=None, help="Zenoh key namespace (default: a fresh random one)")
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=None,
        metavar="S",
        help="lockstep: a process that waits this long for an input fails, naming it (default 20 s)",
    )
    p.add_argument(
        "--bridge",
        default=None,
        metavar="IDS",
        help="robots driven by an external bridge (comma-separated ids): the emulator runs the others "
        "and the run starts when the bridge's token alive/plant/<ids joined by -> appears",
    )
    p.add_argument(
        "--port",
        type=int,
        default=None,
        metavar="PORT",
        help="the launcher's Zenoh listen port on 127.0.0.1 (default: a free one); others connect to it",
    )
    from formation.tools.monitor.monitor import add_recording_options

    add_recording_options(p)
    commands["run"] = _cmd_run

    from formation.net.shell import add_process_options

    for name, module, helptext in (
        ("plant", "formation.plant.emulator", "the robot emulator process (one implementation of the wire contract)"),
        ("agent", "formation.agents.agent", "one follower's controller process"),
        ("leader", "formation.leader.leader", "the leader's process"),
        ("monitor", "formation.tools.monitor.monitor", "the monitor process (listens to everything, commands nothing)"),
    ):
        import importlib

        p = sub.add_parser(
            name,
            help=helptext,
            description=helptext.capitalize() + ". Normally started by "
            "'formation run'; runnable by hand, e.g. on another host.",
        )
        add_process_options(p)
        importlib.import_module(module).add_arguments(p)
        commands[name] = _process_command(module)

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
    commands["sweep"] = _cmd_sweep

    p = sub.add_parser(
        "start",
        help="start a run whose processes were started by hand (waits for them)",
        description="For processes started by hand (e.g. on several hosts): wait until every role "
        "has declared itself in the namespace, then send the start message. Roles: plant "
        "(or plant/<ids>), leader, agent/<id>, monitor.",
    )
    p.add_argument("--namespace", required=True)
    p.add_argument("--roles", required=True, help="comma-separated, e.g. plant,leader,agent/1,agent/2,monitor")
    p.add_argument("--clock", choices=["wall", "lockstep"], default="wall")
    add_zenoh_options(p)
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="give up after S seconds (default 60)")
    commands["start"] = _cmd_start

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
        choices=["core", "loop", "monitor"],
        help="core: the in-process simulation; loop: latency and pacing of the networked team; "
        "monitor: whether the monitor keeps up with a 20-robot team at 100 Hz",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S")
    commands["bench"] = _cmd_bench

    import importlib

    for name in COMMAND_MODULES:
        commands.update(importlib.import_module(f"formation.tools.cli.commands.{name}").register(sub))

    parser.set_defaults(_commands=commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args._commands[args.command](args)
    except ScenarioError as exc:
        print(f"formation {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"formation {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
