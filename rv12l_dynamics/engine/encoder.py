"""What torque_node publishes, as the CDR bytes DDS carries and a bag stores: the one encoder
of the node's outputs, used by the node (rclpy publishes bytes as they are) and by replay
(written to the output bag as they are), so the two cannot drift apart.

The messages, little-endian plain CDR (XCDR1, the encapsulation 00 01 00 00 first),
alignment padding zero as rosbags' serializer writes it:
- effort_controller/commands: std_msgs/msg/Float64MultiArray, no layout dims, the command
  joints' torques (N m);
- ~/feedforward: sensor_msgs/msg/JointState stamped with the cycle time: the command joints'
  names, position (rad), velocity (rad/s) and effort (N m) the torques were computed for;
- ~/torque_terms: Float64MultiArray (messages.TORQUE_TERMS rows x joints, N m), its layout
  as messages.torque_terms_layout;
- /diagnostics: diagnostic_msgs/msg/DiagnosticArray of diagnostics.Status.

The per-cycle three are fixed-layout: an OutputEncoder builds their bytes once and patches
the floats (and stamp) in place, for one cycle (the node) or for many at once as numpy rows
(replay). test/test_encoder.py holds the bytes against rosbags' serializer and rclpy's.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.engine.messages import TORQUE_TERMS, SerializedTemplate, torque_terms_layout

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from rv12l_dynamics.engine.diagnostics import Status

ENCAPSULATION = b'\x00\x01\x00\x00'
"""CDR little-endian, plain."""


class Cdr:
    """A little-endian CDR message being written (alignment counted after the encapsulation)."""

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def _align(self, n: int) -> None:
        self.buf += bytes(-(len(self.buf) - 4) % n)

    def u8(self, v: int) -> None:
        self.buf.append(v)

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += struct.pack('<I', v)

    def stamp(self, t_ns: int) -> None:
        """builtin_interfaces/Time (int32 sec, uint32 nanosec) of integer ns, as rclpy's Time.to_msg()."""
        self._align(4)
        self.buf += struct.pack('<iI', *divmod(t_ns, 1_000_000_000))

    def string(self, s: str) -> None:
        b = s.encode('utf-8') + b'\x00'
        self.u32(len(b))
        self.buf += b

    def strings(self, items: Sequence[str]) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def float64s(self, values: Sequence[float] | np.ndarray) -> int:
        """A float64 sequence; returns the offset of its first value (in the message)."""
        values = np.asarray(values, dtype='<f8')
        self.u32(len(values))
        if len(values):
            self._align(8)
        at = len(self.buf)
        self.buf += values.tobytes()
        return at

    def header(self, t_ns: int, frame_id: str = '') -> None:
        self.stamp(t_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def float64_multi_array(data: Sequence[float] | np.ndarray, dims: Sequence[tuple[str, int, int]] = (),
                        data_offset: int = 0) -> tuple[bytes, int]:
    """A std_msgs/msg/Float64MultiArray: (bytes, offset of data[0])."""
    c = Cdr()
    c.u32(len(dims))
    for label, size, stride in dims:
        c.string(label)
        c.u32(size)
        c.u32(stride)
    c.u32(data_offset)
    at = c.float64s(data)
    return c.bytes(), at


def joint_state(t_ns: int, names: Sequence[str], position, velocity, effort, frame_id: str = '') -> tuple[bytes, list[int]]:
    """A sensor_msgs/msg/JointState: (bytes, offsets of position[0], velocity[0], effort[0])."""
    c = Cdr()
    c.header(t_ns, frame_id)
    c.strings(names)
    offsets = [c.float64s(position), c.float64s(velocity), c.float64s(effort)]
    return c.bytes(), offsets


def diagnostic_array(statuses: Iterable[Status], t_ns: int = 0) -> bytes:
    """A diagnostic_msgs/msg/DiagnosticArray of diagnostics.Status, stamped t_ns."""
    statuses = list(statuses)
    c = Cdr()
    c.header(t_ns)
    c.u32(len(statuses))
    for st in statuses:
        c.u8(int(st.level))
        c.string(st.name)
        c.string(st.message)
        c.string(st.hardware_id)
        c.u32(len(st.values))
        for k, v in st.values:
            c.string(k)
            c.string(v)
    return c.bytes()


class OutputEncoder:
    """The three per-cycle messages of the command joints `joints`, as fixed byte layouts.

    For one cycle, `templates()` gives SerializedTemplates whose numpy views are written in
    place (the node: no allocation per cycle); `cycles()` encodes many cycles at once.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)
        n = self.n = len(self.joints)
        zeros = np.zeros(n)
        self.effort_bytes, self.effort_at = float64_multi_array(zeros)
        self.terms_bytes, self.terms_at = float64_multi_array(np.zeros(len(TORQUE_TERMS) * n),
                                                              torque_terms_layout(self.joints))
        self.feedforward_bytes, self.feedforward_at = joint_state(0, self.joints, zeros, zeros, zeros)

    def effort(self, tau_nm: np.ndarray) -> bytes:
        return self._patched(self.effort_bytes, [(self.effort_at, tau_nm)])

    def feedforward(self, t_ns: int, q_rad: np.ndarray, qd_rad_s: np.ndarray, tau_nm: np.ndarray) -> bytes:
        raw = bytearray(self._patched(self.feedforward_bytes, zip(self.feedforward_at, (q_rad, qd_rad_s, tau_nm))))
        struct.pack_into('<iI', raw, 4, *divmod(t_ns, 1_000_000_000))
        return bytes(raw)

    def terms(self, terms_nm: np.ndarray) -> bytes:
        """terms_nm: (len(TORQUE_TERMS), n) rows in TORQUE_TERMS order."""
        return self._patched(self.terms_bytes, [(self.terms_at, np.ravel(terms_nm))])

    @staticmethod
    def _patched(template: bytes, fields) -> bytes:
        raw = bytearray(template)
        for at, values in fields:
            v = np.asarray(values, dtype='<f8')
            raw[at:at + 8 * len(v)] = v.tobytes()
        return bytes(raw)

    def templates(self) -> tuple[SerializedTemplate, SerializedTemplate, SerializedTemplate]:
        """(effort, feedforward, terms) templates, patched in place through their `arrays`
        (effort: [tau]; feedforward: [q, qd, tau] and set_stamp_ns; terms: [the 4 x n rows, flat])."""
        n = self.n
        return (SerializedTemplate.at(self.effort_bytes, [(self.effort_at, n)]),
                SerializedTemplate.at(self.feedforward_bytes, [(a, n) for a in self.feedforward_at], stamp=True),
                SerializedTemplate.at(self.terms_bytes, [(self.terms_at, len(TORQUE_TERMS) * n)]))

    def cycles(self, t_ns: np.ndarray, tau_nm: np.ndarray, q_rad: np.ndarray, qd_rad_s: np.ndarray,
               terms_nm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(effort, feedforward, torque_terms) of N cycles as (N, message length) uint8 rows;
        terms_nm (N, len(TORQUE_TERMS), n)."""
        rows, n = len(t_ns), self.n

        def filled(template: bytes) -> np.ndarray:
            out = np.empty((rows, len(template)), dtype=np.uint8)
            out[:] = np.frombuffer(template, dtype=np.uint8)
            return out

        eff = filled(self.effort_bytes)
        eff[:, self.effort_at:self.effort_at + 8 * n].view('<f8')[:] = tau_nm
        trm = filled(self.terms_bytes)
        k = len(TORQUE_TERMS) * n
        trm[:, self.terms_at:self.terms_at + 8 * k].view('<f8')[:] = np.asarray(terms_nm).reshape(rows, k)
        ff = filled(self.feedforward_bytes)
        sec, nsec = np.divmod(np.asarray(t_ns, dtype=np.int64), 1_000_000_000)
        ff[:, 4:8].view('<i4')[:, 0] = sec
        ff[:, 8:12].view('<u4')[:, 0] = nsec
        for arr, at in zip((q_rad, qd_rad_s, tau_nm), self.feedforward_at):
            ff[:, at:at + 8 * n].view('<f8')[:] = arr
        return eff, ff, trm
