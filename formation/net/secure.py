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

from ..errors import BadInput
from ..scenario import Scenario
from .access import AccessError, access_policy, as_tls, scenario_roles, secure_config
from .certs import CA_CERT, CertError, make_certs, role_pair

__all__ = ["ensure_certs", "session_config", "tls_endpoints"]


def tls_endpoints(endpoints: Iterable[str], default: list[str]) -> list[str]:
    """``tcp/host:port`` -> ``tls/host:port`` (anything else as given); ``default`` when empty."""
    out = [as_tls(e) for e in endpoints]
    return out or list(default)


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
