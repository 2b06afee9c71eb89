"""The bridge's own CDR codec for the four messages it exchanges with a robot (no rosbags at run time).

Written by hand from the OMG CDR rules as ROS 2 uses them (XCDR1, "plain CDR"): a 4-byte encapsulation
header (``00 01 00 00`` little-endian, ``00 00 00 00`` big-endian), then the fields in declaration order,
each aligned to its size relative to the end of the header; a string is a uint32 length that counts the
terminating NUL, then the bytes and the NUL. Independent of the fake robot's rosbags codec on purpose
(the tests run each against the other and against rosbags), and with no dependency on the bridge's
path. Speed is on a par with rosbags' generated code (decoding an Odometry: 13.6 us against 15.0 us
on the development machine), not better.

Encodes geometry_msgs/msg/Twist and TwistStamped; decodes nav_msgs/msg/Odometry and
geometry_msgs/msg/PoseStamped. Every decoder checks the header, bounds, string termination, the exact
length and finiteness, and raises :class:`CdrError` (a bridge counts and drops such samples).
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

CDR_LE = b"\x00\x01\x00\x00"
_BE, _LE = b"\x00\x00", b"\x00\x01"


class CdrError(ValueError):
    """A payload that is not the CDR of the expected message."""


class Pose3D(NamedTuple):
    """A geometry_msgs/Pose: position (m) and orientation quaternion, in the CDR's field order."""

    x: float
    y: float
    z: float
    qx: float
    qy: float
    qz: float
    qw: float


class OdometrySample(NamedTuple):
    """The fields of a nav_msgs/Odometry the bridge uses (stamp in s since the UNIX epoch, SI units)."""

    stamp_s: float
    frame_id: str
    child_frame_id: str
    pose: Pose3D  # the axle centre in frame_id
    vx: float  # body frame (child_frame_id), m/s
    vy: float
    wz: float  # rad/s


class PoseSample(NamedTuple):
    """A geometry_msgs/PoseStamped (e.g. from motion capture): stamp in s, the pose in frame_id."""

    stamp_s: float
    frame_id: str
    pose: Pose3D


class _Reader:
    def __init__(self, data: bytes, what: str):
        if len(data) < 4:
            raise CdrError(f"{what}: {len(data)} bytes, shorter than the CDR header")
        enc = bytes(data[:2])
        if enc == _LE:
            self.order = "<"
        elif enc == _BE:
            self.order = ">"
        else:
            raise CdrError(f"{what}: encapsulation {enc.hex()} is not plain CDR (0000 or 0001)")
        self.data = memoryview(data)[4:]
        self.pos = 0
        self.what = what

    def _align(self, n: int) -> None:
        self.pos += (-self.pos) % n

    def _take(self, fmt: str, size: int, align: int):
        self._align(align)
        end = self.pos + size
        if end > len(self.data):
            raise CdrError(f"{self.what}: truncated at byte {self.pos + 4} of {len(self.data) + 4}")
        values = struct.unpack_from(self.order + fmt, self.data, self.pos)
        self.pos = end
        return values

    def int32(self) -> int:
        return self._take("i", 4, 4)[0]

    def uint32(self) -> int:
        return self._take("I", 4, 4)[0]

    def float64s(self, n: int) -> tuple[float, ...]:
        return self._take(f"{n}d", 8 * n, 8)

    def string(self) -> str:
        n = self.uint32()
        if n == 0 or self.pos + n > len(self.data):
            raise CdrError(f"{self.what}: string length {n} out of bounds")
        raw = bytes(self.data[self.pos : self.pos + n])
        self.pos += n
        if raw[-1] != 0:
            raise CdrError(f"{self.what}: string not NUL-terminated")
        try:
            return raw[:-1].decode()
        except UnicodeDecodeError:
            raise CdrError(f"{self.what}: string is not UTF-8") from None

    def stamp_s(self) -> float:
        sec = self.int32()
        nanosec = self.uint32()
        if nanosec >= 1_000_000_000:
            raise CdrError(f"{self.what}: nanosec {nanosec} out of range")
        return sec + nanosec * 1e-9

    def done(self) -> None:
        if self.pos != len(self.data):
            raise CdrError(f"{self.what}: {len(self.data) - self.pos} bytes left after the message")


def _finite(what: str, values) -> None:
    if not all(math.isfinite(v) for v in values):
        raise CdrError(f"{what}: non-finite value")


def _string(text: str, pos: int) -> tuple[bytes, int]:
    """A CDR string at ``pos`` (already 4-aligned): length with the NUL, bytes, NUL."""
    raw = text.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw, pos + 4 + len(raw)


def encode_twist(v: float, omega: float) -> bytes:
    """geometry_msgs/Twist with linear.x = v (m/s) and angular.z = omega (rad/s), the rest zero."""
    return CDR_LE + struct.pack("<6d", v, 0.0, 0.0, 0.0, 0.0, omega)


def encode_twist_stamped(v: float, omega: float, stamp_ns: int, frame_id: str = "base_link") -> bytes:
    """geometry_msgs/TwistStamped: header (stamp in ns since the epoch, frame_id), then the twist."""
    head = struct.pack("<iI", stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    s, pos = _string(frame_id, 8)
    pad = b"\x00" * ((-pos) % 8)
    return CDR_LE + head + s + pad + struct.pack("<6d", v, 0.0, 0.0, 0.0, 0.0, omega)


def decode_odometry(payload: bytes) -> OdometrySample:
    r = _Reader(payload, "nav_msgs/Odometry")
    stamp = r.stamp_s()
    frame_id = r.string()
    child = r.string()
    # The rest is fixed: pose (7 doubles), its covariance (36), twist (6), its covariance (36).
    r._align(8)
    if len(r.data) - r.pos != 85 * 8:
        raise CdrError(f"nav_msgs/Odometry: {len(r.data) - r.pos} bytes after the frame ids, expected {85 * 8}")
    pose = Pose3D._make(struct.unpack_from(r.order + "7d", r.data, r.pos))
    vx, vy, _vz, _wx, _wy, wz = struct.unpack_from(r.order + "6d", r.data, r.pos + 43 * 8)
    _finite("nav_msgs/Odometry", (*pose, vx, vy, wz))
    return OdometrySample(stamp, frame_id, child, pose, vx, vy, wz)


def decode_pose_stamped(payload: bytes) -> PoseSample:
    r = _Reader(payload, "geometry_msgs/PoseStamped")
    stamp = r.stamp_s()
    frame_id = r.string()
    pose = Pose3D._make(r.float64s(7))
    r.done()
    _finite("geometry_msgs/PoseStamped", pose)
    return PoseSample(stamp, frame_id, pose)
