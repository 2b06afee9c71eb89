"""``formation agent --robot ID``: one follower's on-board controller as its own process."""

from __future__ import annotations

from formation.errors import BadInput
from formation.net.control_loop import ControlLoop
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.options import AgentOptions
from formation.team import FollowerCore


def main(options: AgentOptions) -> int:
    """Run follower ``options.robot``'s controller until the end of the run; returns the exit code."""
    role = options.role
    setup_logging(role)
    scenario = options.process.scenario.load()
    followers = [f.id for f in scenario.followers]
    if options.robot not in followers:
        raise BadInput(
            f"robot {options.robot} is not a follower of {scenario.source} "
            f"(followers: {', '.join(str(f) for f in followers)})"
        )
    with ProcessShell(role, options.process, scenario) as shell:
        loop = ControlLoop(shell, FollowerCore(scenario, options.robot))
        try:
            return loop.run()
        finally:
            shell.write_json(f"diag/{role_file(role)}.json", loop.diagnostics())
