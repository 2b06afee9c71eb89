"""``formation run --secure``: mutual TLS on every link and the run's access policy.

A secure lockstep run is bit-identical to a plain one. A peer without a certificate (plain TCP, or
TLS without a client certificate) cannot connect; a peer holding agent 2's certificate from the
run's own DIR/tls sends every forgery of the threat model: the transport drops those its role may
not put (none reaches a receiver's counters), the receivers refuse the implausible ones it may put
on agent 2's own keys, and the trajectory is bit-identical to a clean lockstep run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import zenoh

from formation import scenario as scenario_mod
from formation.errors import BadInput
from formation.net.access import secure_config, zenoh_config
from formation.net.bus import make_config
from formation.simulation import simulate
from formation.tools.launcher.launcher import Launcher
from tests.procs import Reaper, free_port, fresh_namespace, processes_of, read_json

from .rogue import FUTURE_TICKS, Rogue
from .test_rogue import refusals

pytestmark = pytest.mark.network

FAST_RETRY = {"period_init_ms": 100, "period_max_ms": 200, "period_increase_factor": 1.0}


@pytest.fixture
def reaper():
    r = Reaper()
    try:
        yield r
    finally:
        r.cleanup()


def _scenario():
    return scenario_mod.load("paper-100hz").with_overrides(duration_s=2.0, seed=5)


def _run(launcher: Launcher) -> int:
    try:
        return launcher.run()
    finally:
        for c in launcher.children:
            if c.proc is not None and c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait(5)


def _ground_truth(out: Path) -> tuple[np.ndarray, np.ndarray]:
    with np.load(out / "ground_truth.npz") as gt:
        return gt["states"], gt["time"]


def test_a_secure_lockstep_run_equals_a_plain_one_bit_for_bit(tmp_path, reaper, capsys):
    s = _scenario()
    outs = {}
    for secure in (False, True):
        ns = fresh_namespace("secure" if secure else "plain")
        reaper.track_namespace(ns)
        out = outs[secure] = tmp_path / ("secure" if secure else "plain")
        launcher = Launcher(s, out, "lockstep", namespace=ns, echo=False, secure=secure)
        assert _run(launcher) == 0, launcher.failure
        assert not processes_of(ns)
    printed = capsys.readouterr().out
    assert printed.count("[run] bus: loopback only (127.0.0.1), no authentication") == 1
    assert printed.count(f"[run] bus: mutual TLS + access control, certificates in {outs[True] / 'tls'}") == 1
    plain, secure = _ground_truth(outs[False]), _ground_truth(outs[True])
    assert np.array_equal(plain[0], secure[0]) and np.array_equal(plain[1], secure[1])
    for f in (outs[True] / "diag").glob("*.json"):
        assert read_json(f)["rejected"] == {}, f.name
    # every child ran with its own certificate over TLS, connecting to the launcher
    for c in launcher.children:
        cfg = _child_config(c.argv)
        assert cfg["connect"]["endpoints"] == [f"tls/127.0.0.1:{launcher.port}"], c.role
        assert cfg["transport"]["link"]["tls"]["connect_certificate"].endswith(f"/{c.name}.pem"), c.role
    assert not reaper.survivors()


def _child_config(argv: list[str]) -> dict:
    return json.loads(Path(argv[argv.index("--zenoh-config") + 1]).read_text())


@pytest.mark.parametrize("topology", ["mesh", "router"])
def test_a_secure_run_with_five_agents_per_process_equals_simulate(tmp_path, reaper, topology):
    """One process hosts the five followers (role agents/1-2-3-4-5, certificate agents-1..5); through
    the mesh, or clients of the launcher's router, the lockstep run is simulate's trajectory."""
    s = _scenario()
    ns = fresh_namespace(f"secure-{topology}")
    reaper.track_namespace(ns)
    launcher = Launcher(
        s, tmp_path, "lockstep", namespace=ns, echo=False, secure=True, agents_per_process=5, topology=topology
    )
    assert [c for c in launcher.roles() if c.startswith("agent")] == ["agents/1-2-3-4-5"]
    assert _run(launcher) == 0, launcher.failure
    assert not processes_of(ns)
    ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
    states, t = _ground_truth(tmp_path)
    assert np.array_equal(states, ref.states) and np.array_equal(t, ref.t)
    assert read_json(tmp_path / "metrics.json")["run"]["exit"] == "ok"
    for f in (tmp_path / "diag").glob("*.json"):
        assert read_json(f)["rejected"] == {}, f.name
    assert {f.stem for f in (tmp_path / "diag").glob("agent-*.json")} == {f"agent-{f.id}" for f in s.followers}
    host = next(c for c in launcher.children if c.role == "agents/1-2-3-4-5")
    cfg = _child_config(host.argv)
    assert cfg["transport"]["link"]["tls"]["connect_certificate"] == str(tmp_path.resolve() / "tls/agents-1..5.pem")
    if topology == "router":  # the router alone holds the policy; its clients none
        assert cfg["mode"] == "client" and "access_control" not in cfg
    else:
        subjects = {x["id"]: x["cert_common_names"] for x in cfg["access_control"]["subjects"]}
        assert subjects["role-agents-1..5"] == ["agents-1..5"] and "role-agent-1" not in subjects
    assert not reaper.survivors()


def _uncertified_configs(port: int, tls_dir: Path) -> dict[str, zenoh.Config]:
    """A peer over plain TCP, and one over TLS that trusts the CA but has no certificate of its own."""
    plain = make_config(["tcp/127.0.0.1:0"], [f"tcp/127.0.0.1:{port}"])
    no_cert = {
        "mode": "peer",
        "listen": {"endpoints": []},
        "connect": {"endpoints": [f"tls/127.0.0.1:{port}"], "retry": FAST_RETRY},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tls": {"root_ca_certificate": str(tls_dir / "ca.pem")}}},
    }
    plain.insert_json5("connect/retry", json.dumps(FAST_RETRY))
    return {"plain tcp": plain, "tls without a certificate": zenoh.Config.from_json5(json.dumps(no_cert))}


def test_rogue_peers_without_and_with_another_roles_certificate_change_nothing(tmp_path, reaper):
    s = _scenario()
    ns = fresh_namespace("secure-rogue")
    reaper.track_namespace(ns)
    rogue_port = free_port()
    launcher = Launcher(s, tmp_path, "lockstep", namespace=ns, echo=False, secure=True)
    rogues: dict[str, Rogue] = {}
    make_launcher_config = launcher.secure.launcher_config

    def with_rogues(port: int):
        """Once the launcher made DIR/tls, and before any child starts: the rogues join (every child
        also dials the one with agent 2's certificate, so it links to all of them)."""
        config = make_launcher_config(port)
        tls_dir = launcher.secure.tls_dir
        for role in launcher.roles():
            path = launcher.secure.config_path(role)
            cfg = json.loads(path.read_text())
            cfg["connect"]["endpoints"].append(f"tls/127.0.0.1:{rogue_port}")
            path.write_text(json.dumps(cfg))
        for name, cfg in _uncertified_configs(port, tls_dir).items():
            rogues[name] = Rogue(cfg, ns, s, "lockstep").start()
        agent2 = secure_config("agent/2", tls_dir, [f"tls/127.0.0.1:{rogue_port}"], [f"tls/127.0.0.1:{port}"])
        rogue = rogues["agent 2's certificate"] = Rogue(zenoh_config(agent2), ns, s, "lockstep")

        def on_agent_2s_own_keys():  # what the policy lets agent 2 put: only the receivers can refuse it
            tick = max(0, rogue.newest_step // rogue.control_steps * rogue.control_steps)
            future = tick + FUTURE_TICKS * rogue.control_steps
            z = [0.0, 0.0]
            share = {"robot": 2, "step": tick, "t_s": tick / 1000, "z": [5.0, 5.0], "vel": z, "u": z, "S": z}
            cmd = {"robot": 2, "step": future, "t_s": future / 1000, "mode": "torque", "tau": [1.0, 1.0]}
            return [
                (
                    "share of robot 2 claiming agent/3",
                    "robot/2/share",
                    "share",
                    "agent/3",
                    {**share, "rho": z, "hops": 0},
                ),
                ("cmd of robot 2 from the future", "robot/2/cmd", "cmd", "agent/2", cmd),
            ]

        rogue.extra(on_agent_2s_own_keys)
        rogue.start()
        return config

    launcher.secure.launcher_config = with_rogues
    try:
        rc = _run(launcher)
    finally:
        for r in rogues.values():
            r.close()
    assert rc == 0, launcher.failure
    assert not processes_of(ns)
    for name, r in rogues.items():
        assert not r.errors, (name, r.errors)
    team = {"plant", "leader", *(f"agent/{f.id}" for f in s.followers)}
    for name in ("plain tcp", "tls without a certificate"):
        assert rogues[name].heard == set() and rogues[name].newest_step == -1, f"{name} got through"
    certified = rogues["agent 2's certificate"]
    assert team <= certified.heard, f"agent 2's certificate had no link to {sorted(team - certified.heard)}"
    assert certified.sent_during_run >= 9 * 10, certified.sent
    # the bit-identity: a clean lockstep run of this scenario is simulate's trajectory
    ref = simulate(scenario_mod.load(tmp_path / "scenario.toml"))
    states, t = _ground_truth(tmp_path)
    assert np.array_equal(states, ref.states) and np.array_equal(t, ref.t)
    # the transport dropped every forgery off agent 2's keys; the receivers refused the rest
    hears_2 = {f"agent-{f.id}" for f in s.followers if 2 in f.hears}
    want = {"plant": {"agent/2": {"future_step"}}, "leader": {}, "monitor": {"agent/3": {"wrong_sender"}}}
    want["monitor"]["agent/2"] = {"future_step"}
    for f in s.followers:
        want[f"agent-{f.id}"] = {"agent/3": {"wrong_sender"}} if f"agent-{f.id}" in hears_2 else {}
    got = refusals(tmp_path, s)
    assert {name: {k: set(v) for k, v in c.items()} for name, c in got.items()} == want, got
    assert not reaper.survivors()


def test_secure_options_that_cannot_work_are_one_line_errors(tmp_path):
    s = _scenario()
    with pytest.raises(BadInput, match="--secure with --bridge"):
        Launcher(s, tmp_path / "a", "wall", bridged=(3,), secure=True)
    launcher = Launcher(s, tmp_path / "b", "lockstep", tls_dir=tmp_path / "nothing-here", echo=False)
    with pytest.raises(BadInput, match=r"--tls-dir .*nothing-here: no ca\.pem"):
        launcher.run()
    assert not launcher.children or all(c.proc is None for c in launcher.children)
