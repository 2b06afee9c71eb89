"""formation certs: the CA and role certificates have what mutual TLS needs, and nothing leaks."""

from __future__ import annotations

import argparse
import ipaddress
import stat

import pytest

x509 = pytest.importorskip("cryptography.x509")
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID  # noqa: E402

from formation.net.certs import CertError, common_name, make_certs, make_users  # noqa: E402
from formation.tools.cli.commands import certs as certs_cmd  # noqa: E402


def _load(path):
    return x509.load_pem_x509_certificate(path.read_bytes())


def _run_cli(argv: list[str]) -> int:
    """``formation certs ...`` through the command's own parser (its module's register()) and the
    CLI's one place that turns failures into exit codes."""
    from formation.tools.cli.main import run_command

    p = argparse.ArgumentParser(prog="formation")
    handlers = certs_cmd.register(p.add_subparsers(dest="command"))
    args = p.parse_args(argv)
    args._commands = handlers
    return run_command(args)


def test_role_certificates_are_v3_with_cn_eku_san_and_chain(tmp_path):
    d = tmp_path / "certs"
    make_certs(d, ["agent/3", "plant/3-4", "launcher"], hosts=("robot3.lab", "10.0.0.7"))
    ca = _load(d / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for role, cn in (("agent/3", "agent-3"), ("plant/3-4", "plant-3-4"), ("launcher", "launcher")):
        assert common_name(role) == cn
        cert = _load(d / f"{cn}.pem")
        assert cert.version == x509.Version.v3
        assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == cn
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        eku = set(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
        assert {ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH} <= eku
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "robot3.lab"}
        assert set(san.get_values_for_type(x509.IPAddress)) == {
            ipaddress.ip_address("127.0.0.1"),
            ipaddress.ip_address("10.0.0.7"),
        }
        cert.verify_directly_issued_by(ca)  # raises if the CA did not sign it


def test_files_are_0600_and_the_directory_0700(tmp_path):
    d = tmp_path / "certs"
    make_certs(d, ["agent/1", "monitor"])
    make_users(d, ["agent/1", "monitor"])
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    files = sorted(p.name for p in d.iterdir())
    assert files == sorted(
        ["ca.pem", "ca.key", "agent-1.pem", "agent-1.key", "agent-1.pwd", "monitor.pem", "monitor.key"]
        + ["monitor.pwd", "users.txt"]
    )
    for p in d.iterdir():
        assert stat.S_IMODE(p.stat().st_mode) == 0o600, p.name
    users = dict(line.split(":", 1) for line in (d / "users.txt").read_text().splitlines())
    assert users["agent-1"] == (d / "agent-1.pwd").read_text().strip()
    assert users["agent-1"] != users["monitor"]


def test_an_existing_ca_is_kept_unless_overwrite(tmp_path):
    d = tmp_path / "certs"
    make_certs(d, ["agent/1"])
    serial = _load(d / "ca.pem").serial_number
    with pytest.raises(CertError, match="ca.pem: a CA exists"):
        make_certs(d, ["agent/2"])
    assert _load(d / "ca.pem").serial_number == serial
    make_certs(d, ["agent/2"], reuse_ca=True)  # a role added later, same CA
    _load(d / "agent-2.pem").verify_directly_issued_by(_load(d / "ca.pem"))
    assert _load(d / "ca.pem").serial_number == serial
    make_certs(d, ["agent/2"], overwrite=True)
    assert _load(d / "ca.pem").serial_number != serial


def test_a_hosting_process_gets_one_certificate_named_by_its_runs_of_ids(tmp_path):
    assert common_name("agents/1-2-3-4-5") == "agents-1..5"
    assert common_name("agents/1-2-7") == "agents-1..2-7"
    assert common_name("agents/4-9") == "agents-4-9"
    # the default grouping of a large team (20 consecutive followers per process) fits in 64 characters
    assert common_name("agents/" + "-".join(map(str, range(101, 121)))) == "agents-101..120"
    with pytest.raises(CertError, match="longer than 64 characters; host fewer agents per process"):
        common_name("agents/" + "-".join(map(str, range(1, 60, 2))))
    d = tmp_path / "certs"
    make_certs(d, ["agents/1-2-3-4-5"])
    cert = _load(d / "agents-1..5.pem")
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "agents-1..5"
    cert.verify_directly_issued_by(_load(d / "ca.pem"))


@pytest.mark.parametrize(
    "role", ["agent", "agent/x", "bogus", "plant/", "agent/3/extra", "monitor ", "agents/3", "agents/1-", "agents/"]
)
def test_a_bad_role_is_refused_before_anything_is_written(tmp_path, role):
    d = tmp_path / "certs"
    with pytest.raises(CertError, match="role"):
        make_certs(d, ["agent/1", role])
    assert not d.exists()


def test_cli_errors_are_one_line_and_keys_are_never_printed(tmp_path, capsys):
    d = tmp_path / "certs"
    assert _run_cli(["certs", "--out", str(d), "--scenario", "paper", "--usrpwd"]) == 0
    out = capsys.readouterr()
    assert sorted(p.name for p in d.glob("*.pem")) == sorted(
        ["ca.pem", "plant.pem", "leader.pem", "monitor.pem", "launcher.pem", *(f"agent-{i}.pem" for i in range(1, 6))]
    )
    secrets = [(d / "agent-3.key").read_text(), (d / "agent-3.pwd").read_text().strip()]
    for text in (out.out, out.err):
        assert "PRIVATE KEY" not in text and not any(s in text for s in secrets)

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    cases = [
        (["--out", str(tmp_path / "n"), "--roles", "agent/3,bogus"], "role 'bogus'"),
        (["--out", str(blocker / "sub"), "--roles", "agent/3"], "cannot create the certificate directory"),
        (["--out", str(d), "--roles", "agent/3"], "a CA exists"),
        (["--out", str(tmp_path / "n"), "--roles", "plant", "--host", "bad host"], "--host 'bad host'"),
        (["--out", str(tmp_path / "n"), "--scenario", "paper", "--bridge", "3,9"], "--bridge 9"),
    ]
    open_dir = tmp_path / "open"
    open_dir.mkdir(mode=0o755)
    open_dir.chmod(0o755)
    cases.append((["--out", str(open_dir), "--roles", "plant"], "open to group or others"))
    for argv, message in cases:
        assert _run_cli(["certs", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("formation certs: ") and message in err and "\n" not in err, err
    assert not (tmp_path / "n").exists()


def test_cli_writes_a_private_zenoh_config_per_role(tmp_path, capsys):
    import json

    d = tmp_path / "certs"
    argv = ["certs", "--out", str(d), "--scenario", "paper", "--configs", "router", "--namespace", "lab"]
    assert _run_cli([*argv, "--endpoint", "tls/hub.lab:7447", "--host", "hub.lab"]) == 0
    capsys.readouterr()
    files = sorted(p.name for p in (d / "zenoh").iterdir())
    assert files == sorted(
        ["router.json5", "plant.json5", "leader.json5", "monitor.json5", "launcher.json5"]
        + [f"agent-{i}.json5" for i in range(1, 6)]
    )
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in (d / "zenoh").iterdir())
    router = json.loads((d / "zenoh" / "router.json5").read_text())
    agent = json.loads((d / "zenoh" / "agent-3.json5").read_text())
    assert router["mode"] == "router" and router["access_control"]["default_permission"] == "deny"
    assert agent["mode"] == "client" and agent["connect"]["endpoints"] == ["tls/hub.lab:7447"]
    assert agent["transport"]["link"]["tls"]["connect_certificate"] == str((d / "agent-3.pem").resolve())
    assert _run_cli(["certs", "--out", str(tmp_path / "n"), "--scenario", "paper", "--configs", "peer"]) == 2
    assert "--configs peer needs --scenario, --namespace and --endpoint" in capsys.readouterr().err
    assert not (tmp_path / "n").exists()
