"""``formation router``: a Zenoh router for teams across hosts (or large teams on one)."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> dict[str, Callable[[argparse.Namespace], int]]:
    p = sub.add_parser(
        "router",
        help="run a Zenoh router: the hub processes on several hosts connect to",
        description="Run a Zenoh router (Zenoh's own routing engine, started from Python) until "
        "Ctrl-C. Start it on the host every other host can reach, then start each process with "
        "--connect tcp/<that host>:<port>. Example: formation router --listen tcp/0.0.0.0:7447",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447: this machine only)",
    )
    p.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE", help="a JSON5 Zenoh config file instead")
    return {"router": _cmd_router}


def _cmd_router(args: argparse.Namespace) -> int:
    import zenoh

    from formation.errors import BadInput
    from formation.net.router import serve

    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        raise BadInput(f"--zenoh-config {args.zenoh_config}: no such file")
    try:
        serve(args.listen or (), args.zenoh_config)
    except zenoh.ZError as exc:
        where = ", ".join(args.listen or ["tcp/127.0.0.1:7447"])
        raise BadInput(f"cannot listen on {where}: {str(exc).splitlines()[0]}") from None
    return 0
