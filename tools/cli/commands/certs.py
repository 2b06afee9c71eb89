"""``formation certs``: a CA and one certificate per role (and optionally passwords) for secure runs."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

HELP = """\
Writes DIR/ca.pem and ca.key (the CA), and DIR/<role>.pem and <role>.key per role (agent/3 ->
agent-3.pem): X.509 v3, ECDSA P-256, usable to listen and to connect (serverAuth + clientAuth),
subjectAltName localhost, 127.0.0.1 and every --host. DIR is created with mode 0700, every file
0600; private keys are never printed. Give each host ca.pem and its own role's pair only; keep
ca.key where certificates are made. See docs/security.md.

  formation certs --out certs --scenario paper            every role of a run of the paper scenario
  formation certs --out certs --roles plant/3-4 --reuse-ca --host robot3.lab    a bridge added later
"""


def _parse_bridge(text: str | None) -> tuple[int, ...]:
    if not text:
        return ()
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--bridge {text!r}: expected robot ids separated by commas, e.g. 3,4") from None


def _roles(args: argparse.Namespace) -> list[str]:
    if args.roles and args.scenario:
        raise ValueError("give --roles or --scenario, not both")
    if args.roles:
        return [r.strip() for r in args.roles.split(",") if r.strip()]
    if args.scenario:
        from formation import scenario
        from formation.net.access import scenario_roles

        s = scenario.load(args.scenario)
        return scenario_roles(s, _parse_bridge(args.bridge), _groups(args, s))
    raise ValueError("give the roles: --roles plant,leader,agent/1,...,monitor,launcher or --scenario NAME|FILE")


def _groups(args: argparse.Namespace, s) -> list[tuple[int, ...]] | None:
    """The agent processes as ``formation run --agents-per-process N`` makes them (None: one each)."""
    if args.agents_per_process is None:
        return None
    from formation.tools.launcher.grouping import agent_groups

    return agent_groups([f.id for f in s.followers], args.agents_per_process)


def _cmd_certs(args: argparse.Namespace) -> int:
    from formation.errors import BadInput, FormationError
    from formation.net.certs import make_certs, make_users

    try:
        if args.configs and not (args.scenario and args.namespace and args.endpoint):
            raise BadInput(f"--configs {args.configs} needs --scenario, --namespace and --endpoint")
        roles = _roles(args)
        if args.configs in ("router", "usrpwd") and "router" not in roles:
            roles.append("router")  # the hub's own certificate (and password)
        # username/password is for where certificates are impossible: none are made for it
        pairs = (
            []
            if args.configs == "usrpwd"
            else make_certs(args.out, roles, tuple(args.host), args.days, args.overwrite, args.reuse_ca)
        )
        users = make_users(args.out, roles) if args.usrpwd or args.configs == "usrpwd" else None
        configs = _write_configs(args) if args.configs else []
    except FormationError:
        raise  # CertError, AccessError, ScenarioError: run_command prints the line and its exit code
    except ValueError as exc:  # a value the certificate library refuses (a bad --host, --days...)
        raise BadInput(str(exc)) from None
    if pairs:
        print(f"certificates in {args.out} (CA: ca.pem; keep ca.key off the robots):")
    for p in pairs:
        print(f"  {p.role:12s} {p.cert.name} {p.key.name}")
    if users is not None:
        print(f"passwords: <role>.pwd; the hub's users file: {users.name}")
    if configs:
        print(f"Zenoh configurations ({args.configs} topology, namespace {args.namespace}) for --zenoh-config:")
        for role, path in configs:
            print(f"  {role:12s} {path}")
    return 0


def _write_configs(args: argparse.Namespace) -> list[tuple[str, Path]]:
    """DIR/zenoh/<cn>.json5 for every role of the scenario (and the router in that topology)."""
    from formation import scenario
    from formation.net.access import role_configs, write_config
    from formation.net.certs import common_name

    s = scenario.load(args.scenario)
    cfgs = role_configs(
        s,
        args.namespace,
        args.out,
        args.endpoint,
        args.configs,
        args.hub,
        args.hub_listen,
        _parse_bridge(args.bridge),
        _groups(args, s),
    )
    (args.out / "zenoh").mkdir(mode=0o700, exist_ok=True)
    return [(role, write_config(args.out / "zenoh" / f"{common_name(role)}.json5", c)) for role, c in cfgs.items()]


def register(sub: argparse._SubParsersAction) -> dict[str, Callable[[argparse.Namespace], int]]:
    p = sub.add_parser(
        "certs",
        help="make a CA and one certificate per role for --secure runs",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="certificate directory (made 0700)")
    p.add_argument(
        "--roles", default=None, metavar="LIST", help="roles separated by commas, e.g. plant,agent/1,monitor"
    )
    p.add_argument("--scenario", default=None, metavar="NAME|FILE", help="every role of a run of this scenario")
    p.add_argument(
        "--bridge", default=None, metavar="IDS", help="with --scenario: robots driven by a bridge (plant/<ids> roles)"
    )
    p.add_argument(
        "--agents-per-process",
        type=int,
        default=None,
        metavar="N",
        help="with --scenario: agents hosted N per process, as formation run --agents-per-process N "
        "(roles agents/<ids>)",
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="DNS name or IP address peers dial to reach a process (added to localhost, 127.0.0.1); repeatable",
    )
    p.add_argument("--days", type=int, default=365, metavar="N", help="validity in days (default 365)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing CA (its certificates stop working)")
    p.add_argument("--reuse-ca", action="store_true", help="sign the new certificates with the existing CA")
    p.add_argument(
        "--usrpwd", action="store_true", help="also a password per role (<role>.pwd) and the hub's users.txt"
    )
    g = p.add_argument_group("Zenoh configurations for processes started by hand (--zenoh-config FILE)")
    g.add_argument(
        "--configs",
        choices=["peer", "router", "usrpwd"],
        default=None,
        help="also write DIR/zenoh/<role>.json5: peer (mTLS, every process carries the policy), router (mTLS, "
        "the router carries it) or usrpwd (a router, username/password instead of certificates, tcp/ endpoint)",
    )
    g.add_argument("--namespace", default=None, help="the run's namespace (the policy names its keys)")
    g.add_argument(
        "--endpoint", default=None, metavar="tls/HOST:PORT", help="where every process connects (usrpwd: tcp/HOST:PORT)"
    )
    g.add_argument("--hub", default="plant", metavar="ROLE", help="peer topology: the role listening on it (plant)")
    g.add_argument(
        "--hub-listen", default=None, metavar="ENDPOINT", help="what the hub listens on (default: --endpoint)"
    )
    return {"certs": _cmd_certs}
