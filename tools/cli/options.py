"""Every command-line option of the processes and of ``formation run``/``start``, defined once, and
the builders that turn the parsed ``argparse.Namespace`` into the frozen options of
:mod:`formation.options` (the Namespace goes no further than this module)."""

from __future__ import annotations

import argparse
from pathlib import Path

from formation.errors import BadInput
from formation.options import (
    CLOCKS,
    LOCKSTEP_TIMEOUT_S,
    AgentOptions,
    LeaderOptions,
    MonitorOptions,
    PlantOptions,
    ProcessOptions,
    RecordingOptions,
    RunOptions,
    ScenarioChoice,
    StartOptions,
    ZenohOptions,
)

# ---------------------------------------------------------------- definitions


def add_scenario_options(p: argparse.ArgumentParser, default: str = "paper-100hz") -> None:
    """--scenario, --controller, --duration, --seed and the fault options: every command that runs a team."""
    from formation.controllers import law_names
    from formation.scenario import BUILTIN
    from formation.tools.cli.parser import law_argument

    p.add_argument(
        "--scenario",
        default=default,
        metavar="NAME|FILE",
        help=f"built-in scenario name ({', '.join(BUILTIN)}) or a TOML file (default: {default})",
    )
    p.add_argument(
        "--controller",
        default=None,
        type=law_argument,
        metavar="LAW",
        help=f"formation law: {', '.join(law_names())}, or a module:Class path (default: the scenario's)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="run length in seconds")
    p.add_argument("--seed", type=int, default=None, metavar="N", help="seed of the disturbances and faults")
    add_fault_options(p)


def add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("network faults on every inter-robot link (more in the scenario's [network])")
    g.add_argument("--latency-ms", type=float, default=None, metavar="MS", help="added delay of every share")
    g.add_argument(
        "--jitter-ms",
        type=float,
        default=None,
        metavar="MS",
        help="delay jitter (distribution: the scenario's jitter_distribution, uniform +-MS by default)",
    )
    g.add_argument("--loss", type=float, default=None, metavar="P", help="probability a share is lost")


def add_zenoh_options(p: argparse.ArgumentParser) -> None:
    """How a process reaches the others: every process command and ``formation start``."""
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (default tcp/127.0.0.1:0); repeatable",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447; repeatable",
    )
    p.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        metavar="FILE",
        help="a Zenoh JSON5 configuration file (replaces the embedded loopback default)",
    )
    p.add_argument(
        "--tls-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="mutual TLS with this role's certificate from DIR (formation certs) and the run's access "
        "policy; --listen/--connect endpoints are then tls/ (default listen tls/127.0.0.1:0)",
    )


def add_clock_option(p: argparse.ArgumentParser, default: str = "wall", helptext: str | None = None) -> None:
    p.add_argument(
        "--clock",
        choices=list(CLOCKS),
        default=default,
        help=helptext or "wall: paced by the real clock; lockstep: step only when every input arrived",
    )


def add_process_options(p: argparse.ArgumentParser, scenario: str = "paper-100hz") -> None:
    """What every process command (plant, agent, leader, monitor, the ROS 2 bridge) takes."""
    add_scenario_options(p, scenario)
    p.add_argument("--namespace", default="default", help="run namespace: keys live under formation/<namespace>/")
    add_clock_option(p)
    add_zenoh_options(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR", help="where to write this process's files")
    p.add_argument(
        "--lockstep-timeout",
        type=float,
        default=LOCKSTEP_TIMEOUT_S,
        metavar="S",
        help=f"lockstep: fail when an input is missing this long (default {LOCKSTEP_TIMEOUT_S:g} s)",
    )
    p.add_argument(
        "--parent-pipe",
        action="store_true",
        help="stop when standard input closes (formation run holds the other end: a killed launcher leaves "
        "no process behind)",
    )
    p.add_argument(
        "--join",
        type=float,
        default=None,
        metavar="T0",
        help="rejoin a wall-clock run already started at epoch time T0, without the start barrier "
        "(how formation run restarts a process)",
    )


def add_recording_options(p: argparse.ArgumentParser) -> None:
    """Where the monitor's Rerun recording goes; shared by ``formation monitor`` and ``formation run``."""
    g = p.add_argument_group("the monitor's Rerun recording (default: DIR/recording.rrd; never a viewer)")
    g.add_argument("--no-rerun", action="store_true", help="write no recording")
    g.add_argument(
        "--rerun-serve",
        type=int,
        default=None,
        metavar="PORT",
        nargs="?",
        const=9876,
        help="also serve the run live on 127.0.0.1: Rerun's gRPC server on PORT (default 9876) and its web "
        "viewer on PORT+1; the monitor prints the URL to open. The live view ends with the run",
    )
    g.add_argument(
        "--rerun-connect",
        default=None,
        metavar="URL",
        help="also stream to a Rerun viewer at URL (e.g. rerun+http://127.0.0.1:9876/proxy)",
    )


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robots", default=None, metavar="IDS", help="comma-separated robot ids to emulate (default: all)")
    p.add_argument(
        "--ground-truth",
        type=Path,
        default=None,
        metavar="FILE",
        help="record the true states at the sensor rate into this .npz file",
    )


def add_agent_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--robot", type=int, metavar="ID", help="the follower this agent controls")
    g.add_argument(
        "--robots",
        default=None,
        metavar="IDS",
        help="several followers' agents in this one process (one session, one main thread), e.g. 1-50 "
        "or 1,3,5-9; each keeps its own core, subscriptions, faults and role agent/<id>",
    )


def add_leader_arguments(p: argparse.ArgumentParser) -> None:
    """The leader takes only the common process options."""


def add_monitor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--rerun-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="recording file (default: DIR/recording.rrd when --out DIR is given)",
    )
    add_recording_options(p)


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """``formation run``: the launcher's options."""
    add_scenario_options(p, "paper-100hz")
    add_clock_option(
        p, helptext="wall: real time, as on robots (default); lockstep: deterministic, as fast as the CPU allows"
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
        help="lockstep: a process that waits this long for an input fails, naming it "
        f"(default {LOCKSTEP_TIMEOUT_S:g} s)",
    )
    p.add_argument(
        "--bridge",
        default=None,
        metavar="IDS",
        help="robots driven by an external bridge (comma-separated ids): the emulator runs the others "
        "and the run starts when the bridge's token alive/plant/<ids joined by -> appears",
    )
    p.add_argument(
        "--bridge-cmd",
        default=None,
        choices=["ros2"],
        help="start the bridge of the --bridge robots here and supervise it (ros2: formation bridge ros2, "
        "its ROS side on rmw_zenoh's router tcp/127.0.0.1:7447 unless --fake-robots)",
    )
    p.add_argument(
        "--fake-robots",
        action="store_true",
        help="with --bridge-cmd ros2: also start ROS-free fake TurtleBot3s for the bridged robots "
        "(formation ros2-fake-robot), to rehearse a lab session on one machine",
    )
    p.add_argument(
        "--port",
        type=int,
        default=None,
        metavar="PORT",
        help="the launcher's Zenoh listen port on 127.0.0.1 (default: a free one); others connect to it",
    )
    p.add_argument(
        "--secure",
        action="store_true",
        help="mutual TLS on every link and the run's access-control policy; certificates are made into "
        "DIR/tls (see docs/security.md)",
    )
    p.add_argument(
        "--tls-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="like --secure, with the run's certificates already in DIR (formation certs --out DIR --scenario ...)",
    )
    p.add_argument(
        "--restart",
        default=None,
        choices=["agents"],
        help="supervisor policy: agents: an agent that crashes is started again and rejoins the team "
        "(fresh memory and gains) instead of ending the run (wall clock only)",
    )
    p.add_argument(
        "--agents-per-process",
        type=int,
        default=None,
        metavar="N",
        help="followers hosted by each agent process (default: one each while the team fits in 8 "
        "processes, else as many as keep it at 8: 100 followers -> 5 processes of 20)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="clear a non-empty --out DIR first (without it, one is refused)"
    )
    add_recording_options(p)


def add_start_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--namespace", required=True)
    p.add_argument("--roles", required=True, help="comma-separated, e.g. plant,leader,agent/1,agent/2,monitor")
    add_clock_option(p)
    add_zenoh_options(p)
    p.add_argument("--timeout", type=float, default=60.0, metavar="S", help="give up after S seconds (default 60)")
    p.add_argument(
        "--scenario",
        default=None,
        metavar="NAME|FILE",
        help="the run's scenario: start then carries its duration and rates (contract version 2)",
    )
    p.add_argument("--duration", type=float, default=None, metavar="S", help="with --scenario: the run length")


# ---------------------------------------------------------------- builders


def robot_ids(text: str, option: str) -> tuple[int, ...]:
    """``"3,4"`` -> (3, 4); anything else is a BadInput naming the option and the value."""
    try:
        ids = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise BadInput(f"{option} {text!r}: expected comma-separated robot ids, e.g. 3,4") from None
    if len(set(ids)) != len(ids):
        raise BadInput(f"{option} {text!r}: a robot is named twice")
    return ids


def robot_ranges(text: str, option: str) -> tuple[int, ...]:
    """``"1-3,7"`` -> (1, 2, 3, 7); anything else is a BadInput naming the option and the value."""
    ids: list[int] = []
    try:
        for part in text.split(","):
            first, sep, last = part.strip().partition("-")
            lo, hi = int(first), int(last) if sep else int(first)
            if hi < lo:
                raise ValueError
            ids.extend(range(lo, hi + 1))
    except ValueError:
        raise BadInput(f"{option} {text!r}: expected robot ids and ranges, e.g. 1-50 or 1,3,5-9") from None
    if len(set(ids)) != len(ids):
        raise BadInput(f"{option} {text!r}: a robot is named twice")
    return tuple(ids)


def scenario_choice(args: argparse.Namespace) -> ScenarioChoice:
    return ScenarioChoice(
        source=args.scenario,
        controller=getattr(args, "controller", None),
        duration_s=getattr(args, "duration", None),
        seed=getattr(args, "seed", None),
        latency_ms=getattr(args, "latency_ms", None),
        jitter_ms=getattr(args, "jitter_ms", None),
        loss=getattr(args, "loss", None),
    )


def zenoh_options(args: argparse.Namespace) -> ZenohOptions:
    return ZenohOptions(tuple(args.listen), tuple(args.connect), args.zenoh_config, args.tls_dir)


def process_options(args: argparse.Namespace) -> ProcessOptions:
    return ProcessOptions(
        scenario=scenario_choice(args),
        namespace=args.namespace,
        clock=args.clock,
        zenoh=zenoh_options(args),
        out=args.out,
        lockstep_timeout_s=args.lockstep_timeout,
        parent_pipe=getattr(args, "parent_pipe", False),
        join_t0_wall_s=getattr(args, "join", None),
    )


def recording_options(args: argparse.Namespace) -> RecordingOptions:
    return RecordingOptions(enabled=not args.no_rerun, serve_port=args.rerun_serve, connect_url=args.rerun_connect)


def plant_options(args: argparse.Namespace) -> PlantOptions:
    robots = robot_ids(args.robots, "--robots") if args.robots else None
    return PlantOptions(process_options(args), robots, args.ground_truth)


def agent_options(args: argparse.Namespace) -> AgentOptions:
    robots = robot_ranges(args.robots, "--robots") if args.robots else ()
    return AgentOptions(process_options(args), args.robot, robots)


def leader_options(args: argparse.Namespace) -> LeaderOptions:
    return LeaderOptions(process_options(args))


def monitor_options(args: argparse.Namespace) -> MonitorOptions:
    return MonitorOptions(process_options(args), recording_options(args), args.rerun_file)


def run_options(args: argparse.Namespace) -> RunOptions:
    return RunOptions(
        scenario=scenario_choice(args),
        out=args.out,
        clock=args.clock,
        namespace=args.namespace,
        lockstep_timeout_s=args.lockstep_timeout,
        bridge=robot_ids(args.bridge, "--bridge") if args.bridge else (),
        port=args.port,
        recording=recording_options(args),
        restart=args.restart,
        secure=args.secure or args.tls_dir is not None,
        tls_dir=args.tls_dir,
        bridge_cmd=getattr(args, "bridge_cmd", None),
        fake_robots=getattr(args, "fake_robots", False),
        agents_per_process=getattr(args, "agents_per_process", None),
    )


def start_options(args: argparse.Namespace) -> StartOptions:
    roles = tuple(r.strip() for r in args.roles.split(",") if r.strip())
    scenario = None
    if args.scenario is not None or args.duration is not None:
        scenario = ScenarioChoice(source=args.scenario or "paper-100hz", duration_s=args.duration)
    return StartOptions(args.namespace, roles, args.clock, zenoh_options(args), args.timeout, scenario)
