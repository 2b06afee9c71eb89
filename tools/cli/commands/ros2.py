"""``formation ros2-fake-robot`` (ROS-free TurtleBot3 Burgers on the ROS 2 side, rmw_zenoh layout) and
``formation bridge ros2`` (the team's robot side for ROS 2 robots: :mod:`formation.plant.ros2.bridge`)."""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from formation.errors import BadInput

BRIDGE_PROG = "formation bridge ros2"


class OptionError(BadInput):
    """A bad command-line value; the message names the option and the value (exit code 2)."""


def parse_robots(text: str) -> tuple[int, ...]:
    try:
        ids = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise OptionError(f"--robots {text!r}: expected comma-separated robot ids, e.g. 3,4") from None
    if not ids or any(i < 0 for i in ids) or len(set(ids)) != len(ids):
        raise OptionError(f"--robots {text!r}: expected distinct non-negative robot ids, e.g. 3,4")
    return ids


def parse_initial_poses(text: str, robots: tuple[int, ...]) -> dict[int, tuple[float, float, float]]:
    """``"3:1,2,1.5708;4:0,0,0"`` -> {3: (1, 2, 1.5708), 4: (0, 0, 0)} (x m, y m, heading rad)."""
    poses: dict[int, tuple[float, float, float]] = {}
    for item in (p for p in text.split(";") if p.strip()):
        rid_text, _, rest = item.partition(":")
        try:
            rid = int(rid_text)
            values = tuple(float(v) for v in rest.split(","))
        except ValueError:
            raise OptionError(f"--initial-poses {item!r}: expected ID:X,Y,THETA") from None
        if len(values) != 3 or not all(math.isfinite(v) for v in values):
            raise OptionError(f"--initial-poses {item!r}: expected ID:X,Y,THETA with finite numbers")
        if rid not in robots:
            raise OptionError(f"--initial-poses: robot {rid} is not in --robots {','.join(map(str, robots))}")
        poses[rid] = values  # type: ignore[assignment]
    return poses


_ENDPOINT = re.compile(r"^((tcp|udp|tls|quic|ws)/.+:\d{1,5}|unixsock-stream/.+)$")


def check_endpoints(option: str, endpoints: list[str]) -> tuple[str, ...]:
    for e in endpoints:
        if not _ENDPOINT.match(e):
            raise OptionError(f"{option} {e!r}: expected a Zenoh endpoint such as tcp/127.0.0.1:7447")
    return tuple(endpoints)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise OptionError(f"{name} {value:g}: expected a positive number")
    return value


def build_options(args: argparse.Namespace):
    from formation.plant.ros2 import burger, rmw
    from formation.plant.ros2.fake_robot import FakeRobotOptions

    robots = parse_robots(args.robots)
    if not 0 <= args.ros_domain <= 232:
        raise OptionError(f"--ros-domain {args.ros_domain}: expected 0..232")
    pattern = args.ros_namespace_pattern
    namespaces = {}
    for rid in robots:
        try:
            namespaces[rid] = rmw.normalize_namespace(pattern.format(id=rid))
        except (KeyError, IndexError, ValueError) as exc:
            raise OptionError(f"--ros-namespace-pattern {pattern!r}: {exc} (use {{id}} for the robot id)") from None
    if len(set(namespaces.values())) != len(robots):
        raise OptionError(f"--ros-namespace-pattern {pattern!r}: robots would share a namespace (use {{id}})")
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        raise OptionError(f"--zenoh-config {args.zenoh_config}: no such file")
    if args.diag is not None and not args.diag.parent.is_dir():
        raise OptionError(f"--diag {args.diag}: directory {args.diag.parent} does not exist")
    try:
        rmw.fully_qualified_name("/", args.mocap_topic)
    except rmw.Ros2NameError as exc:
        raise OptionError(f"--mocap-topic: {exc}") from None
    limits = burger.BaseLimits(tau_s=_positive("--speed-loop-tau", args.speed_loop_tau))
    return FakeRobotOptions(
        robots=robots,
        domain_id=args.ros_domain,
        namespace_pattern=pattern,
        twist=args.twist,
        connect=check_endpoints("--connect", args.connect),
        listen=check_endpoints("--listen", args.listen) or None,
        zenoh_config=args.zenoh_config,
        initial_poses=parse_initial_poses(args.initial_poses or "", robots),
        cmd_timeout_s=_positive("--cmd-timeout", args.cmd_timeout),
        physics_hz=_positive("--physics-hz", args.physics_hz),
        odom_hz=_positive("--odom-hz", args.odom_hz),
        mocap_topic=args.mocap_topic,
        diag=args.diag,
        limits=limits,
    )


def _run(build: Callable[[], Any], run: Callable[[Any], int]) -> int:
    """Build the options, then run them. Failures are the CLI's to report (``run_command``): a bad
    value (OptionError) or a missing ros2 extra exit 2, a ROS-side session that fails (SessionError) 1."""
    try:
        opts = build()
    except ImportError as exc:
        raise BadInput(f"{exc} (install the ros2 extra: pip install 'formation-hil[ros2]')") from None
    return run(opts)


def _cmd_fake_robot(args: argparse.Namespace) -> int:
    def run(opts: Any) -> int:
        from formation.plant.ros2.fake_robot import run

        return run(opts)

    return _run(lambda: build_options(args), run)


def build_bridge_options(args: argparse.Namespace):
    """The bridge's frozen options; raises OptionError or BadInput naming the option and the value."""
    from formation.plant.ros2.bridge_options import RMW_ZENOH_ROUTER, Ros2BridgeOptions
    from formation.tools.cli import options as cli_options

    robots = parse_robots(args.robots)
    if args.ros_zenoh_config is not None and not args.ros_zenoh_config.is_file():
        raise OptionError(f"--ros-zenoh-config {args.ros_zenoh_config}: no such file")
    if args.zenoh_config is not None and not args.zenoh_config.is_file():
        raise OptionError(f"--zenoh-config {args.zenoh_config}: no such file")
    check_endpoints("--connect", args.connect)
    check_endpoints("--listen", args.listen)
    try:
        from formation.plant.ros2 import rmw

        rmw.fully_qualified_name("/", args.mocap_topic)
    except ValueError as exc:
        raise OptionError(f"--mocap-topic: {exc}") from None
    return Ros2BridgeOptions(
        process=cli_options.process_options(args),
        robots=robots,
        ros_domain=args.ros_domain,
        namespace_pattern=args.ros_namespace_pattern,
        pose_source=args.pose_source,
        twist=args.twist,
        ros_connect=check_endpoints("--ros-connect", args.ros_connect) or (RMW_ZENOH_ROUTER,),
        ros_listen=check_endpoints("--ros-listen", args.ros_listen) or None,
        ros_zenoh_config=args.ros_zenoh_config,
        mocap_topic=args.mocap_topic,
        odom_timeout_s=_positive("--odom-timeout", args.odom_timeout),
        brake_hold_s=args.brake_hold,
    )


def _cmd_bridge(args: argparse.Namespace) -> int:
    def run(opts: Any) -> int:
        from formation.plant.ros2.bridge import main

        return main(opts)

    return _run(lambda: build_bridge_options(args), run)


def _add_ros_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ros-domain",
        type=int,
        default=int(os.environ.get("ROS_DOMAIN_ID", "0") or 0),
        metavar="N",
        help="ROS domain id (default: $ROS_DOMAIN_ID or 0)",
    )
    p.add_argument("--ros-namespace-pattern", default="robot{id}", metavar="PATTERN", help="default robot{id}")
    p.add_argument("--twist", choices=["plain", "stamped"], default="plain", help="cmd_vel type: Twist or TwistStamped")
    p.add_argument("--mocap-topic", default="mocap_pose", metavar="NAME", help="default mocap_pose (in the namespace)")


def register_bridge(sub) -> dict[str, Callable[[argparse.Namespace], int]]:
    from formation.tools.cli import options as cli_options

    p = sub.add_parser(
        "bridge",
        help="the team's robot side for real robots (ros2: ROS 2 robots over rmw_zenoh)",
        description="Bridges between the team's wire contract and real robots.",
    )
    kinds = p.add_subparsers(dest="bridge_kind", required=True, metavar="KIND")
    b = kinds.add_parser(
        "ros2",
        help="ROS 2 robots over rmw_zenoh (odom in, cmd_vel out), without ROS installed",
        description="The robot side of the team for ROS 2 robots, one process for any number of them: declares "
        "role plant/<ids>, publishes each robot's sensor samples from its odom (world frame, head point, the "
        "odometry's own stamp), sends velocity commands on as twists, and brakes (zero twist, held) on stale "
        "commands, silent odometry, ctl/stop, the end of the run, the launcher's loss and SIGINT. "
        "See docs/robots.md and docs/ros2.md.",
    )
    b.set_defaults(_prog=BRIDGE_PROG)  # failures are reported as "formation bridge ros2: ..."
    b.add_argument("--robots", required=True, metavar="IDS", help="comma-separated robot ids, e.g. 3,4")
    cli_options.add_process_options(b, "turtlebot3")  # velocity commands: what a ROS 2 base takes
    g = b.add_argument_group("the ROS 2 side")
    _add_ros_options(g)
    g.add_argument("--pose-source", choices=["odom", "mocap"], default="odom",
                   help="odom: the robot's odometry placed at its scenario initial pose; mocap: a PoseStamped "
                   "per robot on --mocap-topic (velocities still from odom)")  # fmt: skip
    g.add_argument("--ros-connect", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint of the ROS 2 graph (default tcp/127.0.0.1:7447, rmw_zenoh's router); "
                   "repeatable")  # fmt: skip
    g.add_argument("--ros-listen", action="append", default=[], metavar="ENDPOINT",
                   help="listen here on the ROS side (default tcp/127.0.0.1:0)")  # fmt: skip
    g.add_argument("--ros-zenoh-config", type=Path, default=None, metavar="FILE",
                   help="a Zenoh JSON5 config for the ROS side instead")  # fmt: skip
    g.add_argument("--odom-timeout", type=float, default=0.3, metavar="S",
                   help="brake and report a robot whose odom is silent this long (default 0.3 s)")  # fmt: skip
    g.add_argument("--brake-hold", type=float, default=0.5, metavar="S",
                   help="after the end, a stop or the team's loss: hold zero twists this long, then exit")  # fmt: skip
    return {"bridge": _cmd_bridge}


def register(sub) -> dict[str, Callable[[argparse.Namespace], int]]:
    commands = register_bridge(sub)
    p = sub.add_parser(
        "ros2-fake-robot",
        help="ROS-free TurtleBot3 Burgers speaking ROS 2 over rmw_zenoh (cmd_vel in, odom out), to rehearse",
        description="Run fake TurtleBot3 Burgers in one process: per robot a node turtlebot3_node in the robot's "
        "namespace that subscribes cmd_vel, runs the Burger's speed loop and limits, publishes odom at 30 Hz "
        "in its own odom frame, and brakes when cmd_vel is silent. Keys, attachments and liveliness "
        "tokens follow rmw_zenoh (Jazzy 0.2.5); see docs/ros2.md. Ends on SIGINT/SIGTERM.",
    )
    p.add_argument("--robots", required=True, metavar="IDS", help="comma-separated robot ids, e.g. 3,4")
    _add_ros_options(p)
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 for a ROS 2 rmw_zenohd router (repeatable)",
    )
    p.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT", help="listen here (default tcp/127.0.0.1:0)"
    )
    p.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE", help="a Zenoh JSON5 config instead")
    p.add_argument(
        "--initial-poses",
        default=None,
        metavar="ID:X,Y,TH;...",
        help="world poses at power-on (m, m, rad): the robots then also publish their true world pose "
        "(PoseStamped, frame world) on --mocap-topic, as motion capture would",
    )
    p.add_argument("--cmd-timeout", type=float, default=0.5, metavar="S", help="brake after S s without cmd_vel")
    p.add_argument("--odom-hz", type=float, default=30.0, metavar="HZ")
    p.add_argument("--physics-hz", type=float, default=200.0, metavar="HZ")
    p.add_argument("--speed-loop-tau", type=float, default=0.05, metavar="S", help="wheel-speed loop time constant")
    p.add_argument("--diag", type=Path, default=None, metavar="FILE", help="write counters as JSON here (every 1 s)")
    p.add_argument(
        "--tag", default=None, metavar="TEXT", help="ignored: a label (formation run puts its run namespace here)"
    )
    return {**commands, "ros2-fake-robot": _cmd_fake_robot}


def main(argv: list[str] | None = None) -> int:
    """Run these commands without the rest of the CLI: ``python -m formation.tools.cli.commands.ros2 ...``."""
    from formation.tools.cli.main import run_command

    parser = argparse.ArgumentParser(prog="formation")
    parser.set_defaults(_commands=register(parser.add_subparsers(dest="command", required=True, metavar="COMMAND")))
    return run_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
