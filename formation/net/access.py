"""Who may say what on the bus: the access-control policy of a run and the secure session configs.

The policy is derived from the scenario (robot ids, followers, leader) and the run's namespace, with
the key layout of :class:`formation.net.bus.Keys` (nothing here spells a key by hand):

=====================  ===================================================================
role (certificate CN)  may put
=====================  ===================================================================
``agent/i``            ``robot/i/cmd``, ``robot/i/share``, ``diag/agent/i``
``agents/i-j-..``      what each hosted ``agent/i`` may put, and ``diag/agents/i-j-..``
``leader``             ``robot/<leader>/cmd``, ``robot/<leader>/share``, ``diag/leader``
``plant``              ``robot/<every id>/sensor``, ``clock``, ``diag/plant``
``plant/<ids>``        ``robot/<each of ids>/sensor``, ``diag/plant/<ids>``
``monitor``            ``diag/monitor`` only
``launcher``           ``ctl/start``, ``ctl/stop``, ``diag/launcher``
=====================  ===================================================================

Each role may declare the liveliness token ``alive/<its role>`` and no other; a process hosting
several agents (``agents/<ids>``) also ``alive/agent/<id>`` of each agent it hosts, since each of them
declares its token and sends under its own role (:mod:`formation.net.agent_host`). Every authenticated
role may subscribe (samples and liveliness) anywhere in the namespace: the bus is not confidential
between the team's own processes, only closed to outsiders. Anything not listed is denied
(``default_permission: deny``): deletes, queries, puts outside the namespace, and every message of
a peer whose certificate CN (or user name) is not a role of the run.

Zenoh checks a rule on the *receiving* side of a link (ingress) against the identity the link
authenticated. In peer mode every process receives directly from the sender (peers do not route for
other peers), so every process carries the same policy and guards its own ingress; a router in the
middle (``mode="router"``) enforces it alone for its clients. Verified with eclipse-zenoh 1.10: with
mutual TLS, a peer identifies the remote certificate's CN on links it accepted and on links it
opened, so the full mesh of the default topology works. With username/password it does not (the side
that opened a link does not learn the other's user name, so everything it receives is denied, and
every peer would need every password): username/password needs the router topology.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import BadInput
from ..scenario import Scenario
from .bus import Keys
from .certs import CA_CERT, USERS_FILE, common_name, password_path, role_pair, write_private

# Declarations and liveliness every role of the run may send and receive anywhere in the namespace:
# the start barrier (liveliness subscribers with history) and the subscriptions need them.
SHARED_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


class AccessError(BadInput):
    """A role that does not fit the scenario, a missing credential, an endpoint that is not secure."""


def scenario_roles(
    scenario: Scenario, bridged: Iterable[int] = (), groups: Iterable[Iterable[int]] | None = None
) -> list[str]:
    """Every role of a run of ``scenario`` (the launcher's spawned roles, the bridge, the launcher).

    With ``bridged`` robots, the robot side is split as the launcher does it: ``plant/<emulated ids>``
    for the emulator (absent when every robot is bridged) and ``plant/<bridged ids>`` for the bridge.
    ``groups``: the followers per agent process, as the launcher lays them out (None: one each); a
    group of one is ``agent/<id>``, a larger one the hosting role ``agents/<ids joined by ->``.
    """
    agents = _agent_roles(scenario, groups)
    bridged = tuple(bridged)
    for r in bridged:
        if r not in scenario.robot_ids:
            raise AccessError(f"--bridge {r}: not a robot of {scenario.source} (robots: {list(scenario.robot_ids)})")
    if bridged:
        emulated = [r for r in scenario.robot_ids if r not in bridged]
        plants = [_plant_role(emulated)] if emulated else []
        plants.append(_plant_role(bridged))
    else:
        plants = ["plant"]
    return [*plants, "leader", *agents, "monitor", "launcher"]


def _agent_roles(scenario: Scenario, groups: Iterable[Iterable[int]] | None) -> list[str]:
    followers = [f.id for f in scenario.followers]
    if groups is None:
        return [f"agent/{r}" for r in followers]
    groups = [tuple(g) for g in groups]
    placed = [r for g in groups for r in g]
    if sorted(placed) != sorted(followers) or any(not g for g in groups):
        raise AccessError(
            f"agent groups {groups}: every follower of {scenario.source} ({followers}) must be in exactly one"
        )
    return [f"agent/{g[0]}" if len(g) == 1 else "agents/" + "-".join(map(str, g)) for g in groups]


def hosted_agents(role: str) -> tuple[int, ...]:
    """Followers whose controllers run in the process of ``role``: ``agents/1-2`` -> (1, 2),
    ``agent/3`` -> (3,), any other role -> ()."""
    kind, _, ids = role.partition("/")
    if kind in ("agent", "agents") and ids:
        return tuple(int(i) for i in ids.split("-"))
    return ()


def _plant_role(robots: Iterable[int]) -> str:
    return "plant/" + "-".join(str(r) for r in robots)


def robots_of_plant(role: str, scenario: Scenario) -> tuple[int, ...]:
    """Robots a robot-side role speaks for: every robot for ``plant``, the listed ids for ``plant/<ids>``."""
    if role == "plant":
        return tuple(scenario.robot_ids)
    ids = tuple(int(x) for x in role.split("/", 1)[1].split("-"))
    for r in ids:
        if r not in scenario.robot_ids:
            raise AccessError(
                f"role {role}: robot {r} is not in {scenario.source} (robots: {list(scenario.robot_ids)})"
            )
    return ids


def role_puts(role: str, scenario: Scenario, keys: Keys) -> list[str]:
    """Key expressions ``role`` may put on (its own diagnostics included)."""
    common_name(role)  # a one-line error for a malformed role
    own = [keys.diag(role)]
    if role == "leader":
        return [keys.cmd(scenario.leader.id), keys.share(scenario.leader.id), *own]
    if role.startswith("agent/"):
        robot = int(role.split("/", 1)[1])
        if robot not in {f.id for f in scenario.followers}:
            raise AccessError(f"role {role}: robot {robot} is not a follower of {scenario.source}")
        return [keys.cmd(robot), keys.share(robot), *own]
    if role.startswith("agents/"):
        # each hosted agent sends under its own role (agent_host.py): its keys and its diagnostics
        return [put for r in hosted_agents(role) for put in role_puts(f"agent/{r}", scenario, keys)] + own
    if role == "plant" or role.startswith("plant/"):
        # the clock belongs to the one plant of every robot (lockstep has exactly one robot side)
        clock = [keys.clock] if role == "plant" else []
        return [*(keys.sensor(r) for r in robots_of_plant(role, scenario)), *clock, *own]
    if role == "launcher":
        return [keys.start, keys.stop, *own]
    return own  # the monitor: nothing but its diagnostics


def role_tokens(role: str, keys: Keys) -> list[str]:
    """Liveliness tokens ``role`` may declare: its own, and each hosted agent's for ``agents/<ids>``."""
    hosted = [keys.alive(f"agent/{r}") for r in hosted_agents(role)] if role.startswith("agents/") else []
    return [keys.alive(role), *hosted]


def _rule(rule_id: str, messages: Iterable[str], flows: Iterable[str], key_exprs: Iterable[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": list(messages),
        "flows": list(flows),
        "permission": "allow",
        "key_exprs": list(key_exprs),
    }


def access_policy(
    scenario: Scenario,
    namespace: str,
    roles: Iterable[str] | None = None,
    identity: str = "cert_common_names",
) -> dict[str, Any]:
    """The Zenoh ``access_control`` section for a run (identical in every process of the run).

    ``roles`` defaults to :func:`scenario_roles`; ``identity`` is how a remote is recognised:
    ``cert_common_names`` (mutual TLS) or ``usernames`` (username/password authentication). Both
    name a role in file form (``agent-3``).
    """
    if identity not in ("cert_common_names", "usernames"):
        raise AccessError(f"identity {identity!r}: expected cert_common_names or usernames")
    keys = Keys(namespace)
    roles = list(scenario_roles(scenario) if roles is None else roles)
    everything = f"{keys.root}/**"
    rules = [
        _rule("team-declarations", SHARED_MESSAGES, ("ingress", "egress"), [everything]),
        # What this process sends out (and, as a router, forwards) is checked where it arrives.
        _rule("team-egress", ("put", "liveliness_token"), ("egress",), [everything]),
    ]
    subjects = [{"id": "team", identity: [common_name(r) for r in roles]}]
    policies = [{"id": "team", "rules": ["team-declarations", "team-egress"], "subjects": ["team"]}]
    for role in roles:
        cn = common_name(role)
        rules.append(_rule(f"put-{cn}", ("put",), ("ingress",), role_puts(role, scenario, keys)))
        rules.append(_rule(f"alive-{cn}", ("liveliness_token",), ("ingress",), role_tokens(role, keys)))
        subjects.append({"id": f"role-{cn}", identity: [cn]})
        policies.append({"id": f"role-{cn}", "rules": [f"put-{cn}", f"alive-{cn}"], "subjects": [f"role-{cn}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _require_scheme(endpoints: Iterable[str], scheme: str, what: str) -> list[str]:
    out = list(endpoints)
    for e in out:
        if not e.startswith(f"{scheme}/"):
            raise AccessError(
                f"{what} endpoint {e!r}: a secure session needs {scheme}/ endpoints (e.g. {scheme}/127.0.0.1:7447)"
            )
    return out


def as_tls(endpoint: str) -> str:
    """``tcp/host:port`` -> ``tls/host:port`` (what the launcher hands its children under --secure)."""
    return "tls/" + endpoint.split("/", 1)[1] if endpoint.startswith("tcp/") else endpoint


def _existing(path: Path, hint: str) -> str:
    if not path.is_file():
        raise AccessError(f"{path}: missing; {hint}")
    return str(path.resolve())


def _base(mode: str, listen: list[str], connect: list[str]) -> dict[str, Any]:
    if mode not in ("peer", "client", "router"):
        raise AccessError(f"mode {mode!r}: expected peer, client or router")
    return {
        "mode": mode,
        "listen": {"endpoints": listen},
        "connect": {"endpoints": connect},
        "scouting": {"multicast": {"enabled": False}},
    }


def secure_config(
    role: str,
    tls_dir: Path | str,
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    policy: dict[str, Any] | None = None,
    mode: str = "peer",
) -> dict[str, Any]:
    """Session configuration (a JSON5-able dict) for ``role`` with mutual TLS on every link.

    The role's own certificate serves both ends (it listens and connects); a peer's certificate must
    chain to ``tls_dir/ca.pem`` and, when connecting, name the address dialled in its subjectAltName.
    ``policy`` (from :func:`access_policy`) is enforced on what this session receives; a client of a
    router needs none. Peer mode listens on ``tls/127.0.0.1:0`` unless ``listen`` says otherwise.
    """
    d = Path(tls_dir)
    pair = role_pair(d, role)
    hint = f"make it with: formation certs --out {d} --roles {role}"
    listen = _require_scheme(listen, "tls", "listen") or (["tls/127.0.0.1:0"] if mode == "peer" else [])
    cfg = _base(mode, listen, _require_scheme(connect, "tls", "connect"))
    key, cert = _existing(pair.key, hint), _existing(pair.cert, hint)
    cfg["transport"] = {
        "link": {
            "tls": {
                "root_ca_certificate": _existing(
                    d / CA_CERT, f"make the CA with: formation certs --out {d} --roles {role}"
                ),
                "enable_mtls": True,
                "verify_name_on_connect": True,
                "listen_private_key": key,
                "listen_certificate": cert,
                "connect_private_key": key,
                "connect_certificate": cert,
            }
        }
    }
    if policy is not None:
        cfg["access_control"] = policy
    return cfg


def usrpwd_config(
    role: str,
    cred_dir: Path | str,
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    policy: dict[str, Any] | None = None,
    mode: str = "client",
) -> dict[str, Any]:
    """Username/password authentication (where certificates are impossible): router topology only.

    The hub (``mode="router"``, normally the launcher) holds the users file and the policy (built with
    ``identity="usernames"``) and enforces it for every client; each other process is a
    ``mode="client"`` session that knows only its own password. Links are plain TCP: authenticated
    (challenge-response; the password is not sent) but not encrypted.
    """
    d = Path(cred_dir)
    if mode == "peer":
        raise AccessError("username/password needs the router topology (mode router for the hub, client for the rest)")
    cn = common_name(role)
    pwd_file = Path(
        _existing(password_path(d, role), f"make it with: formation certs --out {d} --usrpwd --roles {role}")
    )
    auth: dict[str, Any] = {"user": cn, "password": pwd_file.read_text(encoding="utf-8").strip()}
    if mode == "router":
        auth["dictionary_file"] = _existing(d / USERS_FILE, f"make it with: formation certs --out {d} --usrpwd")
        if not listen:
            raise AccessError("the router needs a listen endpoint (e.g. tcp/127.0.0.1:7447)")
    cfg = _base(mode, _require_scheme(listen, "tcp", "listen"), _require_scheme(connect, "tcp", "connect"))
    cfg["transport"] = {"auth": {"usrpwd": auth}}
    if policy is not None:
        cfg["access_control"] = policy
    return cfg


def zenoh_config(cfg: dict[str, Any]):
    """A ``zenoh.Config`` from a dict of :func:`secure_config` or :func:`usrpwd_config`."""
    import zenoh

    return zenoh.Config.from_json5(json.dumps(cfg))


def write_config(path: Path, cfg: dict[str, Any]) -> Path:
    """Write ``cfg`` as a JSON5 file for ``--zenoh-config`` (mode 0600: it may hold a password)."""
    write_private(Path(path), (json.dumps(cfg, indent=2) + "\n").encode())
    return Path(path)


def role_configs(
    scenario: Scenario,
    namespace: str,
    tls_dir: Path | str,
    endpoint: str,
    topology: str = "peer",
    hub: str = "plant",
    hub_listen: str | None = None,
    bridged: Iterable[int] = (),
    groups: Iterable[Iterable[int]] | None = None,
) -> dict[str, dict[str, Any]]:
    """A ``--zenoh-config`` per role of a run (role -> config dict), for processes started by hand.

    ``peer``: ``hub`` listens on ``hub_listen`` (default ``endpoint``), every other role connects to
    ``endpoint`` and listens on ``tls/127.0.0.1:0``; every role carries the policy. ``router``: a
    ``router`` session listens on ``hub_listen`` (default ``endpoint``) and carries the policy alone;
    every role is a client of it (no address of theirs needs to be in a certificate). ``usrpwd``: the
    router topology with username/password instead of certificates (``endpoint`` is ``tcp/``;
    ``tls_dir`` holds the passwords and the users file of :func:`formation.net.certs.make_users`).
    ``groups``: followers hosted per agent process (:func:`scenario_roles`).
    """
    roles = scenario_roles(scenario, bridged, groups)
    policy = access_policy(scenario, namespace, roles)
    listen = hub_listen or endpoint
    if topology == "peer":
        if hub not in roles:
            raise AccessError(f"--hub {hub}: not a role of this run ({', '.join(roles)})")
        return {
            role: secure_config(
                role, tls_dir, [listen] if role == hub else [], [] if role == hub else [endpoint], policy
            )
            for role in roles
        }
    if topology == "router":
        out = {"router": secure_config("router", tls_dir, [listen], [], policy, mode="router")}
        out.update({role: secure_config(role, tls_dir, [], [endpoint], None, mode="client") for role in roles})
        return out
    if topology == "usrpwd":
        policy = access_policy(scenario, namespace, roles, identity="usernames")
        out = {"router": usrpwd_config("router", tls_dir, [listen], [], policy, mode="router")}
        out.update({role: usrpwd_config(role, tls_dir, [], [endpoint]) for role in roles})
        return out
    raise AccessError(f"topology {topology!r}: expected peer, router or usrpwd")
