"""Certificates for authenticated links: one CA and one X.509 v3 certificate per role.

Each process of a run gets its own key pair and certificate whose common name is its role in file
form (``agent/3`` -> ``agent-3``, ``agents/1-2-3`` -> ``agents-1..3``: see :func:`common_name`).
Zenoh's mutual TLS checks that the peer's certificate chains to the run's CA, and the access-control
policy (:mod:`formation.net.access`) decides what each common name may put. A certificate carries
both ``serverAuth`` and ``clientAuth`` because every process both listens and connects (peer mode)
and the same pair serves both ends of a link.

Layout of a certificate directory (mode 0700; every file 0600)::

    ca.pem            the CA certificate: every process needs it (it is not secret)
    ca.key            the CA private key: only to issue more certificates; keep it off the robots
    <cn>.pem <cn>.key one pair per role, e.g. agent-3.pem, agent-3.key

Keys are ECDSA P-256 (small, fast handshakes, accepted by rustls). Private keys are written, never
printed or logged.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

from ..errors import BadInput

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
DEFAULT_DAYS = 365
DEFAULT_HOSTS = ("localhost", "127.0.0.1")
# Roles of the wire contract: plant (every robot), plant/<ids joined by -> (a bridge or a partial
# emulator), leader, agent/<id>, agents/<ids joined by -> (a process hosting several agents, see
# formation/net/agent_host.py), monitor, launcher; and router, the hub of the router topology (it
# forwards, it never speaks).
ROLE_RE = re.compile(r"^(plant(/\d+(-\d+)*)?|leader|agent/\d+|agents/\d+(-\d+)+|monitor|launcher|router)$")
CN_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")
HOST_RE = re.compile(r"^[A-Za-z0-9*]([A-Za-z0-9.-]{0,252})$")


class CertError(BadInput):
    """A bad role, host or directory: the message is one line naming it."""


def _crypto():
    """The ``cryptography`` modules, or a one-line error naming the extra that installs them."""
    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
    except ImportError as exc:  # optional dependency
        raise CertError("certificates need the 'cryptography' package: pip install 'formation-hil[secure]'") from exc
    return x509, hashes, serialization, ec, ExtendedKeyUsageOID, NameOID


def _key_usage(x509, signs_certificates: bool):
    """Key usage of an ECDSA key: signatures, and certificate/CRL signing for the CA only."""
    return x509.KeyUsage(
        digital_signature=True,
        content_commitment=False,
        key_encipherment=False,
        data_encipherment=False,
        key_agreement=False,
        key_cert_sign=signs_certificates,
        crl_sign=signs_certificates,
        encipher_only=False,
        decipher_only=False,
    )


def common_name(role: str) -> str:
    """Certificate common name of a role: ``agent/3`` -> ``agent-3``, ``plant/1-2`` -> ``plant-1-2``.

    A hosting process's runs of consecutive ids are written ``first..last`` (``agents/1-2-3-4-5`` ->
    ``agents-1..5``, ``agents/1-2-7`` -> ``agents-1..2-7``): a common name has at most 64 characters,
    and the default grouping of a large team hosts 20 consecutive followers per process.
    """
    if not ROLE_RE.match(role):
        raise CertError(
            f"role {role!r}: expected plant, plant/<ids joined by ->, leader, agent/<id>, "
            "agents/<ids joined by ->, monitor, launcher or router"
        )
    kind, _, ids = role.partition("/")
    if kind != "agents":
        return role.replace("/", "-")
    cn = "agents-" + "-".join(_runs([int(i) for i in ids.split("-")]))
    if not CN_RE.match(cn):
        raise CertError(f"role {role}: common name {cn!r} is longer than 64 characters; host fewer agents per process")
    return cn


def _runs(ids: list[int]) -> list[str]:
    """``[1, 2, 3, 7]`` -> ``["1..3", "7"]``: runs of consecutive ids, in the order given."""
    out: list[list[int]] = []
    for i in ids:
        if out and i == out[-1][-1] + 1:
            out[-1].append(i)
        else:
            out.append([i])
    return [f"{r[0]}..{r[-1]}" if len(r) > 1 else str(r[0]) for r in out]


@dataclass(frozen=True)
class RolePair:
    """Where one role's certificate and private key are (paths inside a certificate directory)."""

    role: str
    cert: Path
    key: Path


def role_pair(tls_dir: Path | str, role: str) -> RolePair:
    """The certificate and key files of ``role`` in ``tls_dir`` (they need not exist yet)."""
    cn = common_name(role)
    d = Path(tls_dir)
    return RolePair(role, d / f"{cn}.pem", d / f"{cn}.key")


def write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` with mode 0600 from the first byte (no window where it is readable)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)  # the umask may have removed bits, never added: make it exact
        os.write(fd, data)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def prepare_dir(out: Path | str) -> Path:
    """Create ``out`` with mode 0700, or accept an existing one that only its owner can enter."""
    d = Path(out)
    try:
        if d.exists():
            if not d.is_dir():
                raise CertError(f"{d}: exists and is not a directory")
            mode = stat.S_IMODE(d.stat().st_mode)
            if mode & 0o077:
                raise CertError(
                    f"{d}: directory is open to group or others (mode {mode:o}); it will hold private keys: "
                    "give a new directory or chmod 700 it"
                )
        else:
            d.mkdir(mode=0o700, parents=True)
            os.chmod(d, 0o700)
        if not os.access(d, os.W_OK | os.X_OK):
            raise CertError(f"{d}: directory is not writable")
    except OSError as exc:
        raise CertError(f"{d}: cannot create the certificate directory: {exc.strerror}") from exc
    return d


def _san(hosts: tuple[str, ...]):
    x509 = _crypto()[0]
    names = []
    for h in dict.fromkeys(hosts):  # keep order, drop duplicates
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            if not HOST_RE.match(h):
                raise CertError(f"--host {h!r}: not a DNS name or an IP address") from None
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def _key_pem(key) -> bytes:
    _, _, serialization, *_ = _crypto()
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _cert_pem(cert) -> bytes:
    _, _, serialization, *_ = _crypto()
    return cert.public_bytes(serialization.Encoding.PEM)


class Authority:
    """A certificate authority that issues the role certificates of one directory."""

    def __init__(self, cert, key):
        self.cert = cert
        self.key = key

    @classmethod
    def create(cls, name: str = "formation-hil CA", days: int = DEFAULT_DAYS) -> Authority:
        x509, hashes, _, ec, _, NameOID = _crypto()
        key = ec.generate_private_key(ec.SECP256R1())
        subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
        now = dt.datetime.now(dt.UTC)
        cert = (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(hours=1))  # tolerate a clock slightly behind
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                _key_usage(x509, signs_certificates=True),
                critical=True,
            )
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .sign(key, hashes.SHA256())
        )
        return cls(cert, key)

    @classmethod
    def load(cls, tls_dir: Path | str) -> Authority:
        x509, _, serialization, *_ = _crypto()
        d = Path(tls_dir)
        try:
            cert = x509.load_pem_x509_certificate((d / CA_CERT).read_bytes())
            key = serialization.load_pem_private_key((d / CA_KEY).read_bytes(), password=None)
        except (OSError, ValueError) as exc:
            raise CertError(f"{d}: cannot read the CA ({CA_CERT}, {CA_KEY}): {exc}") from exc
        return cls(cert, key)

    def save(self, tls_dir: Path) -> None:
        write_private(tls_dir / CA_KEY, _key_pem(self.key))
        write_private(tls_dir / CA_CERT, _cert_pem(self.cert))

    def issue(self, cn: str, hosts: tuple[str, ...] = DEFAULT_HOSTS, days: int = DEFAULT_DAYS):
        """A new key and an X.509 v3 end-entity certificate with common name ``cn``.

        ``hosts`` become the subjectAltName (DNS names and IP addresses) a connecting peer checks
        against the address it dialled. Returns ``(certificate, private key)``.
        """
        if not CN_RE.match(cn):
            raise CertError(f"common name {cn!r}: letters, digits, '.', '_' and '-' only (at most 64)")
        x509, hashes, _, ec, EKU, NameOID = _crypto()
        key = ec.generate_private_key(ec.SECP256R1())
        now = dt.datetime.now(dt.UTC)
        ca_ski = self.cert.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
        cert = (
            x509.CertificateBuilder()
            .subject_name(
                x509.Name(
                    [
                        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "formation-hil"),
                        x509.NameAttribute(NameOID.COMMON_NAME, cn),
                    ]
                )
            )
            .issuer_name(self.cert.subject)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(hours=1))
            .not_valid_after(now + dt.timedelta(days=days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                _key_usage(x509, signs_certificates=False),
                critical=True,
            )
            .add_extension(x509.ExtendedKeyUsage([EKU.SERVER_AUTH, EKU.CLIENT_AUTH]), critical=False)
            .add_extension(_san(hosts), critical=False)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), critical=False)
            .sign(self.key, hashes.SHA256())
        )
        return cert, key

    def issue_files(
        self, tls_dir: Path, cn: str, hosts: tuple[str, ...] = DEFAULT_HOSTS, days: int = DEFAULT_DAYS
    ) -> tuple[Path, Path]:
        """Issue a certificate for ``cn`` and write ``<cn>.pem`` and ``<cn>.key`` (both 0600)."""
        cert, key = self.issue(cn, hosts, days)
        cert_path, key_path = tls_dir / f"{cn}.pem", tls_dir / f"{cn}.key"
        write_private(key_path, _key_pem(key))
        write_private(cert_path, _cert_pem(cert))
        return cert_path, key_path


def make_certs(
    out: Path | str,
    roles: list[str],
    hosts: tuple[str, ...] = (),
    days: int = DEFAULT_DAYS,
    overwrite: bool = False,
    reuse_ca: bool = False,
) -> list[RolePair]:
    """Create (or reuse) the CA in ``out`` and one certificate per role; returns the role pairs.

    An existing CA is never replaced unless ``overwrite`` (replacing it invalidates every certificate
    it signed, on every host); ``reuse_ca`` signs the new role certificates with it instead.
    ``hosts`` are added to ``localhost`` and ``127.0.0.1`` in every certificate's subjectAltName.
    """
    if not roles:
        raise CertError("no roles given")
    if days <= 0:
        raise CertError(f"--days {days}: must be positive")
    cns = [common_name(r) for r in roles]  # validate every role before touching the disk
    all_hosts = (*DEFAULT_HOSTS, *hosts)
    _san(all_hosts)  # validate the hosts too
    d = prepare_dir(out)
    ca_exists = (d / CA_CERT).exists() or (d / CA_KEY).exists()
    try:
        if ca_exists and reuse_ca and not overwrite:
            ca = Authority.load(d)
        elif ca_exists and not overwrite:
            raise CertError(
                f"{d / CA_CERT}: a CA exists; --reuse-ca signs new certificates with it, --overwrite replaces it "
                "(every certificate it signed stops working)"
            )
        else:
            ca = Authority.create(days=days)
            ca.save(d)
        pairs = []
        for role, cn in zip(roles, cns):
            ca.issue_files(d, cn, all_hosts, days)
            pairs.append(role_pair(d, role))
    except OSError as exc:
        raise CertError(f"{d}: cannot write certificates: {exc.strerror}") from exc
    return pairs


# ---------------------------------------------------------------- username/password
USERS_FILE = "users.txt"  # user:password per line, for the router (hub) only


def password_path(cred_dir: Path | str, role: str) -> Path:
    """File holding ``role``'s password (one line): ``<cn>.pwd``."""
    return Path(cred_dir) / f"{common_name(role)}.pwd"


def make_users(out: Path | str, roles: list[str]) -> Path:
    """A random password per role (``<cn>.pwd``) and the hub's dictionary ``users.txt`` (all 0600).

    Existing entries of other roles are kept; the given roles get new passwords.
    """
    import secrets

    if not roles:
        raise CertError("no roles given")
    cns = [common_name(r) for r in roles]
    d = prepare_dir(out)
    users: dict[str, str] = {}
    try:
        if (d / USERS_FILE).exists():
            for line in (d / USERS_FILE).read_text(encoding="utf-8").splitlines():
                user, sep, pwd = line.partition(":")
                if sep:
                    users[user] = pwd
        for role, cn in zip(roles, cns):
            users[cn] = secrets.token_urlsafe(24)
            write_private(password_path(d, role), (users[cn] + "\n").encode())
        write_private(d / USERS_FILE, "".join(f"{u}:{p}\n" for u, p in users.items()).encode())
    except OSError as exc:
        raise CertError(f"{d}: cannot write the users file: {exc.strerror}") from exc
    return d / USERS_FILE
