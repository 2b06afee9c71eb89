"""``formation leader``: drives the leader robot along its reference and shares its state and u_n."""

from __future__ import annotations

import argparse

import numpy as np

from formation.net.control_loop import ControlLoop, StepResult
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.team import LeaderCore


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The leader takes only the common process options."""


def main(args: argparse.Namespace) -> int:
    loop = None
    role = "leader"
    setup_logging(role)
    shell = ProcessShell(role, args)
    try:
        core = LeaderCore(shell.scenario)

        def compute(step: int) -> StepResult:
            command, share, u = core.step(step)
            return StepResult(command, share, u, np.zeros(2))

        loop = ControlLoop(shell, core.robot, (), core, compute)
        return loop.run()
    finally:
        if loop is not None:
            shell.write_json(f"diag/{role_file(role)}.json", loop.diagnostics())
        shell.close()
