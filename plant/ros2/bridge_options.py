"""Options of ``formation bridge ros2`` (frozen; built by tools/cli/commands/ros2.py or by hand)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from formation.errors import BadInput
from formation.options import ProcessOptions

from . import rmw

#: rmw_zenoh's router (``ros2 run rmw_zenoh_cpp rmw_zenohd``) listens here on a ROS 2 host
RMW_ZENOH_ROUTER = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class Ros2BridgeOptions:
    """``process``: the team side (scenario, namespace, team endpoints, out dir); the rest: the ROS side.

    ``ros_connect`` / ``ros_listen`` / ``ros_zenoh_config``: the Zenoh session of the ROS 2 graph (by
    default a peer that connects to rmw_zenoh's router on this host); ``odom_timeout_s``: a robot whose
    odometry is silent this long is braked and reported; ``brake_hold_s``: how long zero twists are held
    at the command rate after the end, a stop or the team's loss, before the process exits."""

    process: ProcessOptions
    robots: tuple[int, ...]
    ros_domain: int = 0
    namespace_pattern: str = "robot{id}"
    pose_source: str = "odom"
    twist: str = "plain"
    ros_connect: tuple[str, ...] = (RMW_ZENOH_ROUTER,)
    ros_listen: tuple[str, ...] | None = None
    ros_zenoh_config: Path | None = None
    mocap_topic: str = "mocap_pose"
    odom_timeout_s: float = 0.3
    brake_hold_s: float = 0.5

    def __post_init__(self) -> None:
        if not self.robots:
            raise BadInput("--robots: give at least one robot id, e.g. 3,4")
        if self.process.clock != "wall":
            raise BadInput("a bridge runs on the wall clock only (lockstep needs one plant that owns the clock)")
        if self.pose_source not in ("odom", "mocap"):
            raise BadInput(f"--pose-source {self.pose_source!r}: expected odom or mocap")
        if self.twist not in ("plain", "stamped"):
            raise BadInput(f"--twist {self.twist!r}: expected plain or stamped")
        if not 0 <= self.ros_domain <= 232:
            raise BadInput(f"--ros-domain {self.ros_domain}: expected 0..232")
        if not self.odom_timeout_s > 0:
            raise BadInput(f"--odom-timeout {self.odom_timeout_s:g}: must be positive (s)")
        if not self.brake_hold_s >= 0:
            raise BadInput(f"--brake-hold {self.brake_hold_s:g}: must be >= 0 (s)")
        names = set()
        for r in self.robots:
            try:
                names.add(self.namespace(r))
            except (KeyError, IndexError, ValueError) as exc:
                raise BadInput(
                    f"--ros-namespace-pattern {self.namespace_pattern!r}: {exc} (use {{id}} for the robot id)"
                ) from None
        if len(names) != len(self.robots):
            raise BadInput(f"--ros-namespace-pattern {self.namespace_pattern!r}: robots would share a namespace")

    @property
    def role(self) -> str:
        """``plant/<ids joined by ->``: the role ``formation run --bridge IDS`` waits for."""
        return "plant/" + "-".join(str(r) for r in self.robots)

    def namespace(self, robot: int) -> str:
        return rmw.normalize_namespace(self.namespace_pattern.format(id=robot))
