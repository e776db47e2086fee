"""ROS messages to the core's plain types, duck-typed: rclpy messages and rosbags' alike.

The live node and bag replay call the same functions here, so a message gives the same
numbers whether it came over DDS or out of a bag. Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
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




@dataclass(frozen=True)
class JointStateLayout:
    """Byte layout of one little-endian plain-CDR sensor_msgs/JointState, as DDS delivers it
    and `ros2 bag record` stores it: offsets in the raw message, encapsulation included.

    Fast-CDR leaves alignment padding uninitialised and sizes its buffer for the worst-case
    alignment of every array, sending the slack (up to 8 bytes seen at the end), so messages
    of one layout agree only on their `meaningful` bytes: the encapsulation, lengths, frame_id
    and names. The stamp (bytes 4-12) and the float64 arrays are the payload.
    """

    size: int
    frame_id: str
    names: tuple[str, ...]
    counts: tuple[int, int, int]  # position, velocity, effort lengths
    offsets: tuple[int, int, int]  # where each float64 array starts
    meaningful: bytes  # one byte per message byte: 1 where every message of the layout agrees

    MAX_SLACK = 32
    """Bytes after the effort array taken as Fast-CDR's slack; more is not a JointState."""

    @classmethod
    def parse(cls, raw: bytes | memoryview) -> JointStateLayout:
        """The layout of raw, or ValueError saying why it is not one."""
        raw = bytes(raw)
        if len(raw) < 16 or raw[:4] != b'\x00\x01\x00\x00':
            raise ValueError('not little-endian plain CDR')
        meaningful = bytearray(len(raw))
        meaningful[:4] = b'\x01' * 4

        def u32(pos: int) -> tuple[int, int]:
            pos = 4 + ((pos - 4 + 3) & ~3)  # CDR aligns from the end of the 4-byte encapsulation
            if pos + 4 > len(raw):
                raise ValueError('truncated')
            meaningful[pos:pos + 4] = b'\x01' * 4
            return struct.unpack_from('<I', raw, pos)[0], pos + 4

        def string(pos: int) -> tuple[str, int]:
            n, pos = u32(pos)
            if n < 1 or pos + n > len(raw) or raw[pos + n - 1] != 0:
                raise ValueError('bad string')
            meaningful[pos:pos + n] = b'\x01' * n
            try:
                return raw[pos:pos + n - 1].decode('utf-8'), pos + n
            except UnicodeDecodeError as err:
                raise ValueError('a string is not UTF-8') from err

        frame_id, pos = string(12)  # after header.stamp
        count, pos = u32(pos)
        names = []
        for _ in range(count):
            name, pos = string(pos)
            names.append(name)
        counts, offsets = [], []
        for _ in range(3):  # position, velocity, effort
            n, pos = u32(pos)
            if n:
                pos = 4 + ((pos - 4 + 7) & ~7)
            if pos + 8 * n > len(raw):
                raise ValueError('truncated')
            counts.append(n)
            offsets.append(pos)
            pos += 8 * n
        if len(raw) - pos > cls.MAX_SLACK:
            raise ValueError('trailing bytes')
        return cls(len(raw), frame_id, tuple(names), (counts[0], counts[1], counts[2]),
                   (offsets[0], offsets[1], offsets[2]), bytes(meaningful))

    def fixed_runs(self, raw: bytes) -> tuple[tuple[int, int, bytes], ...]:
        """(start, end, bytes) of each run of meaningful bytes, as raw has them."""
        runs, start = [], None
        for i, m in enumerate(self.meaningful + b'\x00'):
            if m and start is None:
                start = i
            elif not m and start is not None:
                runs.append((start, i, bytes(raw[start:i])))
                start = None
        return tuple(runs)


class JointStateDecoder:
    """sensor_msgs/JointState straight from its CDR bytes, for the live node's 1 kHz input.

    rclpy's conversion of a serialized JointState into a Python message costs ~80 us of CPU
    a message when the loop is paced at 1 kHz (measured; 13 us back to back), more than
    the whole dynamics of a cycle. A robot's state publisher sends the same joint names and
    array lengths in every message, so once one message's layout is known the next ones
    are read at fixed offsets, after checking that their meaningful bytes (lengths, names)
    are the known ones (see JointStateLayout).
    """

    def __init__(self) -> None:
        self._size = -1
        self._runs: tuple[tuple[int, int, bytes], ...] = ()
        self._names: tuple[str, ...] = ()
        self._arrays: tuple[tuple[int, int], tuple[int, int]] = ((0, 0), (0, 0))

    def decode(self, raw: bytes) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, float] | None:
        """(names, position rad, velocity rad/s, header stamp s) of the message; None if the
        bytes are not little-endian plain CDR of a JointState (decode it another way)."""
        if (len(raw) != self._size or any(raw[a:b] != known for a, b, known in self._runs)) and not self._learn(raw):
            return None
        sec, nanosec = struct.unpack_from('<iI', raw, 4)
        (n_pos, o_pos), (n_vel, o_vel) = self._arrays
        return (self._names, np.frombuffer(raw, '<f8', n_pos, o_pos), np.frombuffer(raw, '<f8', n_vel, o_vel),
                sec + nanosec * 1e-9)

    def _learn(self, raw: bytes) -> bool:
        try:
            lay = JointStateLayout.parse(raw)
        except ValueError:
            return False
        self._size, self._runs, self._names = lay.size, lay.fixed_runs(raw), lay.names
        self._arrays = ((lay.counts[0], lay.offsets[0]), (lay.counts[1], lay.offsets[1]))
        return True
