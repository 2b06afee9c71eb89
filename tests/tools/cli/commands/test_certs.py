"""``formation certs --agents-per-process N``: the hosting processes' certificates and configurations,
named as ``formation run --agents-per-process N`` names the roles; a bad N is one line."""

from __future__ import annotations

import json

from formation.tools.cli import main as cli


def test_certificates_and_configs_for_hosting_processes(capsys, tmp_path):
    out = tmp_path / "certs"
    argv = ["certs", "--out", str(out), "--scenario", "paper-100hz", "--agents-per-process", "2"]
    rc = cli.main([*argv, "--configs", "router", "--namespace", "lab", "--endpoint", "tls/127.0.0.1:7447"])
    assert rc == 0, capsys.readouterr()
    # five followers, two per process: agents/1-2, agents/3-4 and agent/5 alone
    names = {p.name for p in out.iterdir()}
    assert {"agents-1..2.pem", "agents-3..4.pem", "agent-5.pem"} <= names
    assert "agent-1.pem" not in names
    configs = {p.name for p in (out / "zenoh").iterdir()}
    assert {"agents-1..2.json5", "agents-3..4.json5", "agent-5.json5", "router.json5"} <= configs
    policy = json.dumps(json.loads((out / "zenoh" / "router.json5").read_text())["access_control"])
    assert "agents-1..2" in policy and "robot/4/cmd" in policy


def test_a_bad_agents_per_process_is_one_line(capsys, tmp_path):
    rc = cli.main(["certs", "--out", str(tmp_path / "c"), "--scenario", "paper-100hz", "--agents-per-process", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and err == "formation certs: --agents-per-process 0: must be at least 1\n"
    assert not (tmp_path / "c").exists()
