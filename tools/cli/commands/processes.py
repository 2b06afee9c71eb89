"""``formation run``, ``start`` and the four process commands (plant, agent, leader, monitor).

Each handler builds its frozen options from the command line (:mod:`formation.tools.cli.options`)
and calls the process's ``main(options)`` or the API; heavy imports stay inside the handlers.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

from formation.tools.cli import options as cli_options

Handler = Callable[[argparse.Namespace], int]

# name, module with main(options), options builder, argument adder, help
PROCESSES: tuple[tuple[str, str, Callable, Callable, str], ...] = (
    (
        "plant",
        "formation.plant.emulator",
        cli_options.plant_options,
        cli_options.add_plant_arguments,
        "the robot emulator process (one implementation of the wire contract)",
    ),
    (
        "agent",
        "formation.agents.agent",
        cli_options.agent_options,
        cli_options.add_agent_arguments,
        "one follower's controller process",
    ),
    (
        "leader",
        "formation.leader.leader",
        cli_options.leader_options,
        cli_options.add_leader_arguments,
        "the leader's process",
    ),
    (
        "monitor",
        "formation.tools.monitor.monitor",
        cli_options.monitor_options,
        cli_options.add_monitor_arguments,
        "the monitor process (listens to everything, commands nothing)",
    ),
)


def _process_command(module: str, build: Callable) -> Handler:
    def run(args: argparse.Namespace) -> int:
        options = build(args)  # bad options are refused before the module (and Zenoh) is imported
        return importlib.import_module(module).main(options)

    return run


def _cmd_run(args: argparse.Namespace) -> int:
    from formation import api

    o = cli_options.run_options(args)
    scenario = o.scenario.load()  # a bad scenario is rejected before any process starts
    if o.out is not None:  # never mix two runs in one directory (the default one is always new)
        from formation.outdir import prepare_out

        prepare_out(o.out, getattr(args, "overwrite", False))
    api.run(
        scenario,
        o.out,
        o.clock,
        namespace=o.namespace,
        lockstep_timeout_s=o.lockstep_timeout_s,
        bridge=o.bridge,
        port=o.port,
        recording=o.recording,
        restart=o.restart,
        secure=o.secure,
        tls_dir=o.tls_dir,
        bridge_cmd=o.bridge_cmd,
        fake_robots=o.fake_robots,
        agents_per_process=o.agents_per_process,
    )
    return 0


def _cmd_start(args: argparse.Namespace) -> int:
    from formation.tools.launcher.barrier import start_run

    return start_run(cli_options.start_options(args))


def register_run(sub: argparse._SubParsersAction) -> dict[str, Handler]:
    p = sub.add_parser(
        "run",
        help="run the team as separate processes over Zenoh (the main job)",
        description="Start the plant emulator, the leader, one agent per follower and the monitor "
        "as processes talking over Zenoh on 127.0.0.1; run the scenario; write "
        "DIR/metrics.json, DIR/timeseries.npz, DIR/ground_truth.npz, DIR/scenario.toml "
        "and DIR/logs/.",
    )
    cli_options.add_run_arguments(p)
    return {"run": _cmd_run}


def register_processes(sub: argparse._SubParsersAction) -> dict[str, Handler]:
    commands: dict[str, Handler] = {}
    for name, module, build, add_arguments, helptext in PROCESSES:
        p = sub.add_parser(
            name,
            help=helptext,
            description=helptext.capitalize() + ". Normally started by "
            "'formation run'; runnable by hand, e.g. on another host.",
        )
        cli_options.add_process_options(p)
        add_arguments(p)
        commands[name] = _process_command(module, build)
    return commands


def register_start(sub: argparse._SubParsersAction) -> dict[str, Handler]:
    p = sub.add_parser(
        "start",
        help="start a run whose processes were started by hand (waits for them)",
        description="For processes started by hand (e.g. on several hosts): wait until every role "
        "has declared itself in the namespace, then send the start message. Roles: plant "
        "(or plant/<ids>), leader, agent/<id>, monitor.",
    )
    cli_options.add_start_arguments(p)
    return {"start": _cmd_start}


def register(sub: argparse._SubParsersAction) -> dict[str, Handler]:
    """run, the four processes and start, in that order."""
    return {**register_run(sub), **register_processes(sub), **register_start(sub)}
