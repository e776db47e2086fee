"""ROS messages to the core's plain types, duck-typed: rclpy messages and rosbags' alike.

The live node and bag replay call the same functions here, so a message gives the same
numbers whether it came over DDS or out of a bag. Nothing here imports ROS.
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np

from rv12l_dynamics.trajectory import JointTrajectoryData


def stamp_s(stamp: Any) -> float:
    """builtin_interfaces/Time (or Duration) as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def trajectory_data(msg: Any) -> JointTrajectoryData:
    """trajectory_msgs/JointTrajectory as per-point sequences; trajectory.validate() judges them."""
    pts = msg.points
    return JointTrajectoryData(
        joint_names=tuple(msg.joint_names),
        start_time_s=stamp_s(msg.header.stamp),
        time_from_start_s=np.array([stamp_s(p.time_from_start) for p in pts], dtype=float),
        positions=[p.positions for p in pts], velocities=[p.velocities for p in pts],
        accelerations=[p.accelerations for p in pts])


def cdr_trajectory_point_count(raw: bytes) -> int | None:
    """The number of points of a serialized trajectory_msgs/JointTrajectory, read without
    deserializing it (rclpy takes 2 s to convert 200 000 points); None if the bytes are not
    plain CDR (the encapsulation rmw sends) or end too soon."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    fmt = '<I' if raw[1] == 1 else '>I'
    body = memoryview(raw)[4:]

    def u32(pos: int) -> tuple[int, int]:
        pos = (pos + 3) & ~3
        if pos + 4 > len(body):
            raise ValueError('truncated')
        return struct.unpack_from(fmt, body, pos)[0], pos + 4

    try:
        n, pos = u32(8)  # after header.stamp: header.frame_id
        names, pos = u32(pos + n)
        for _ in range(names):
            n, pos = u32(pos)
            pos += n
        return u32(pos)[0]
    except ValueError:
        return None


def wrench_parts(msg: Any) -> tuple[str, tuple[float, float, float], tuple[float, float, float], float]:
    """geometry_msgs/WrenchStamped as (frame_id, force N, torque N m, stamp s)."""
    f, t = msg.wrench.force, msg.wrench.torque
    return msg.header.frame_id, (f.x, f.y, f.z), (t.x, t.y, t.z), stamp_s(msg.header.stamp)


TORQUE_TERMS = ('inertial', 'coriolis_centrifugal', 'gravity', 'external')
"""Row order of ~/torque_terms: a Float64MultiArray of shape (4, n joints), row-major, with
layout dim[0] labelled 'term:inertial,coriolis_centrifugal,gravity,external' and dim[1]
'joint:<joint names>'."""


def torque_terms_layout(joints: tuple[str, ...]) -> list[tuple[str, int, int]]:
    """(label, size, stride) of the two MultiArrayDimensions of ~/torque_terms."""
    n = len(joints)
    return [('term:' + ','.join(TORQUE_TERMS), len(TORQUE_TERMS), len(TORQUE_TERMS) * n),
            ('joint:' + ','.join(joints), n, n)]


class SerializedTemplate:
    """A serialized message whose float64 arrays and header stamp are patched in place.

    Publishing the CDR bytes (rclpy's publish of `bytes`) skips rclpy's conversion of a Python
    message for every publication, a third of the CPU of a publish at 1 kHz. The template is
    made from a real serialization of the message with distinct sentinel values in its
    float64 arrays (and stamp), so the offsets are found, not assumed, and each must occur
    exactly once.
    """

    def __init__(self, raw: bytes, sentinels: list[np.ndarray], stamp: tuple[int, int] | None = None) -> None:
        self.buf = bytearray(raw)
        self.arrays: list[np.ndarray] = []
        for values in sentinels:
            needle = np.asarray(values, dtype='<f8').tobytes()
            offset = raw.find(needle)
            if offset < 0 or raw.find(needle, offset + 1) >= 0:
                raise ValueError('a float64 field is not found exactly once in the serialized template')
            self.arrays.append(np.frombuffer(self.buf, dtype='<f8', count=len(values), offset=offset))
        self._stamp = None
        if stamp is not None:
            # A header stamp opens the message, after the 4-byte CDR encapsulation header.
            if struct.unpack_from('<iI', raw, 4) != stamp:
                raise ValueError('the header stamp is not where CDR puts it')
            self._stamp = np.frombuffer(self.buf, dtype='<u4', count=2, offset=4)

    def set_stamp_ns(self, t_ns: int) -> None:
        """Header stamp from integer nanoseconds (as rclpy's Time.to_msg())."""
        self._stamp[0], self._stamp[1] = divmod(t_ns, 1_000_000_000)

    def bytes(self) -> bytes:
        return bytes(self.buf)
