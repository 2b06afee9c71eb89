"""Authenticated links and per-role access control, with real Zenoh sessions on 127.0.0.1.

The topology is the launcher's: the launcher listens on a known port, every other process connects
to it and listens itself (tls/127.0.0.1:0), so gossip builds a full mesh of direct links and every
receiver enforces the policy on its own ingress.
"""

from __future__ import annotations

import threading
import time
import uuid
from contextlib import ExitStack

import pytest

pytest.importorskip("cryptography")
import zenoh  # noqa: E402

from formation.net.access import (  # noqa: E402
    AccessError,
    access_policy,
    as_tls,
    role_configs,
    role_puts,
    role_tokens,
    scenario_roles,
    secure_config,
    usrpwd_config,
    zenoh_config,
)
from formation.net.bus import Keys  # noqa: E402
from formation.net.certs import make_certs, make_users  # noqa: E402
from tests.procs import free_port  # noqa: E402

pytestmark = pytest.mark.network

GROUPS = [(1, 2), (3,), (4, 5)]  # agents/1-2, agent/3, agents/4-5


@pytest.fixture(scope="module")
def tls_dir(tmp_path_factory, paper):
    d = tmp_path_factory.mktemp("tls") / "certs"
    make_certs(d, scenario_roles(paper) + ["plant/3-4", "router", *scenario_roles(paper, groups=GROUPS)[2:4]])
    make_users(d, scenario_roles(paper))
    return d


@pytest.fixture
def ns() -> str:
    return f"acl-{uuid.uuid4().hex[:8]}"


class Received:
    """Payloads delivered to a subscriber, with a wait for the expected ones."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self._cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cond:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            self._cond.notify_all()

    def payloads(self) -> set[bytes]:
        with self._cond:
            return {p for _, p in self.items}

    def wait(self, want: set[bytes], timeout_s: float = 10.0) -> set[bytes]:
        """Wait until every payload of ``want`` arrived, then a grace for stragglers; returns all."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not want <= {p for _, p in self.items} and time.monotonic() < deadline:
                self._cond.wait(0.05)
        time.sleep(0.3)  # anything forged would have travelled the same links in this time
        return self.payloads()


def _until(pred, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def _peers(s: zenoh.Session) -> set[str]:
    return {str(z) for z in s.info.peers_zid()}


def _mesh(
    stack: ExitStack, tls_dir, paper, ns: str, port: int, roles: list[str], policy: dict | None = None
) -> dict[str, zenoh.Session]:
    """The launcher listening on ``port``, the other roles connecting to it and listening themselves;
    every session carries ``policy`` (default: the run of one process per role)."""
    policy = policy or access_policy(paper, ns)
    cfg = secure_config("launcher", tls_dir, [f"tls/127.0.0.1:{port}"], [], policy)
    sessions = {"launcher": stack.enter_context(zenoh.open(zenoh_config(cfg)))}
    for role in roles:
        cfg = secure_config(role, tls_dir, [], [as_tls(f"tcp/127.0.0.1:{port}")], policy)
        sessions[role] = stack.enter_context(zenoh.open(zenoh_config(cfg)))
    n = len(sessions) - 1
    assert _until(lambda: all(len(_peers(s)) >= n for s in sessions.values())), "the mesh did not form"
    return sessions


def test_each_role_may_put_only_its_own_keys(paper):
    k = Keys("t")
    assert role_puts("agent/3", paper, k) == [k.cmd(3), k.share(3), k.diag("agent/3")]
    assert role_puts("leader", paper, k) == [k.cmd(6), k.share(6), k.diag("leader")]
    assert role_puts("plant", paper, k) == [*(k.sensor(r) for r in range(1, 7)), k.clock, k.diag("plant")]
    assert role_puts("plant/3-4", paper, k) == [k.sensor(3), k.sensor(4), k.diag("plant/3-4")]
    assert role_puts("monitor", paper, k) == [k.diag("monitor")]
    assert role_puts("launcher", paper, k) == [k.start, k.stop, k.diag("launcher")]
    assert scenario_roles(paper, bridged=(3, 4))[:2] == ["plant/1-2-5-6", "plant/3-4"]
    with pytest.raises(AccessError, match="robot 6 is not a follower"):
        role_puts("agent/6", paper, k)
    with pytest.raises(AccessError, match="robot 6 is not a follower"):
        role_puts("agents/5-6", paper, k)
    with pytest.raises(AccessError, match="robot 7 is not in"):
        access_policy(paper, "t", roles=["plant/3-7"])
    policy = access_policy(paper, "t")
    assert policy["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in policy["subjects"]}
    assert subjects["role-agent-3"] == ["agent-3"]


def test_an_agent_cannot_command_another_robot_and_only_the_launcher_starts(tls_dir, paper, ns):
    k = Keys(ns)
    with ExitStack() as stack:
        s = _mesh(stack, tls_dir, paper, ns, free_port(), ["plant", "agent/3", "agent/2"])
        at_plant, at_launcher = Received(), Received()
        for key in (f"{k.root}/robot/*/cmd", f"{k.root}/robot/*/share", k.start):
            stack.enter_context(s["plant"].declare_subscriber(key, at_plant))
        stack.enter_context(s["launcher"].declare_subscriber(f"{k.root}/robot/*/cmd", at_launcher))
        time.sleep(0.5)  # subscriptions reach every peer
        s["agent/2"].put(k.cmd(3), b"agent-2 commands robot 3")
        s["agent/2"].put(k.share(3), b"agent-2 shares as robot 3")
        s["agent/2"].put(k.cmd(2), b"agent-2 commands robot 2")
        s["agent/2"].put(k.cmd(1), b"agent-2 commands robot 1")
        s["agent/3"].put(k.cmd(3), b"agent-3 commands robot 3")
        s["agent/3"].put(k.cmd(2), b"agent-3 commands robot 2")
        s["agent/3"].put(k.start, b"agent-3 starts the run")
        s["plant"].put(k.cmd(3), b"plant commands robot 3")
        s["launcher"].put(k.start, b"launcher starts the run")
        want = {b"agent-2 commands robot 2", b"agent-3 commands robot 3", b"launcher starts the run"}
        # the plant's own put reaches its own subscriber locally (no link, no check): it is checked
        # at the launcher below
        got = at_plant.wait(want) - {b"plant commands robot 3"}
        assert got == want
        # the launcher receives on the links the others opened to it: the same rules hold there
        assert at_launcher.wait({b"agent-2 commands robot 2", b"agent-3 commands robot 3"}) == {
            b"agent-2 commands robot 2",
            b"agent-3 commands robot 3",
        }


def test_a_hosting_process_may_put_what_its_agents_may_and_nothing_else(paper):
    k = Keys("t")
    assert scenario_roles(paper, groups=GROUPS) == [
        "plant", "leader", "agents/1-2", "agent/3", "agents/4-5", "monitor", "launcher"
    ]  # fmt: skip
    agent_1, agent_2 = role_puts("agent/1", paper, k), role_puts("agent/2", paper, k)
    assert role_puts("agents/1-2", paper, k) == [*agent_1, *agent_2, k.diag("agents/1-2")]
    assert role_tokens("agents/1-2", k) == [k.alive("agents/1-2"), k.alive("agent/1"), k.alive("agent/2")]
    assert role_tokens("agent/3", k) == [k.alive("agent/3")]
    policy = access_policy(paper, "t", scenario_roles(paper, groups=GROUPS))
    subjects = {s["id"]: s["cert_common_names"] for s in policy["subjects"]}
    assert subjects["role-agents-1..2"] == ["agents-1..2"] and "role-agent-1" not in subjects
    assert "agent-1" not in subjects["team"] and "agents-1..2" in subjects["team"]
    puts = {r["id"]: r["key_exprs"] for r in policy["rules"]}
    assert puts["put-agents-1..2"] == role_puts("agents/1-2", paper, Keys("t"))
    for bad in ([(1, 2), (3,)], [(1, 2), (2, 3), (4, 5)], [(1, 2), (3, 4, 5, 6)], [(1, 2, 3, 4, 5), ()]):
        with pytest.raises(AccessError, match="must be in exactly one"):
            scenario_roles(paper, groups=bad)


def test_a_host_of_agents_1_and_2_cannot_command_robot_3_nor_claim_its_token(tls_dir, paper, ns):
    """The launcher's layout with groups: a certificate of one agent of a grouped run (agent/1, issued
    by the same CA) is not a role of the run at all; the host agents/1-2 commands robots 1 and 2 only."""
    k = Keys(ns)
    policy = access_policy(paper, ns, scenario_roles(paper, groups=GROUPS))
    with ExitStack() as stack:
        s = _mesh(stack, tls_dir, paper, ns, free_port(), ["plant", "agents/1-2", "agent/3", "agent/1"], policy)
        got = Received()
        for key in (f"{k.root}/robot/*/cmd", f"{k.root}/robot/*/share", f"{k.root}/diag/**"):
            stack.enter_context(s["plant"].declare_subscriber(key, got))
        host = s["agents/1-2"]
        for forged in ("agent/3", "leader"):
            stack.enter_context(host.liveliness().declare_token(k.alive(forged)))
        for own in ("agents/1-2", "agent/1", "agent/2"):
            stack.enter_context(host.liveliness().declare_token(k.alive(own)))
        time.sleep(0.5)
        host.put(k.cmd(3), b"host commands robot 3")
        host.put(k.share(3), b"host shares as robot 3")
        host.put(k.diag("agent/3"), b"host writes agent 3's diagnostics")
        host.put(k.cmd(1), b"host commands robot 1")
        host.put(k.share(2), b"host shares as robot 2")
        host.put(k.diag("agent/2"), b"host writes agent 2's diagnostics")
        s["agent/1"].put(k.cmd(1), b"agent-1 (not in this run) commands robot 1")
        s["agent/1"].put(k.cmd(2), b"agent-1 (not in this run) commands robot 2")
        s["agent/3"].put(k.cmd(3), b"agent-3 commands robot 3")
        want = {b"host commands robot 1", b"host shares as robot 2", b"host writes agent 2's diagnostics"}
        want.add(b"agent-3 commands robot 3")
        assert got.wait(want) == want
        alive: set[str] = set()
        stack.enter_context(
            s["plant"]
            .liveliness()
            .declare_subscriber(k.alive_all, lambda smp: alive.add(k.role_of(str(smp.key_expr))), history=True)
        )
        assert _until(lambda: {"agents/1-2", "agent/1", "agent/2"} <= alive)
        time.sleep(0.3)
        assert alive == {"agents/1-2", "agent/1", "agent/2"}


def test_through_the_launchers_router_a_host_cannot_command_another_robot(tls_dir, paper, ns):
    """formation run --secure --topology router: the launcher's session is the router and holds the
    policy alone; the host and the plant are its clients with no policy of their own."""
    k = Keys(ns)
    port = free_port()
    policy = access_policy(paper, ns, scenario_roles(paper, groups=GROUPS))
    endpoint = [f"tls/127.0.0.1:{port}"]
    with ExitStack() as stack:
        launcher = stack.enter_context(
            zenoh.open(zenoh_config(secure_config("launcher", tls_dir, endpoint, [], policy, mode="router")))
        )
        s = {
            r: stack.enter_context(zenoh.open(zenoh_config(secure_config(r, tls_dir, [], endpoint, mode="client"))))
            for r in ("plant", "agents/1-2", "agent/1")
        }
        got, at_launcher = Received(), Received()
        stack.enter_context(s["plant"].declare_subscriber(f"{k.root}/robot/*/cmd", got))
        stack.enter_context(s["plant"].declare_subscriber(k.start, got))
        stack.enter_context(launcher.declare_subscriber(f"{k.root}/robot/*/cmd", at_launcher))
        time.sleep(0.5)
        s["agents/1-2"].put(k.cmd(3), b"host commands robot 3")
        s["agents/1-2"].put(k.start, b"host starts the run")
        s["agents/1-2"].put(k.cmd(2), b"host commands robot 2")
        s["agent/1"].put(k.cmd(1), b"agent-1 (not in this run) commands robot 1")
        launcher.put(k.start, b"launcher starts the run")
        want = {b"host commands robot 2", b"launcher starts the run"}
        assert got.wait(want) == want
        assert at_launcher.wait({b"host commands robot 2"}) == {b"host commands robot 2"}


def test_liveliness_barrier_works_and_a_role_cannot_claim_another_token(tls_dir, paper, ns):
    k = Keys(ns)
    with ExitStack() as stack:
        s = _mesh(stack, tls_dir, paper, ns, free_port(), ["agent/2", "monitor"])
        stack.enter_context(s["agent/2"].liveliness().declare_token(k.alive("agent/2")))
        stack.enter_context(s["agent/2"].liveliness().declare_token(k.alive("leader")))  # forged
        stack.enter_context(s["monitor"].liveliness().declare_token(k.alive("monitor")))
        time.sleep(0.5)
        alive: set[str] = set()
        # declared after the tokens: the history path of the start barrier
        stack.enter_context(
            s["launcher"]
            .liveliness()
            .declare_subscriber(k.alive_all, lambda smp: alive.add(k.role_of(str(smp.key_expr))), history=True)
        )
        assert _until(lambda: {"agent/2", "monitor"} <= alive)
        time.sleep(0.3)
        assert alive == {"agent/2", "monitor"}


def test_a_peer_without_a_valid_certificate_cannot_connect(tls_dir, paper, ns, tmp_path):
    k = Keys(ns)
    port = free_port()
    policy = access_policy(paper, ns)
    foreign = tmp_path / "foreign"
    make_certs(foreign, ["agent/3"])  # right CN, wrong CA
    intruders = {}
    plain = zenoh_config(
        {
            "mode": "peer",
            "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
            "scouting": {"multicast": {"enabled": False}},
        }
    )
    no_cert = secure_config("agent/3", tls_dir, [], [f"tls/127.0.0.1:{port}"])
    tls = no_cert["transport"]["link"]["tls"]
    tls["enable_mtls"] = False
    for field in ("connect_private_key", "connect_certificate", "listen_private_key", "listen_certificate"):
        del tls[field]
    no_cert["listen"]["endpoints"] = []
    wrong_ca = secure_config("agent/3", foreign, [], [f"tls/127.0.0.1:{port}"])
    wrong_ca["transport"]["link"]["tls"]["root_ca_certificate"] = str(tls_dir / "ca.pem")  # it trusts us
    with ExitStack() as stack:
        launcher = stack.enter_context(
            zenoh.open(zenoh_config(secure_config("launcher", tls_dir, [f"tls/127.0.0.1:{port}"], [], policy)))
        )
        got = Received()
        stack.enter_context(launcher.declare_subscriber(f"{k.root}/**", got))
        intruders["plain tcp"] = stack.enter_context(zenoh.open(plain))
        intruders["tls, no certificate"] = stack.enter_context(zenoh.open(zenoh_config(no_cert)))
        intruders["certificate of another CA"] = stack.enter_context(zenoh.open(zenoh_config(wrong_ca)))
        # the control: a genuine agent-3 on the same port at the same time gets through
        cfg = secure_config("agent/3", tls_dir, [], [f"tls/127.0.0.1:{port}"], policy)
        agent3 = stack.enter_context(zenoh.open(zenoh_config(cfg)))
        assert _until(lambda: str(agent3.info.zid()) in _peers(launcher))
        time.sleep(1.0)  # every intruder had time for its handshake
        linked = _peers(launcher)
        for name, session in intruders.items():
            assert str(session.info.zid()) not in linked, name
            session.put(k.cmd(3), f"intruder: {name}".encode())
        agent3.put(k.cmd(3), b"agent-3 commands robot 3")
        assert got.wait({b"agent-3 commands robot 3"}) == {b"agent-3 commands robot 3"}


def test_the_router_topology_enforces_the_policy_alone(tls_dir, paper, ns):
    """Hand-started processes (formation certs --configs router): clients of one mTLS router."""
    k = Keys(ns)
    port = free_port()
    cfgs = role_configs(paper, ns, tls_dir, f"tls/127.0.0.1:{port}", topology="router")
    assert "access_control" in cfgs["router"] and all(
        "access_control" not in c for r, c in cfgs.items() if r != "router"
    )
    peer = role_configs(paper, ns, tls_dir, f"tls/127.0.0.1:{port}", topology="peer", hub="plant")
    assert (
        peer["plant"]["listen"]["endpoints"] == [f"tls/127.0.0.1:{port}"] and not peer["plant"]["connect"]["endpoints"]
    )
    assert peer["agent/3"]["connect"]["endpoints"] == [f"tls/127.0.0.1:{port}"]
    with ExitStack() as stack:
        stack.enter_context(zenoh.open(zenoh_config(cfgs["router"])))
        s = {
            r: stack.enter_context(zenoh.open(zenoh_config(cfgs[r])))
            for r in ("plant", "agent/2", "agent/3", "launcher")
        }
        got = Received()
        for key in (f"{k.root}/robot/*/cmd", k.start):
            stack.enter_context(s["plant"].declare_subscriber(key, got))
        time.sleep(0.5)
        s["agent/2"].put(k.cmd(3), b"agent-2 commands robot 3")
        s["agent/2"].put(k.cmd(2), b"agent-2 commands robot 2")
        s["agent/3"].put(k.cmd(3), b"agent-3 commands robot 3")
        s["agent/3"].put(k.start, b"agent-3 starts the run")
        s["launcher"].put(k.start, b"launcher starts the run")
        want = {b"agent-2 commands robot 2", b"agent-3 commands robot 3", b"launcher starts the run"}
        assert got.wait(want) == want


def test_username_password_through_a_router_enforces_the_same_policy(tls_dir, paper, ns):
    k = Keys(ns)
    port = free_port()
    policy = access_policy(paper, ns, identity="usernames")
    hub = usrpwd_config("launcher", tls_dir, [f"tcp/127.0.0.1:{port}"], [], policy, mode="router")
    with ExitStack() as stack:
        stack.enter_context(zenoh.open(zenoh_config(hub)))
        s = {
            role: stack.enter_context(
                zenoh.open(zenoh_config(usrpwd_config(role, tls_dir, [], [f"tcp/127.0.0.1:{port}"])))
            )
            for role in ("plant", "agent/2", "agent/3")
        }
        wrong = usrpwd_config("agent/3", tls_dir, [], [f"tcp/127.0.0.1:{port}"])
        wrong["transport"]["auth"]["usrpwd"]["password"] = "guessed"
        wrong["connect"]["timeout_ms"] = 1000
        with pytest.raises(zenoh.ZError):  # a client that cannot reach its router fails to open
            zenoh.open(zenoh_config(wrong))
        assert all(len(list(c.info.routers_zid())) == 1 for c in s.values())
        got = Received()
        stack.enter_context(s["plant"].declare_subscriber(f"{k.root}/robot/*/cmd", got))
        time.sleep(0.5)
        s["agent/2"].put(k.cmd(3), b"agent-2 commands robot 3")
        s["agent/2"].put(k.cmd(2), b"agent-2 commands robot 2")
        s["agent/3"].put(k.cmd(3), b"agent-3 commands robot 3")
        want = {b"agent-2 commands robot 2", b"agent-3 commands robot 3"}
        assert got.wait(want) == want


def test_secure_configs_refuse_insecure_endpoints_and_missing_files(tls_dir, tmp_path):
    with pytest.raises(AccessError, match="needs tls/ endpoints"):
        secure_config("agent/3", tls_dir, [], ["tcp/127.0.0.1:7447"])
    with pytest.raises(
        AccessError, match=r"agent-1\.key: missing; make it with: formation certs --out .* --roles agent/1"
    ):
        make_certs(tmp_path / "c", ["agent/2"])
        secure_config("agent/1", tmp_path / "c", [], ["tls/127.0.0.1:7447"])
    with pytest.raises(AccessError, match="router topology"):
        usrpwd_config("agent/3", tls_dir, [], ["tcp/127.0.0.1:7447"], mode="peer")
    assert as_tls("tcp/127.0.0.1:7447") == "tls/127.0.0.1:7447"
