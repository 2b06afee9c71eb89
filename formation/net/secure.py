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
from .access import AccessError, access_policy, scenario_roles, secure_config, write_config
from .certs import CA_CERT, CertError, common_name, make_certs, role_pair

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
    fresh pair per role of the run); given: every role's pair must be there already. ``groups``: the
    followers per agent process (None: one each); a process hosting several is the role
    ``agents/<ids>`` with a certificate of its own. ``topology``: ``mesh`` (every process a listening
    peer that guards its own ingress with the policy) or ``router`` (the launcher's session is the
    router and carries the policy alone; every child is its client). Certificates are made (or
    checked), and every child's session configuration written to ``out/zenoh/<cn>.json5``, when the
    launcher opens its session, before any child starts.
    """

    def __init__(
        self,
        scenario: Scenario,
        namespace: str,
        out: Path | str,
        tls_dir: Path | str | None = None,
        groups: Iterable[Iterable[int]] | None = None,
        topology: str = "mesh",
    ):
        if topology not in ("mesh", "router"):
            raise BadInput(f"topology {topology!r}: expected mesh or router")
        self.scenario = scenario
        self.namespace = namespace
        self.topology = topology
        self.make = tls_dir is None
        self.out = Path(out).resolve()
        self.tls_dir = (self.out / "tls" if tls_dir is None else Path(tls_dir)).resolve()
        try:
            self.roles = scenario_roles(scenario, groups=groups)
            self.policy = access_policy(scenario, namespace, self.roles)
        except (AccessError, CertError) as exc:
            raise BadInput(f"--secure: {exc}") from None

    @property
    def banner(self) -> str:
        hub = " (enforced by the launcher's router)" if self.topology == "router" else ""
        return f"bus: mutual TLS + access control{hub}, certificates in {self.tls_dir}"

    def config_path(self, role: str) -> Path:
        """Where the session configuration of child ``role`` is written (``out/zenoh/<cn>.json5``)."""
        return self.out / "zenoh" / f"{common_name(role)}.json5"

    def launcher_config(self, port: int):
        """The launcher's session on ``tls/127.0.0.1:port`` (a peer, or the router): makes or checks the
        certificates and writes every child's session configuration first. Raises BadInput."""
        import zenoh

        ensure_certs(self.tls_dir, self.roles, self.make)
        endpoint = f"tls/127.0.0.1:{port}"
        router = self.topology == "router"
        try:
            for role in self.roles:
                if role == "launcher":
                    continue
                if router:  # a client: its one link is to the router, which checks what it sends
                    cfg = secure_config(role, self.tls_dir, [], [endpoint], None, mode="client")
                else:
                    cfg = secure_config(role, self.tls_dir, [], [endpoint], self.policy)
                zenoh.Config.from_json5(json.dumps(cfg))  # refused here, not in a child's traceback
                self.config_path(role).parent.mkdir(mode=0o700, parents=True, exist_ok=True)
                write_config(self.config_path(role), cfg)
            mode = "router" if router else "peer"
            cfg = secure_config("launcher", self.tls_dir, [endpoint], [], self.policy, mode=mode)
            if router:
                cfg["timestamping"] = {"enabled": True}  # as formation.net.router.router_config
            return zenoh.Config.from_json5(json.dumps(cfg))
        except (AccessError, CertError) as exc:
            raise BadInput(f"--secure: {exc}") from None
        except OSError as exc:
            raise BadInput(f"--secure: cannot write {self.out / 'zenoh'}: {exc.strerror}") from None
        except zenoh.ZError as exc:
            raise BadInput(f"--secure: Zenoh refused a secure configuration: {exc}") from None

    def child_args(self, port: int, role: str) -> list[str]:
        """Child ``role``'s Zenoh arguments: its configuration file (mutual TLS with its certificate,
        connecting to the launcher on ``port``), written by :meth:`launcher_config`."""
        return ["--zenoh-config", str(self.config_path(role))]

    @classmethod
    def for_launcher(cls, launcher: Any, tls_dir: Path | str | None) -> SecureRun:
        """The secure run of a :class:`~formation.tools.launcher.launcher.Launcher` (its agent groups
        and topology), or BadInput for what it does not cover yet: a bridge."""
        if launcher.bridged:
            raise BadInput(
                "--secure with --bridge: not supported by formation run yet; make the configurations "
                "with formation certs --configs peer --bridge ... (docs/security.md)"
            )
        return cls(launcher.scenario, launcher.namespace, launcher.out, tls_dir, launcher.groups, launcher.topology)
