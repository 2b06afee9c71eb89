"""Secure sessions of a run (``--secure``, ``--tls-dir``): mutual TLS on every link and the policy.

Glue between the processes and :mod:`formation.net.certs` / :mod:`formation.net.access`: the
launcher makes (or checks) the run's certificates, and every process builds its session with
:func:`formation.net.access.secure_config` and the access-control policy derived from the scenario
(:func:`formation.net.access.access_policy`, the same in every process of the run). Every problem
(a missing certificate, a ``tcp/`` endpoint, the ``cryptography`` package absent) is a
:class:`~formation.errors.BadInput` of one line (exit 2).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from ..errors import BadInput
from ..scenario import Scenario
from .access import AccessError, access_policy, scenario_roles, secure_config
from .certs import CA_CERT, CertError, make_certs, role_pair

__all__ = ["BANNER_PLAIN", "SecureRun", "ensure_certs", "session_config"]


def session_config(
    role: str,
    namespace: str,
    scenario: Scenario,
    tls_dir: Path | str,
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
):
    """The ``zenoh.Config`` of ``role``: mutual TLS with its certificate in ``tls_dir`` and the run's
    policy. Listens on ``tls/127.0.0.1:0`` unless ``listen`` says otherwise. Raises BadInput."""
    import zenoh

    try:
        policy = access_policy(scenario, namespace, scenario_roles(scenario))
        cfg = secure_config(role, tls_dir, list(listen), list(connect), policy)
        return zenoh.Config.from_json5(json.dumps(cfg))
    except (AccessError, CertError) as exc:
        raise BadInput(f"--tls-dir {tls_dir}: {exc}") from None
    except zenoh.ZError as exc:
        raise BadInput(f"--tls-dir {tls_dir}: Zenoh refused the secure configuration of {role}: {exc}") from None


def ensure_certs(tls_dir: Path | str, roles: list[str], make: bool) -> Path:
    """The run's certificate directory, with a pair for every role.

    ``make``: create the CA (or reuse the one there) and issue a fresh certificate per role (the
    launcher's ``--secure`` into ``DIR/tls``); otherwise every pair must exist already (a given
    ``--tls-dir``). Raises BadInput naming what is missing.
    """
    d = Path(tls_dir)
    try:
        if make:
            make_certs(d, roles, reuse_ca=(d / CA_CERT).exists())
            return d
    except CertError as exc:
        raise BadInput(f"--secure: {exc}") from None
    if not (d / CA_CERT).is_file():
        raise BadInput(f"--tls-dir {d}: no {CA_CERT}; make the certificates with: formation certs --out {d} ...")
    for role in roles:
        pair = role_pair(d, role)
        for path in (pair.cert, pair.key):
            if not path.is_file():
                raise BadInput(
                    f"--tls-dir {d}: {path.name} of role {role} is missing; make it with: "
                    f"formation certs --out {d} --reuse-ca --roles {role}"
                )
    return d


BANNER_PLAIN = "bus: loopback only (127.0.0.1), no authentication"


class SecureRun:
    """``formation run --secure`` / ``--tls-dir``: the launcher's and its children's secure sessions.

    ``tls_dir`` None: certificates are made into ``out/tls`` (a CA, reused when one is there, and a
    fresh pair per role of the run); given: every role's pair must be there already. Certificates
    are made (or checked) when the launcher opens its session, before any child connects.
    """

    def __init__(self, scenario: Scenario, namespace: str, out: Path | str, tls_dir: Path | str | None = None):
        self.scenario = scenario
        self.namespace = namespace
        self.make = tls_dir is None
        self.tls_dir = (Path(out) / "tls" if tls_dir is None else Path(tls_dir)).resolve()
        self.roles = scenario_roles(scenario)

    @property
    def banner(self) -> str:
        return f"bus: mutual TLS + access control, certificates in {self.tls_dir}"

    def launcher_config(self, port: int):
        """The launcher's session, listening on ``tls/127.0.0.1:port`` (makes or checks the certificates)."""
        ensure_certs(self.tls_dir, self.roles, self.make)
        return session_config("launcher", self.namespace, self.scenario, self.tls_dir, [f"tls/127.0.0.1:{port}"])

    def child_args(self, port: int) -> list[str]:
        """A child's Zenoh arguments: connect to the launcher over TLS with the run's certificates."""
        return ["--connect", f"tls/127.0.0.1:{port}", "--tls-dir", str(self.tls_dir)]

    @classmethod
    def for_launcher(cls, launcher: Any, tls_dir: Path | str | None) -> SecureRun:
        """The secure run of a :class:`~formation.tools.launcher.launcher.Launcher`, or BadInput for
        what it does not cover yet: a bridge, the router topology, several agents in one process
        (each hosted agent would need its own certificate and session)."""
        if launcher.bridged:
            raise BadInput(
                "--secure with --bridge: not supported by formation run yet; make the configurations "
                "with formation certs --configs peer --bridge ... (docs/security.md)"
            )
        if launcher.topology != "mesh" or any(len(g) > 1 for g in launcher.groups):
            raise BadInput(
                "--secure: only for a team of one process per role (mesh topology), not with several "
                "agents per process or a router"
            )
        return cls(launcher.scenario, launcher.namespace, launcher.out, tls_dir)
