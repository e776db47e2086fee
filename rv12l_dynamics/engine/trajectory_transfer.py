"""A received joint_trajectory's bytes to what the node prepares, and that outcome through a pipe.

The node reads its trajectories either itself or through a receiver process
(ros/trajectory_receiver.py) that takes the message, so that the node's process never copies a
big one (taking an 8.8 MB message stalled a 2 ms timer of the same process 19-46 ms, the GIL held
by rmw's copy; one in another process 7-10 ms: bench/bench_take_stall.py). Both call read_trajectory();
the receiver sends its outcome with send() and the node reads it back with OutcomeReader. The
other way, down the receiver's stdin, the node sends the trajectory it made for
joint_trajectory_controller (ControllerTrajectory) for the receiver to publish: publishing 21.6 MB
of CDR held the node's GIL 34-44 ms (bench/bench_big_inputs.py), writing it to a pipe does not.
Nothing here imports ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
import pickle
import struct

import numpy as np

from rv12l_dynamics.engine.messages import CdrError, decode_joint_trajectory
from rv12l_dynamics.engine.trajectory import JointTrajectoryData
from rv12l_dynamics.errors import InputError


@dataclass(frozen=True)
class Unread:
    """A message refused before it became a trajectory (over the byte cap, not CDR of one):
    counted as a rejected input of its topic."""

    reason: str


@dataclass(frozen=True)
class Refused:
    """A trajectory refused while it was read (too many joint names or points): counted as
    a rejected trajectory, as one refused by validation."""

    reason: str


@dataclass(frozen=True)
class Ready:
    """The receiver's first message: it subscribes, messages published from now on reach it."""


@dataclass(frozen=True)
class ControllerTrajectory:
    """The node to its receiver: publish this serialized JointTrajectory (CDR bytes) on the
    joint_trajectory_controller topic. cdr goes out of band (a PickleBuffer: no copy into the
    pickle) and is read back as a memoryview of a buffer of its own."""

    cdr: pickle.PickleBuffer | memoryview


@dataclass(frozen=True)
class PackedTrajectory:
    """A JointTrajectoryData as it goes through the pipe: a few arrays. Per-point sequences
    (points whose arrays differ in length, read one by one) go as all their values and each
    point's count, so that unpickling one is a few copies, not an array per point in one
    call with the GIL held; unpack() (in the worker thread) makes the sequences again."""

    joint_names: tuple[str, ...]
    start_time_s: float
    time_from_start_s: np.ndarray
    fields: tuple  # positions, velocities, accelerations: None, an array, or ('ragged', values, counts)

    @classmethod
    def of(cls, traj: JointTrajectoryData) -> PackedTrajectory:
        def pack(value):
            if value is None or isinstance(value, np.ndarray):
                return value
            rows = [np.asarray(r, dtype=float) for r in value]
            counts = np.array([r.shape[0] for r in rows], dtype=np.int64)
            return ('ragged', np.concatenate(rows) if rows else np.zeros(0), counts)
        return cls(tuple(traj.joint_names), traj.start_time_s, traj.time_from_start_s,
                   tuple(pack(v) for v in (traj.positions, traj.velocities, traj.accelerations)))

    def unpack(self) -> JointTrajectoryData:
        def unpack(value):
            if isinstance(value, tuple):
                _, values, counts = value
                return np.split(values, np.cumsum(counts)[:-1]) if counts.shape[0] else []
            return value
        return JointTrajectoryData(self.joint_names, self.start_time_s, self.time_from_start_s,
                                   *(unpack(v) for v in self.fields))


Outcome = JointTrajectoryData | Unread | Refused


def byte_cap_reason(size_bytes: int, parameter: str, cap_bytes: int) -> str | None:
    """Why a message of size_bytes is refused unread under the cap `parameter`; None: taken."""
    if size_bytes <= cap_bytes:
        return None
    return f'{size_bytes} bytes, more than {parameter} ({cap_bytes})'


def read_trajectory(raw: bytes, *, max_names: int, max_points: int) -> Outcome:
    """The trajectory in a joint_trajectory message's CDR bytes, or why it is refused
    (decode_joint_trajectory's limits: the model's joint count, the point cap)."""
    try:
        return decode_joint_trajectory(raw, max_names=max_names, max_points=max_points)
    except CdrError as err:
        return Unread(f'cannot decode ({err})')
    except InputError as err:
        return Refused(f'trajectory rejected: {err}')


_FRAME = struct.Struct('<QI')  # pickle bytes, out-of-band buffers
_LENGTH = struct.Struct('<Q')


def send(fd: int, outcome: Outcome | Ready | ControllerTrajectory) -> None:
    """Write one outcome to the pipe fd (a trajectory as a PackedTrajectory): a frame header,
    the pickle, then the arrays' bytes as they are (pickle protocol 5, out of band), so the
    reader copies them straight into their buffers."""
    if isinstance(outcome, JointTrajectoryData):
        outcome = PackedTrajectory.of(outcome)
    buffers: list[pickle.PickleBuffer] = []
    head = pickle.dumps(outcome, protocol=5, buffer_callback=buffers.append)
    views = [b.raw() for b in buffers]
    _write_all(fd, _FRAME.pack(len(head), len(views)) + b''.join(_LENGTH.pack(v.nbytes) for v in views) + head)
    for view in views:
        _write_all(fd, view)


def _write_all(fd: int, data) -> None:
    view = memoryview(data).cast('B')
    while view:
        view = view[os.write(fd, view):]


class OutcomeReader:
    """Reads what send() wrote, one outcome at a time, from a pipe's read end.

    The bytes are read with readinto() into buffers made for them: the GIL is released
    during each read, so a reading thread does not hold up the control loop while a
    trajectory of megabytes comes through.

    The pipe is trusted: it is the one to the receiver process this node started (the
    outcome is unpickled).
    """

    def __init__(self, fd: int) -> None:
        self._file = os.fdopen(fd, 'rb', buffering=0)

    def read(self) -> PackedTrajectory | Unread | Refused | Ready | ControllerTrajectory | None:
        """The next outcome as sent (a trajectory packed); None when the writer has closed
        the pipe (or died)."""
        frame = self._exactly(_FRAME.size)
        if frame is None:
            return None
        head_len, n_buffers = _FRAME.unpack(frame)
        lengths = self._exactly(_LENGTH.size * n_buffers) if n_buffers else b''
        head = self._exactly(head_len)
        if lengths is None or head is None:
            return None
        buffers = []
        for (n,) in _LENGTH.iter_unpack(lengths):
            # Not zero-filled (a bytearray is, with the GIL held: its pages faulted in there, 3-5 ms
            # of the node's GIL for a 99 999-point trajectory's 5.6 MB on a loaded 2-core machine,
            # the control loop waiting); numpy's uninitialized buffer is touched by readinto(),
            # the GIL released.
            buf = self._exactly(n, memoryview(np.empty(n, dtype=np.uint8)))
            if buf is None:
                return None
            buffers.append(buf)
        return pickle.loads(head, buffers=buffers)

    def _exactly(self, n: int, buf=None) -> bytearray | memoryview | None:
        """n bytes read into buf (writable, n bytes long; None: a new bytearray); None at the pipe's end."""
        buf = bytearray(n) if buf is None else buf
        view = memoryview(buf)
        while view:
            got = self._file.readinto(view)
            if not got:
                return None
            view = view[got:]
        return buf

    def close(self) -> None:
        self._file.close()
