"""ROS messages to the core's plain types, duck-typed: rclpy messages and rosbags' alike.

The live node and bag replay call the same functions here, so a message gives the same
numbers whether it came over DDS or out of a bag. Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import operator
import struct
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectoryError

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from rv12l_dynamics.engine.annotate import AnnotatedTrajectory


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


class CdrError(ValueError):
    """Bytes that are not the CDR serialization of the message they came as: the reason and where."""


class _CdrReader:
    """Reads plain CDR (XCDR1, either byte order) field by field, checking every length
    against the bytes there are. Offsets are into the raw message; CDR aligns from the end
    of the 4-byte encapsulation header."""

    def __init__(self, raw: bytes) -> None:
        if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
            raise CdrError(f'not plain CDR (encapsulation {raw[:4].hex(" ") or "missing"})')
        self.raw = raw
        self.order = '<' if raw[1] == 1 else '>'
        self.pos = 4
        self._u32 = struct.Struct(self.order + 'I')
        self._time = struct.Struct(self.order + 'iI')

    def align(self, size: int) -> None:
        self.pos = 4 + ((self.pos - 4 + size - 1) & ~(size - 1))

    def need(self, n: int, what: str) -> None:
        if self.pos + n > len(self.raw):
            raise CdrError(f'{what} at byte {self.pos} needs {n} bytes, the message ends at {len(self.raw)}')

    def u32(self, what: str) -> int:
        self.align(4)
        self.need(4, what)
        value = self._u32.unpack_from(self.raw, self.pos)[0]
        self.pos += 4
        return value

    def time(self, what: str) -> float:
        """builtin_interfaces Time or Duration, s (as stamp_s())."""
        self.align(4)
        self.need(8, what)
        sec, nanosec = self._time.unpack_from(self.raw, self.pos)
        self.pos += 8
        return sec + nanosec * 1e-9

    def string(self, what: str) -> str:
        n = self.u32(f'the length of {what}')
        self.need(n, f'{what} ({n} bytes)')
        chunk = self.raw[self.pos:self.pos + n]
        self.pos += n
        if n and chunk[-1] != 0:
            raise CdrError(f'{what} is not NUL-terminated')
        try:
            return chunk[:-1].decode('utf-8') if n else ''
        except UnicodeDecodeError as err:
            raise CdrError(f'{what} is not UTF-8 ({err.reason})') from None

    def count(self, what: str, min_size: int) -> int:
        """A sequence length, refused when its elements (at least min_size bytes each) cannot fit."""
        n = self.u32(f'the length of {what}')
        if n * min_size > len(self.raw) - self.pos:
            raise CdrError(f'{what} claims {n} elements at byte {self.pos}, more than the '
                           f'{len(self.raw) - self.pos} bytes left can hold')
        return n

    def float64s(self, what: str, check: Callable[[int], None] = lambda n: None) -> np.ndarray:
        """A float64[] (check(length) may refuse it before it is read)."""
        n = self.count(what, 8)
        check(n)
        if n:
            self.align(8)
            self.need(8 * n, what)
        out = np.frombuffer(self.raw, self.order + 'f8', n, self.pos).astype(float)
        self.pos += 8 * n
        return out


POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort')
"""The float64[] fields of trajectory_msgs/JointTrajectoryPoint, in their CDR order."""

_MIN_POINT_BYTES = 4 * len(POINT_FIELDS) + 8
"""The smallest serialized JointTrajectoryPoint: four empty arrays and time_from_start."""

DECODE_CHUNK_POINTS = 8192
"""Points gathered per numpy call: each call holds the GIL, and the control loop waits for
it, so big trajectories are read in slices of well under a millisecond."""


@dataclass(frozen=True)
class _PointLayout:
    """Where the fields of one JointTrajectoryPoint lie, for given array lengths and the
    point's start offset modulo 8 (CDR aligns float64 to 8): offsets from the point start."""

    size: int
    count_at: tuple[int, ...]
    data_at: tuple[int, ...]
    time_at: int

    @classmethod
    def of(cls, counts: tuple[int, ...], phase: int) -> _PointLayout:
        pos, count_at, data_at = phase, [], []
        for n in counts:
            pos = (pos + 3) & ~3
            count_at.append(pos - phase)
            pos += 4
            if n:
                pos = (pos + 7) & ~7
            data_at.append(pos - phase)
            pos += 8 * n
        pos = (pos + 3) & ~3
        return cls(pos + 8 - phase, tuple(count_at), tuple(data_at), pos - phase)


def _point_starts(counts: tuple[int, ...], first: int, n_points: int):
    """Where n_points JointTrajectoryPoints of equal array lengths `counts` lie, the first at
    byte `first` of the message: (layout a, layout b, each point's start from byte 4, whether
    it has layout b, the byte after the last point)."""
    layouts = {ph: _PointLayout.of(counts, ph) for ph in (0, 4)}
    body = first - 4
    a = layouts[body % 8]
    b = layouts[(body + a.size) % 8]
    i = np.arange(n_points, dtype=np.int64)
    # A point's alignment depends on where it starts: after the first point, the points
    # either alternate between the two layouts or all keep the second one.
    odd = (i % 2 == 1) if (body + a.size + b.size) % 8 == body % 8 else (i >= 1)
    sizes = np.where(odd, b.size, a.size)
    starts = body + np.cumsum(sizes) - sizes
    return a, b, starts, odd, 4 + int(starts[-1] + sizes[-1])


def encode_joint_trajectory(traj: AnnotatedTrajectory, frame_id: str = '') -> memoryview:
    """The CDR bytes (little-endian) of the trajectory_msgs/JointTrajectory of an annotated
    trajectory (engine.annotate), as rclpy's serialize_message() of that message gives them:
    numpy writes the points at computed offsets, in slices of DECODE_CHUNK_POINTS, where
    rclpy's conversion of 100 000 point objects would hold the GIL for seconds.

    A memoryview of the buffer written (bytes(...) for rclpy's publish): a 99 999-point seam
    at 1 kHz is 23 MB, and a zero-filled bytearray of that size then bytes() of it held the
    GIL ~20 ms in one call (the node's control loop with it); numpy's calloc'ed buffer is
    filled slice by slice, and the trajectory receiver's pipe takes the view as it is."""
    head = bytearray(b'\x00\x01\x00\x00')

    def u32(value: int) -> None:
        head.extend(bytes(-(len(head) - 4) % 4))
        head.extend(struct.pack('<I', value))

    def string(text: str) -> None:
        data = text.encode('utf-8') + b'\x00'
        u32(len(data))
        head.extend(data)

    sec, nanosec = divmod(int(round(traj.start_time_s * 1e9)), 1_000_000_000)
    head.extend(struct.pack('<iI', sec, nanosec))
    string(frame_id)
    u32(len(traj.joint_names))
    for name in traj.joint_names:
        string(name)
    fields = (traj.positions, traj.velocities, traj.accelerations, traj.effort)
    n_points, n = traj.positions.shape
    u32(n_points)
    if n_points == 0:
        return memoryview(bytes(head))
    counts = (n,) * len(POINT_FIELDS)
    a, b, starts, odd, end = _point_starts(counts, len(head), n_points)
    raw = np.zeros(end, dtype=np.uint8)  # (calloc: its pages are touched as the slices are written)
    raw[:len(head)] = np.frombuffer(head, dtype=np.uint8)
    u32v = np.frombuffer(raw, '<u4', (end - 4) // 4, 4)
    f64 = np.frombuffer(raw, '<f8', (end - 4) // 8, 4)
    i32 = u32v.view('<i4')
    sec_ns = np.divmod(np.asarray(traj.time_from_start_ns, dtype=np.int64), 1_000_000_000)
    columns = np.arange(n)
    for lo in range(0, n_points, DECODE_CHUNK_POINTS):
        sl = slice(lo, lo + DECODE_CHUNK_POINTS)
        s, o = starts[sl], odd[sl]
        for k, values in enumerate(fields):
            u32v[(s + np.where(o, b.count_at[k], a.count_at[k])) // 4] = n
            f64[((s + np.where(o, b.data_at[k], a.data_at[k])) // 8)[:, None] + columns] = values[sl]
        t = (s + np.where(o, b.time_at, a.time_at)) // 4
        i32[t] = sec_ns[0][sl]
        u32v[t + 1] = sec_ns[1][sl]
    return memoryview(raw)


def decode_joint_trajectory(raw: bytes, *, max_names: int, max_points: int) -> JointTrajectoryData:
    """trajectory_msgs/JointTrajectory from its CDR bytes, as trajectory_data(deserialize_message())
    gives it, without rclpy's conversion (1.4 s for 100 000 points, the GIL held throughout).

    A trajectory whose points all have the same array lengths (every valid one) is read with
    numpy at computed offsets, in slices of DECODE_CHUNK_POINTS; others point by point.

    Raises:
        CdrError: the bytes are not a JointTrajectory (truncated, a length past the end, ...).
        TrajectoryError: more than max_names joint names or max_points points: refused
            before the rest is read.
    """
    r = _CdrReader(raw)
    start_s = r.time('header.stamp')
    r.string('header.frame_id')
    n_names = r.count('joint_names', 4)
    if n_names > max_names:
        raise TrajectoryError(f'the trajectory names {n_names} joints, more than the {max_names} the model has')
    names = tuple(r.string(f'joint_names[{i}]') for i in range(n_names))
    n_points = r.count('points', _MIN_POINT_BYTES)
    if n_points > max_points:
        raise TrajectoryError(f'the trajectory has {n_points} points, more than the limit of {max_points}')
    if n_points == 0:
        return JointTrajectoryData(names, start_s, np.zeros(0), [], [], [])
    fields = _regular_points(r, n_points, max_names) or _points_one_by_one(r, n_points, max_names)
    tfs, positions, velocities, accelerations = fields
    return JointTrajectoryData(names, start_s, tfs, positions, velocities, accelerations)


def _too_many_values(n: int, point: int, k: int, max_names: int) -> None:
    if n > max_names:
        raise TrajectoryError(f'points[{point}].{POINT_FIELDS[k]} has {n} values, more than the '
                              f'{max_names} joints the model has')


def _regular_points(r: _CdrReader, n_points: int, max_names: int) -> tuple | None:
    """(time_from_start s, positions, velocities, accelerations) of points that all have the
    first point's array lengths, as (P, m) arrays (None where the length is 0); None if
    they do not all have them (or the bytes end too soon: the slow path says where)."""
    first = r.pos
    counts = []
    for k, name in enumerate(POINT_FIELDS):
        n = r.count(f'points[0].{name}', 8)
        _too_many_values(n, 0, k, max_names)
        counts.append(n)
        if n:
            r.align(8)
        r.pos += 8 * n
    r.pos = first
    a, b, starts, odd, end = _point_starts(tuple(counts), first, n_points)
    if end > len(r.raw):
        return None
    u32 = np.frombuffer(r.raw, r.order + 'u4', (len(r.raw) - 4) // 4, 4)
    f64 = np.frombuffer(r.raw, r.order + 'f8', (len(r.raw) - 4) // 8, 4)
    i32 = u32.view(r.order + 'i4')
    tfs = np.empty(n_points)
    arrays = [np.empty((n_points, n)) if n else None for n in counts]
    for lo in range(0, n_points, DECODE_CHUNK_POINTS):
        sl = slice(lo, lo + DECODE_CHUNK_POINTS)
        s, o = starts[sl], odd[sl]
        for k, n in enumerate(counts):
            if not np.all(u32[(s + np.where(o, b.count_at[k], a.count_at[k])) // 4] == n):
                return None
        for k, n in enumerate(counts[:3]):
            if n:
                at = (s + np.where(o, b.data_at[k], a.data_at[k])) // 8
                arrays[k][sl] = f64[at[:, None] + np.arange(n)]
        t = (s + np.where(o, b.time_at, a.time_at)) // 4
        tfs[sl] = i32[t] + u32[t + 1] * 1e-9
    r.pos = end
    return tfs, arrays[0], arrays[1], arrays[2]


def _points_one_by_one(r: _CdrReader, n_points: int, max_names: int) -> tuple:
    tfs = np.empty(n_points)
    per_field: list[list[np.ndarray]] = [[], [], []]
    for p in range(n_points):
        for k, name in enumerate(POINT_FIELDS):
            values = r.float64s(f'points[{p}].{name}', lambda n: _too_many_values(n, p, k, max_names))
            if k < 3:
                per_field[k].append(values)
        tfs[p] = r.time(f'points[{p}].time_from_start')
    return tfs, per_field[0], per_field[1], per_field[2]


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

    @classmethod
    def at(cls, raw: bytes, fields: list[tuple[int, int]], stamp: bool = False) -> SerializedTemplate:
        """A template whose float64 arrays are (offset, count) in `raw`, known by construction
        (encoder.OutputEncoder); `stamp`: a header stamp opens the message."""
        self = cls.__new__(cls)
        self.buf = bytearray(raw)
        self.arrays = [np.frombuffer(self.buf, dtype='<f8', count=n, offset=at) for at, n in fields]
        self._stamp = np.frombuffer(self.buf, dtype='<u4', count=2, offset=4) if stamp else None
        return self

    def set_stamp_ns(self, t_ns: int) -> None:
        """Header stamp from integer nanoseconds (as rclpy's Time.to_msg())."""
        if self._stamp is None:
            raise ValueError('the template has no header stamp')
        # (Packed into the buffer as the view's two uint32: its two stores cost three times more.)
        _STAMP_UINT32.pack_into(self.buf, 4, *divmod(t_ns, 1_000_000_000))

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


_NO_EFFORT = np.zeros(0)
_NO_EFFORT.flags.writeable = False
_STAMP = struct.Struct('<iI')
_STAMP_UINT32 = struct.Struct('<II')

FLOATS_AS_PYTHON = 64
"""joint_states arrays of at most this many values are decoded as tuples of Python floats (a
driver's 6 to some dozens of joints); longer ones as numpy views of the bytes (no copy)."""


class _FloatView:
    """struct.Struct's unpack_from for a long float64 array: a numpy view of the bytes."""

    def __init__(self, count: int) -> None:
        self.count = count

    def unpack_from(self, raw: bytes, offset: int) -> np.ndarray:
        return np.frombuffer(raw, '<f8', self.count, offset)


def _float_reader(count: int) -> struct.Struct | _FloatView:
    return struct.Struct(f'<{count}d') if count <= FLOATS_AS_PYTHON else _FloatView(count)


_NO_FLOATS = _float_reader(0)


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
        # The layout's meaningful bytes: the runs of them taken out of a message by one C call
        # (operator.itemgetter of their slices; a Python loop over the runs cost half as much
        # again), and the known layout's.
        self._fixed_of = operator.itemgetter(slice(0, 0), slice(0, 0))
        self._fixed: tuple[bytes, ...] = (b'-',)
        self._names: tuple[str, ...] = ()
        # The position and velocity arrays: the reader of their floats each, and where they start.
        self._arrays: tuple = (_NO_FLOATS, 0, _NO_FLOATS, 0)
        self._effort: tuple[int, int] = (0, 0)

    def decode(self, raw: bytes) -> tuple[tuple[str, ...], Sequence[float], Sequence[float], float] | None:
        """(names, position rad, velocity rad/s, header stamp s) of the message, the arrays as
        tuples of Python floats (struct's unpack: a third of np.frombuffer's cost, and the
        pipeline checks Python numbers; numpy views beyond FLOATS_AS_PYTHON values); None if the
        bytes are not little-endian plain CDR of a JointState (decode it another way)."""
        if len(raw) != self._size or self._fixed_of(raw) != self._fixed:
            if not self._learn(raw):
                return None
        sec, nanosec = _STAMP.unpack_from(raw, 4)
        pos, o_pos, vel, o_vel = self._arrays
        return self._names, pos.unpack_from(raw, o_pos), vel.unpack_from(raw, o_vel), sec + nanosec * 1e-9

    def effort(self, raw: bytes) -> np.ndarray:
        """The effort array (N m) of the message decode() read last (empty when it has none)."""
        n, offset = self._effort
        return np.frombuffer(raw, '<f8', n, offset) if n else _NO_EFFORT

    def _learn(self, raw: bytes) -> bool:
        try:
            lay = JointStateLayout.parse(raw)
        except ValueError:
            return False
        runs = lay.fixed_runs(raw)
        # (Two slices at least: itemgetter of one returns the slice, not a tuple of it.)
        self._fixed_of = operator.itemgetter(slice(0, 0), *(slice(a, b) for a, b, _ in runs))
        self._fixed = (b'', *(known for _, _, known in runs))
        self._size, self._names = lay.size, lay.names
        self._arrays = (_float_reader(lay.counts[0]), lay.offsets[0], _float_reader(lay.counts[1]), lay.offsets[1])
        self._effort = (lay.counts[2], lay.offsets[2])
        return True
