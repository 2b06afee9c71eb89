"""``formation agent --robot ID`` (or ``--robots 1-50``): followers' on-board controllers.

One process runs one follower's controller, or several (``--robots``): then every hosted agent
keeps its own core, subscriptions, fault injector and role ``agent/<id>``, and their messages still
cross Zenoh (see :mod:`formation.net.agent_host`).
"""

from __future__ import annotations

from formation.errors import BadInput
from formation.net.agent_host import AgentHost
from formation.net.shell import ProcessShell, role_file, setup_logging
from formation.options import AgentOptions
from formation.team import FollowerCore


def main(options: AgentOptions) -> int:
    """Run the controllers of ``options.hosted`` until the end of the run; returns the exit code."""
    role = options.role
    setup_logging(role)
    scenario = options.process.scenario.load()
    followers = [f.id for f in scenario.followers]
    strangers = [r for r in options.hosted if r not in followers]
    if strangers:
        raise BadInput(
            f"robot {', '.join(map(str, strangers))} is not a follower of {scenario.source} "
            f"(followers: {', '.join(str(f) for f in followers)})"
        )
    with ProcessShell(role, options.process, scenario) as shell:
        host = AgentHost(shell, [FollowerCore(scenario, r) for r in options.hosted], lambda r: f"agent/{r}")
        try:
            return host.run()
        finally:
            for agent_role, diag in host.diagnostics().items():
                shell.write_json(f"diag/{role_file(agent_role)}.json", diag)
