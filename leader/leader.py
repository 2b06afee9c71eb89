"""``formation leader``: drives the leader robot along its reference and shares its state and u_n."""

from __future__ import annotations

from formation.net.control_loop import ControlLoop
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.options import LeaderOptions
from formation.team import LeaderCore


def main(options: LeaderOptions) -> int:
    """Run the leader's controller until the end of the run; returns the exit code."""
    role = options.role
    setup_logging(role)
    with ProcessShell(role, options.process) as shell:
        loop = ControlLoop(shell, LeaderCore(shell.scenario))
        try:
            return loop.run()
        finally:
            shell.write_json(f"diag/{role_file(role)}.json", loop.diagnostics())
