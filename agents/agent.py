"""``formation agent --robot ID``: one follower's on-board controller as its own process."""

from __future__ import annotations

import argparse

import numpy as np

from formation.net.control_loop import ControlLoop, StepResult
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.team import FollowerCore


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", type=int, required=True, metavar="ID", help="the follower this agent controls")


def main(args: argparse.Namespace) -> int:
    role = f"agent/{args.robot}"
    setup_logging(role)
    shell = ProcessShell(role, args)
    loop = None
    try:
        if args.robot not in [f.id for f in shell.scenario.followers]:
            raise SystemExit(
                f"robot {args.robot} is not a follower of {shell.scenario.source} "
                f"(followers: {', '.join(str(f.id) for f in shell.scenario.followers)})"
            )
        core = FollowerCore(shell.scenario, args.robot)

        def compute(step: int) -> StepResult:
            out = core.step(step)
            rho = out.law.rho if out.law is not None else np.zeros(2)
            return StepResult(out.command, out.share, out.u, rho, out.ages_s)

        loop = ControlLoop(shell, args.robot, core.hears, core, compute)
        return loop.run()
    finally:
        if loop is not None:
            diag = loop.diagnostics()
            shell.write_json(f"diag/{role_file(role)}.json", diag)
        shell.close()
