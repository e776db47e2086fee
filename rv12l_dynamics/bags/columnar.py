"""Columnar fast path of bag replay: the same output bag, summary and events as the
one-message-at-a-time path of replay.py, for the regular stretches of a bag.

A *block* is a run of consecutive joint_states messages with one fixed CDR layout (the
same joint names, frame_id and array lengths, little-endian), finite values, and stamps the
pipeline accepts. The cycles between a block's messages go through the engine in batches:
the messages are decoded with numpy at fixed offsets, the trajectory is sampled for every
cycle time at once (TrajectorySampler.sample_block), the dynamics are the batched calls
(InverseDynamics.terms_batch), the jump checks are the detector's own block check
(JumpDetector.update_block, carrying its state), or for the cycles a trajectory's preview
covers, the preview's events; the output messages are encoded many at a time
(engine/encoder.py) and written many at a time (bags/writer.py).

The cycles where the pipeline itself decides something go through it one at a time
(`Replayer.cycle`, i.e. TorquePipeline.cycle, the diagnostics schedule): the first cycle of
a block, every /diagnostics period, stale inputs, a trajectory outside its active phase
where that matters, a classified trajectory step, non-finite results, the start of a clamp,
where a preview starts or stops serving, and every cycle with a jump event. The pipeline
computes the others a block at a time and sets its own state as they leave it
(TorquePipeline.command_block, commit_block); this module decodes, calls it and writes. A
block's tool_wrench messages are in it (the wrench each cycle sees, held since its message,
is a per-row input to the batched dynamics). Messages outside blocks (trajectories,
irregular messages) go through the general path one by one.

Everything here is checked against the general path, byte for byte, in test/test_columnar.py.
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass
from itertools import islice
import math
from operator import itemgetter
import struct
from time import perf_counter
from typing import TYPE_CHECKING, Any

import numpy as np

from rv12l_dynamics.bags.replay import FLOAT_ARRAY, INPUTS, JOINT_STATE, WRENCH
from rv12l_dynamics.engine.messages import TORQUE_TERMS, JointStateLayout

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.bags.replay import Replayer

class NotColumnar(Exception):
    """This bag or block cannot take the fast path (the general path is used)."""


# -- CDR layouts ----------------------------------------------------------------------------

def _align(pos: int, n: int) -> int:
    return (pos + n - 1) & ~(n - 1)


def _layout(raw: bytes | memoryview) -> JointStateLayout:
    try:
        return JointStateLayout.parse(raw)
    except ValueError as err:
        raise NotColumnar(str(err)) from None


@dataclass
class JointStateColumns:
    """Decoded joint_states of one layout: row i is message i (only where ok[i])."""

    layout: JointStateLayout
    ok: np.ndarray  # bool (N,): the message has this layout and finite values
    sec: np.ndarray  # int64 (N,)
    nanosec: np.ndarray  # int64 (N,)
    position: np.ndarray  # (N, len(names))
    velocity: np.ndarray  # (N, len(names)) or (N, 0)


def _fixed_bytes_match(buf: np.ndarray, layout: JointStateLayout) -> np.ndarray:
    """Per row of `buf` (m, layout.size): all the bytes every message of `layout` shares
    (layout.meaningful) are the template's."""
    tmpl = np.frombuffer(_template_bytes(layout), dtype=np.uint8)
    # The meaningful bytes only: Fast-CDR leaves padding uninitialised in what rclpy serializes.
    mask = np.frombuffer(layout.meaningful, dtype=np.uint8).astype(bool)
    if not len(buf):
        return np.zeros(0, dtype=bool)
    if layout.size % 8 == 0:
        # eight bytes at a time: (row ^ template) & mask is zero where they match
        words = buf.view('<u8')
        diff = (words ^ tmpl.view('<u8')) & np.where(mask, 0xFF, 0).astype(np.uint8).view('<u8')
        return ~diff.any(axis=1)
    edges = np.flatnonzero(np.diff(np.concatenate([[False], mask, [False]]).astype(np.int8)))
    good = np.ones(len(buf), dtype=bool)
    for lo, hi in zip(edges[::2].tolist(), edges[1::2].tolist()):
        good &= (buf[:, lo:hi] == tmpl[lo:hi]).all(axis=1)
    return good


def decode_joint_states(raws: Sequence[bytes | memoryview], layout: JointStateLayout) -> JointStateColumns:
    """Decode every message of `raws` that has exactly `layout` (others: ok False)."""
    n = len(raws)
    size = layout.size
    same = np.fromiter(map(len, raws), dtype=np.int64, count=n) == size
    every = bool(same.all())
    rows = np.flatnonzero(same)
    picked = raws if every else [raws[i] for i in rows.tolist()]
    buf = np.frombuffer(b''.join(picked), dtype=np.uint8).reshape(len(rows), size)
    good = _fixed_bytes_match(buf, layout)
    k = len(layout.names)
    npos, nvel, _ = layout.counts

    def column(part: np.ndarray, width: int, dtype) -> np.ndarray:
        """Rows of `part` at their messages (zero for the others)."""
        if every:
            return part
        out = np.zeros((n, width) if width >= 0 else n, dtype=dtype)
        out[rows] = part
        return out

    sec = column(buf[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64), -1, np.int64)
    nsec = column(buf[:, 8:12].copy().view('<u4')[:, 0].astype(np.int64), -1, np.int64)
    if npos:
        o = layout.offsets[0]
        pos = column(buf[:, o:o + 8 * npos].copy().view('<f8'), k, np.float64)
    else:
        pos = np.zeros((n, k))
    if nvel:
        o = layout.offsets[1]
        vel = column(buf[:, o:o + 8 * nvel].copy().view('<f8'), k, np.float64)
    else:
        vel = np.zeros((n, 0))
    ok = column(good, -1, bool)
    ok = ok & np.isfinite(pos).all(axis=1)
    if nvel:
        ok &= np.isfinite(vel).all(axis=1)
    return JointStateColumns(layout, ok, sec, nsec, pos, vel)


def decode_trajectory(raw: bytes | memoryview):
    """A little-endian CDR trajectory_msgs/JointTrajectory as messages.trajectory_data()
    makes it, when every point has the same array lengths (positions given; velocities,
    accelerations each on all points or none; one per joint name); else None."""
    from rv12l_dynamics.engine.trajectory import JointTrajectoryData

    raw = bytes(raw)
    if len(raw) < 16 or raw[:4] != b'\x00\x01\x00\x00':
        return None
    body = 4
    try:
        def u32(pos: int) -> tuple[int, int]:
            pos = body + _align(pos - body, 4)
            if pos + 4 > len(raw):
                raise ValueError('truncated')
            return struct.unpack_from('<I', raw, pos)[0], pos + 4

        def string(pos: int) -> tuple[str, int]:
            n, pos = u32(pos)
            if n < 1 or pos + n > len(raw) or raw[pos + n - 1] != 0:
                raise ValueError('bad string')
            return raw[pos:pos + n - 1].decode('utf-8'), pos + n

        sec, nsec = struct.unpack_from('<iI', raw, body)
        _frame, pos = string(body + 8)
        count, pos = u32(pos)
        names = []
        for _ in range(count):
            name, pos = string(pos)
            names.append(name)
        n_points, pos = u32(pos)
        if n_points == 0:
            return None
        k = len(names)
        # A point's layout depends only on where it starts modulo 8 (the float64 alignment):
        # (count offsets, float offsets, time offset, size) for both phases, from the first
        # point's counts; every point must then carry those counts.
        first_counts = []
        p = pos
        for _ in range(4):  # positions, velocities, accelerations, effort
            n, p = u32(p)
            first_counts.append(n)
            if n:
                p = body + _align(p - body, 8)
            p += 8 * n
        counts = first_counts
        if counts[0] != k or counts[1] not in (0, k) or counts[2] not in (0, k):
            return None

        def layout(phase: int):
            p = phase
            cnt, flt = [], []
            for n in counts:
                p = _align(p, 4)
                cnt.append(p - phase)
                p += 4
                if n:
                    p = _align(p, 8)
                flt.append(p - phase)
                p += 8 * n
            p = _align(p, 4)
            return cnt, flt, p - phase, p + 8 - phase

        layouts = {ph: layout(ph) for ph in (0, 4)}
        starts = np.empty(n_points, dtype=np.int64)
        phases = np.empty(n_points, dtype=np.int64)
        p = pos - body
        if p % 4:
            return None
        for i in range(n_points):
            ph = p % 8
            starts[i] = p
            phases[i] = ph
            p += layouts[ph][3]
        if p + body != len(raw):
            return None
        buf = np.frombuffer(raw, dtype=np.uint8)[body:]

        def gather(field: int, width: int, which: int) -> np.ndarray:
            rel = np.array([layouts[0][which][field] if which < 2 else layouts[0][2],
                            layouts[4][which][field] if which < 2 else layouts[4][2]])
            at = starts + rel[phases // 4]
            return buf[at[:, None] + np.arange(width)]

        for f, n in enumerate(counts):
            got = gather(f, 4, 0).copy().view('<u4')[:, 0]
            if not (got == n).all():
                return None
        pos_arr, vel, acc = (gather(f, 8 * counts[f], 1).copy().view('<f8') if counts[f] else None
                             for f in range(3))
        t = gather(0, 8, 2).copy()
        t_sec = t[:, :4].copy().view('<i4')[:, 0].astype(np.float64)
        t_nsec = t[:, 4:].copy().view('<u4')[:, 0].astype(np.float64)
    except (ValueError, UnicodeDecodeError, struct.error):
        return None
    # messages.trajectory_data: stamp_s() per point (sec + nanosec * 1e-9), the arrays per point
    return JointTrajectoryData(
        joint_names=tuple(names), start_time_s=sec + nsec * 1e-9,
        time_from_start_s=t_sec + t_nsec * 1e-9, positions=pos_arr,
        velocities=vel, accelerations=acc)


def _template_bytes(layout: JointStateLayout) -> bytes:
    """A message of `layout` with zero stamp and floats (rosbags' zero padding)."""
    out = bytearray(layout.size)
    out[0:4] = b'\x00\x01\x00\x00'
    pos = 12

    def put_u32(p: int, v: int) -> int:
        p = 4 + _align(p - 4, 4)
        struct.pack_into('<I', out, p, v)
        return p + 4

    def put_str(p: int, s: str) -> int:
        b = s.encode('utf-8') + b'\x00'
        p = put_u32(p, len(b))
        out[p:p + len(b)] = b
        return p + len(b)

    pos = put_str(pos, layout.frame_id)
    pos = put_u32(pos, len(layout.names))
    for s in layout.names:
        pos = put_str(pos, s)
    for n, off in zip(layout.counts, layout.offsets):
        pos = put_u32(pos, n)
        pos = off + 8 * n
    return bytes(out)


# -- vectorised pieces of the pipeline -------------------------------------------------------

def _stamps(sec: np.ndarray, nanosec: np.ndarray) -> np.ndarray:
    """messages.stamp_s of header stamps: sec + nanosec * 1e-9 (int + float, as floats), s."""
    return sec.astype(np.float64) + nanosec.astype(np.float64) * 1e-9


def _first_at_or_after(idx: np.ndarray, p: int) -> int:
    """First element of sorted `idx` >= p, or a large number."""
    i = bisect_left(idx, p) if isinstance(idx, list) else int(np.searchsorted(idx, p))
    return int(idx[i]) if i < len(idx) else 1 << 62


class ColumnarRunner:
    """Runs a bag's messages through a Replayer with the fast path for regular blocks.

    Use through replay.replay_bag (ReplayOptions.columnar); `stats` counts what went where.
    """

    def __init__(self, rep: Replayer, out, with_inputs: bool) -> None:
        if rep.triggered:
            raise NotColumnar('cycle_trigger "joint_states"')
        self.rep = rep
        self.out = out
        self.with_inputs = with_inputs
        p = rep.pipeline
        self.p = p
        self.det = p.detector
        if p.robot.nq != len(p.robot.joint_names):
            raise NotColumnar('model with nq != joints')
        self.dyn = p.dynamics
        self.encoder = rep.encoder
        self.stats = {'fast_cycles': 0, 'general_cycles': 0, 'blocks': 0, 'general_messages': 0,
                      'resumed': 0, 'rechecked': 0}
        self.seconds = dict.fromkeys(('read', 'decode', 'sample', 'dynamics', 'screen', 'detector', 'encode',
                                      'write', 'general'), 0.0)
        """Wall time (s) per part of the fast path, for the benchmark's profile."""
        self.layout: JointStateLayout | None = None
        from rv12l_dynamics.engine.evaluation import Engine

        cfg = p.config
        self.engine = Engine(p.robot, self.det.thresholds, effort_limits_nm=cfg.effort_limits_nm,
                             clamp_efforts=cfg.clamp_efforts)
        # (first cycle, end, the cycles with events, their CheckedSample by cycle, the state left at
        # the end) of the stretch _detect evaluated
        self.evaluated = None

    # -- writing --

    def _conn_ids(self) -> tuple[Any, Any, Any]:
        o, topics = self.out, self.rep.topic_ns
        return (o.connection(topics['effort_controller/commands'], FLOAT_ARRAY),
                o.connection(topics['~/feedforward'], JOINT_STATE),
                o.connection(topics['~/torque_terms'], FLOAT_ARRAY))

    def _write_with_inputs(self, conns: Sequence[Any], c: np.ndarray, arrays: Sequence[np.ndarray],
                           inputs: list[tuple[str, int, Any]], due: list[bool] | None = None) -> None:
        parts = []
        n = len(c)
        for arr in arrays:
            buf, ln = arr.tobytes(), arr.shape[1]
            parts.append([buf[k * ln:(k + 1) * ln] for k in range(n)])
        before = np.searchsorted(c, np.fromiter((m[1] for m in inputs), dtype=np.int64, count=len(inputs)),
                                 side='left').tolist()
        t_list = c.tolist()
        rows: list = []
        m = 0
        for k in range(n):
            while m < len(inputs) and before[m] <= k:
                topic, t_in, raw = inputs[m]
                rows.append((self._input_conn(topic), t_in, raw))
                m += 1
            for j, (conn, part) in enumerate(zip(conns, parts)):
                if j == 0 or due is None or due[k]:
                    rows.append((conn, t_list[k], part[k]))
        for topic, t_in, raw in inputs[m:]:
            rows.append((self._input_conn(topic), t_in, raw))
        self.out.write_rows(rows)

    def _input_conn(self, topic: str):
        return self.out.connection(topic, INPUTS[self.topics[topic]])

    # -- the bag --

    def run(self, messages, topics: dict[str, str], loop) -> Exception | None:
        """Replay `messages` ((topic, log ns, raw) in log order; topics: bag topic -> input
        name), CHUNK_MESSAGES at a time; `loop` is replay's general per-message loop (its
        message(), read, last_ns, progress). Returns the exception the message iterator
        raised (a damaged bag: what came before it is replayed), or None."""
        self.loop = loop
        it = iter(messages)
        err = None
        done = False
        pending: list = []
        while True:
            t = perf_counter()
            if not done:
                want = max(0, CHUNK_MESSAGES + 1 - len(pending))
                have = len(pending)
                try:
                    # list.extend keeps what the iterator gave before it raised
                    pending.extend(islice(it, want))
                except Exception as e:  # noqa: BLE001 - whatever the storage layer raises
                    err, done = e, True
                else:
                    done = len(pending) - have < want
            self.seconds['read'] += perf_counter() - t
            if not pending:
                return err
            # Keep one message back: the cycles before it belong to this chunk.
            n_proc = len(pending) if done else len(pending) - 1
            self._chunk(pending, n_proc, topics)
            pending = pending[n_proc:]
            if done and not pending:
                return err

    def _chunk(self, msgs: list, n: int, topics: dict[str, str]) -> None:
        """Messages [0, n) of msgs; msgs[n], if there, is the next one (not yet fed)."""
        loop = self.loop
        self.msgs = msgs
        self.topics = topics
        self.t_ns = np.fromiter(map(itemgetter(1), msgs), dtype=np.int64, count=len(msgs))
        ok = np.zeros(n, dtype=bool)
        names = [topics[m[0]] for m in islice(msgs, n)]
        self.is_js = np.fromiter((x == 'joint_states' for x in names), dtype=bool, count=n)
        self.q = self.qd = self.stamp = self.wrench = None
        t = perf_counter()
        js = np.flatnonzero(self.is_js).tolist()
        if js:
            try:
                self._decode(js, ok, loop)
            except NotColumnar:
                ok[:] = False
        wr = [i for i, x in enumerate(names) if x == 'tool_wrench']
        if wr and self.q is not None:
            try:
                self._decode_wrenches(wr, ok, loop)
            except NotColumnar:
                ok[wr] = False
        self.seconds['decode'] += perf_counter() - t
        bad = np.flatnonzero(~ok)
        i = 0
        while i < n:
            if ok[i] and self.is_js[i] and self.rep.t0_ns is not None:
                k = int(np.searchsorted(bad, i))
                j = int(bad[k]) if k < len(bad) else n
                j = min(j, i + BLOCK_MESSAGES)
                i = self._block(i, j)
            else:
                t = perf_counter()
                topic, t_ns, raw = msgs[i]
                data = decode_trajectory(raw) if topics[topic] == 'joint_trajectory' else None
                loop.message(topic, t_ns, raw, data)
                self.seconds['general'] += perf_counter() - t
                self.stats['general_messages'] += 1
                i += 1

    def _decode(self, js: list[int], ok: np.ndarray, loop) -> None:
        from rv12l_dynamics.engine.pipeline import beyond_limits

        msgs = self.msgs
        first = msgs[js[0]][2]
        layout = _layout(first)
        arm = set(self.p.robot.joint_names)
        for i in js[1:16]:  # another device's joint_states first (a positioner's): the arm's layout
            if arm.intersection(layout.names):
                break
            first = msgs[i][2]
            layout = _layout(first)
        names = layout.names
        npos, nvel, neff = layout.counts
        if npos != len(names) or nvel not in (0, len(names)):
            raise NotColumnar('array lengths do not match the names')
        if neff and self.rep.contact is not None:
            # The torque residual is supervised message by message (Replayer.feed), as the node does.
            raise NotColumnar('joint_states carry efforts: the torque residual is supervised')
        try:
            idx = self.p.robot.index_of(names)
        except Exception as err:  # noqa: BLE001 - InputError: the general path rejects them
            raise NotColumnar(str(err)) from err
        # The layout must agree with rosbags' own decoding of the first message.
        ref = loop.stream.deserialize(first, JOINT_STATE)
        cols = decode_joint_states([first], layout)
        if (tuple(ref.name) != names or ref.header.frame_id != layout.frame_id
                or np.asarray(ref.position, dtype=float).tobytes() != cols.position[0].tobytes()
                or (nvel and np.asarray(ref.velocity, dtype=float).tobytes() != cols.velocity[0].tobytes())
                or (ref.header.stamp.sec, ref.header.stamp.nanosec) != (int(cols.sec[0]), int(cols.nanosec[0]))):
            raise NotColumnar('columnar decoding disagrees with rosbags')
        cols = decode_joint_states(list(map(itemgetter(2), map(msgs.__getitem__, js))), layout)
        rows = np.asarray(js, dtype=np.int64)
        ok[rows] = cols.ok
        n = len(msgs)
        self.q = np.zeros((n, self.p.robot.nq))
        self.qd = np.zeros((n, self.p.robot.nq))
        self.stamp = np.zeros(n)
        self.q[rows] = cols.position[:, idx]
        # Positions far beyond the limits are rejected by the pipeline: the general path.
        lim = self.p.robot.limits
        ok[rows] &= ~beyond_limits(self.q[rows], lim.lower_rad, lim.upper_rad,
                                   self.p.config.joint_state_limit_margin_rad).any(axis=1)
        if nvel:
            self.qd[rows] = cols.velocity[:, idx]
        self.stamp[rows] = _stamps(cols.sec, cols.nanosec)
        self.layout, self.names_key, self.names_idx = layout, names, idx

    def _decode_wrenches(self, wr: list[int], ok: np.ndarray, loop) -> None:
        """The chunk's geometry_msgs/WrenchStamped of the first one's frame_id (the others: the
        general path), into self.wrench (n, 6) (N, N m) and self.stamp."""
        msgs = self.msgs
        first = bytes(msgs[wr[0]][2])
        if len(first) < 16 or first[:4] != b'\x00\x01\x00\x00':
            raise NotColumnar('not little-endian plain CDR')
        n_frame = struct.unpack_from('<I', first, 12)[0]
        end = 16 + n_frame
        off = 4 + _align(end - 4, 8)
        if n_frame < 1 or off + 48 > len(first) or first[end - 1] != 0:
            raise NotColumnar('not a WrenchStamped')
        frame_id = first[16:end - 1].decode('utf-8', 'replace')
        if self.p.wrench_frame_for(frame_id) is None:
            raise NotColumnar('wrench frame_id neither the tool nor the base link: the general path rejects it')
        self.wrench_frame_id = frame_id
        size = len(first)
        raws = [msgs[i][2] for i in wr]
        same = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws)) == size
        rows = np.asarray(wr, dtype=np.int64)[same]
        buf = np.frombuffer(b''.join(r for r, s_ in zip(raws, same.tolist()) if s_), dtype=np.uint8).reshape(-1, size)
        head = np.frombuffer(first, dtype=np.uint8)
        good = (buf[:, :4] == head[:4]).all(1) & (buf[:, 12:end] == head[12:end]).all(1)
        w = buf[:, off:off + 48].copy().view('<f8')
        good &= np.isfinite(w).all(1)
        sec = buf[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64)
        nsec = buf[:, 8:12].copy().view('<u4')[:, 0].astype(np.int64)
        ref = loop.stream.deserialize(first, WRENCH)
        f, m = ref.wrench.force, ref.wrench.torque
        if (ref.header.frame_id != frame_id or np.array([f.x, f.y, f.z, m.x, m.y, m.z]).tobytes() != w[0].tobytes()
                or (ref.header.stamp.sec, ref.header.stamp.nanosec) != (int(sec[0]), int(nsec[0]))):
            raise NotColumnar('columnar decoding of the wrench disagrees with rosbags')
        self.wrench = np.zeros((len(msgs), 6))
        self.wrench[rows] = w
        self.stamp[rows] = _stamps(sec, nsec)
        ok[rows] = good

    # -- one block of regular joint_states --

    def _block(self, i: int, j: int) -> int:
        """Feed messages [i, j) (regular joint_states and wrenches, i a joint_states) and run
        the cycles before message j (to the end when j is the last); returns the next message
        index."""
        rep, p, loop = self.rep, self.p, self.loop
        rep.run_until(int(self.t_ns[i]))
        js = np.flatnonzero(self.is_js[i:j]) + i
        r = p.accepts_joint_states(self.stamp[js], self.t_ns[js] * 1e-9)
        if r == 0:
            loop.message(*self.msgs[i])
            self.stats['general_messages'] += 1
            return i + 1
        if r < len(js):
            j = int(js[r])
            js = js[:r]
        wr = np.flatnonzero(~self.is_js[i:j]) + i
        self.frame = p.wrench_frame_for(self.wrench_frame_id) if len(wr) else None
        if len(wr) and p.wrench_arrival_s > -math.inf and self.frame != p.wrench_frame:
            j = int(wr[0])  # a wrench in another frame than the one held: that one goes through the general path
        self.stats['blocks'] += 1
        self.block_i = i
        self.fed = i - 1  # last message of the block fed to the pipeline
        # The block's cycles: before message j, or when j is the end, up to and including the
        # first at or after the last message (Replayer.finish).
        t0, period = rep.t0_ns, rep.period_ns
        t_msg = self.t_ns[i:j]
        last = int(t_msg[-1])
        limit = int(self.t_ns[j]) if j < len(self.msgs) else last
        k_hi = rep.k + math.ceil((limit - rep.cycle_ns(rep.k)) / period) + 3
        ks = np.arange(rep.k, max(k_hi, rep.k + 1), dtype=np.int64)
        c = t0 + np.rint(ks * period).astype(np.int64)
        if j < len(self.msgs):
            c = c[c < limit]
        else:
            stop = int(np.searchsorted(c, last, side='left'))  # first cycle at or after the last input
            c = c[:stop + 1]
        if len(c):
            self._cycles(c, i, j, js)
        self._sync_inputs(j - 1)
        return j

    def _held(self, c: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Per cycle time c (ns), the last of the chunk's messages `rows` logged at or before it
        (-1: none)."""
        at = np.searchsorted(self.t_ns[rows], c, side='right') - 1
        return np.where(at >= 0, rows[np.maximum(at, 0)], -1)

    def _cycles(self, c: np.ndarray, i: int, j: int, js: np.ndarray) -> None:
        rep, p, det = self.rep, self.p, self.det
        N = len(c)
        nowc = c * 1e-9
        self.mi = np.searchsorted(self.t_ns[i:j], c, side='right') - 1  # message (block index) each cycle sees
        sj = self._held(c, js)
        now_m = self.t_ns * 1e-9
        wr = np.flatnonzero(~self.is_js[i:j]) + i
        w = w_st = w_arr = None
        if len(wr) or p.wrench_arrival_s > -math.inf:
            sw = self._held(c, wr) if len(wr) else np.full(N, -1)
            before = sw < 0  # the wrench the pipeline holds from before the block
            w = np.where(before[:, None], p.wrench, self.wrench[sw] if len(wr) else 0.0)
            w_st = np.where(before, p.wrench_stamp_s, self.stamp[sw] if len(wr) else 0.0)
            w_arr = np.where(before, p.wrench_arrival_s, now_m[sw] if len(wr) else 0.0)
        t = perf_counter()
        cb = p.command_block(nowc, self.q[sj], self.qd[sj], self.stamp[sj], now_m[sj], w, w_st, w_arr,
                             wrench_frame=self.frame if len(wr) else None)
        self.seconds['dynamics'] += perf_counter() - t
        self.cb, self.c = cb, c
        static = np.flatnonzero(cb.special)
        sched = rep.schedule
        force = False
        self.evaluated = None
        pos = 0
        q, tau, use, served = cb.q_rad, cb.tau_rnea_nm, cb.use, cb.served
        while pos < N:
            s = pos if force else self._next_special(pos, static, nowc, cb.any_clamped, sched)
            if s > pos:
                s = self._detect(pos, s)
            if s > pos:
                self._commit(pos, s)
            if s >= N:
                break
            t = perf_counter()
            self._sync_inputs(i + int(self.mi[s]))
            # The pipeline takes the block's breakdown of the cycle's sample, and at a cycle with
            # events the stretch's evaluation's check of it (each if it is the cycle's sample,
            # the check if from the state the detector stands in).
            ev = self.evaluated
            rep.cycle(int(c[s]), None if ev is None else ev[3].get(s), cb.computed(s))
            rep.k += 1
            self.seconds['general'] += perf_counter() - t
            self.stats['general_cycles'] += 1
            last, st = p.last, det.state
            checked = (st.t_q == nowc[s] and st.t_tau == nowc[s] and st.tau_prev.tobytes() == tau[s].tobytes())
            force = not (last.publish and last.source == ('trajectory' if use[s] else 'measured')
                         and last.q_rad.tobytes() == q[s].tobytes() and last.predicted == (served[s] >= 0)
                         and (last.predicted or checked))
            ev = self.evaluated
            if force or ev is None or s not in ev[2]:
                # The stretch's evaluation holds what the detector does only through its own events.
                self.evaluated = None
            if force and last.publish and last.source in ('trajectory', 'measured') and not p.stale and (
                    last.q_rad.tobytes() != q[s].tobytes() or last.tau_nm.tobytes() != cb.tau_nm[s].tobytes()):
                self.stats['mismatches'] = self.stats.get('mismatches', 0) + 1
            pos = s + 1

    def _next_special(self, pos: int, static: np.ndarray, nowc: np.ndarray, any_cl: np.ndarray, sched) -> int:
        """The next cycle from `pos` on that the pipeline itself must run: one of `static`,
        a /diagnostics period, a clamp that starts."""
        if sched.next_s is None or nowc[pos] < sched.next_s - sched.period_s:
            return pos
        if sched.clamp_starts(bool(any_cl[pos])):
            return pos
        best = min(_first_at_or_after(static, pos), int(np.searchsorted(nowc, sched.next_s, side='left')))
        return max(best, pos)

    def _detect(self, a: int, b: int) -> int:
        """The jump checks of cycles [a, b) of the block by the detector's own block check
        (JumpDetector.update_block, the node's per-cycle check batched), up to the first
        cycle with an event, whose index is returned (it is the pipeline's: its statuses go
        out), else b. Where the events are is found once per stretch, by the engine's
        evaluation of it from the detector's state (on its own detector)."""
        det, cb = self.det, self.cb
        nowc = cb.now_s
        gen = int(cb.served[a])
        if gen >= 0:
            return a + self.p.served_block(gen, nowc[a:b])
        t = perf_counter()
        q, qd, qdd, tau = cb.q_rad, cb.qd_rad_s, cb.qdd_rad_s2, cb.tau_rnea_nm
        if self.evaluated is None or not (self.evaluated[0] <= a and b <= self.evaluated[1]):
            sl = slice(a, b)
            ev = self.engine.evaluate(nowc[sl], q[sl], qd[sl], qdd[sl], det.state.copy(), tau_rnea_nm=tau[sl],
                                      at_events=True)
            rows = np.unique(np.fromiter((e.index - ev.first_index for e in ev.events), dtype=np.int64,
                                         count=len(ev.events))) + a
            if not len(rows):
                # No event: the same checks from the same state leave the state the detector's
                # own would, which takes it (its state goes in and out of a block).
                det.state = ev.state
                self.evaluated = None
                self.seconds['detector'] += perf_counter() - t
                return b
            self.evaluated = (a, b, rows, {a + k: checked for k, checked in ev.checked().items()}, ev.state)
        start, stop, rows, around, left = self.evaluated
        end = min(b, _first_at_or_after(rows, a))
        if end > a:
            # The detector stands where the evaluation stood (at its start, or after an event's
            # cycle that left the state the evaluation's check of that row left): the stretch up
            # to the next event leaves the evaluation's state before that event, and the one
            # after the last event the state the evaluation left at its end; their samples need
            # no second check. Elsewhere (a stretch cut by a diagnostics period, a cycle the
            # pipeline ran that the evaluation did not see), the detector checks them.
            resumes = a == start or (a - 1 in around and det.state.resumes_like(around[a - 1].after))
            if resumes and end in around:
                det.state = around[end].before.with_tallies_of(det.state)
                self.stats['resumed'] += 1
            elif resumes and end == stop:
                det.state = left.with_tallies_of(det.state)
                self.stats['resumed'] += 1
            else:
                self.stats['rechecked'] += 1
                sl = slice(a, end)
                events = det.update_block(nowc[sl], q[sl], qd[sl], qdd[sl], tau[sl])
                if events:
                    raise RuntimeError(f'columnar replay: the detector found {events[0].kind.value} at '
                                       f't={events[0].t_s:.6f} s, where the engine\'s evaluation found none')
        self.seconds['detector'] += perf_counter() - t
        return end

    def _sync_inputs(self, upto: int, write: bool = True) -> list[tuple[str, int, Any]]:
        """Feed the block's messages up to index `upto` as Replayer.feed would (all accepted);
        with_inputs, write them (or, write False, return them for the caller to write)."""
        if upto <= self.fed:
            return []
        a, b = self.fed + 1, upto
        p, rep, loop = self.p, self.rep, self.loop
        sl = slice(a, b + 1)
        now = self.t_ns[sl] * 1e-9
        js = self.is_js[sl]
        inputs = rep.summary.inputs
        if js.all():
            p.take_joint_states(self.names_key, self.q[sl], self.qd[sl], self.stamp[sl], now)
            inputs['joint_states'] += len(now)
        else:
            rows = np.flatnonzero(js) + a
            if len(rows):
                p.take_joint_states(self.names_key, self.q[rows], self.qd[rows], self.stamp[rows], now[rows - a])
            wr = np.flatnonzero(~js) + a
            p.take_wrenches(self.wrench_frame_id, self.wrench[wr], self.stamp[wr], now[wr - a])
            inputs['joint_states'] += len(rows)
            inputs['tool_wrench'] += len(wr)
        fed = []
        if self.out is not None and self.with_inputs:
            fed = self.msgs[a:b + 1]
            if write:
                self.out.write_rows([(self._input_conn(m[0]), m[1], m[2]) for m in fed])
                fed = []
        t_b = int(self.t_ns[b])
        loop.read += b - a + 1
        loop.last_ns = t_b
        loop.progress.update(t_b)
        self.fed = b
        return fed

    def _commit(self, a: int, b: int) -> None:
        """Cycles [a, b) of the current block, none of which can raise an event, a status or
        a state change beyond what TorquePipeline.commit_block sets."""
        rep, cb = self.rep, self.cb
        inputs = self._sync_inputs(self.block_i + int(self.mi[b - 1]), write=False)
        n = b - a
        L = b - 1
        sl = slice(a, b)
        c = self.c[sl]
        q, qd, qdd, tau_out = cb.q_rad, cb.qd_rad_s, cb.qdd_rad_s2, cb.tau_nm
        terms = cb.terms
        idx = rep.idx
        tau_cmd = tau_out[sl][:, idx]
        terms_cmd = np.stack([terms[name][sl][:, idx] for name in TORQUE_TERMS], axis=1)
        if self.out is not None:
            t_enc = perf_counter()
            arrays = self.encoder.cycles(c, tau_cmd, q[sl][:, idx], qd[sl][:, idx], terms_cmd)
            conns = self._conn_ids()
            # Replayer._publish: ~/feedforward and ~/torque_terms when the state schedule says
            # so (every cycle at state_publish_rate_hz 0), asked once per published cycle.
            sched = getattr(rep, 'state_schedule', None)
            due = None
            if sched is not None and sched.period_s != 0.0:
                due = [sched.due(x) for x in (c * 1e-9).tolist()]
                if all(due):
                    due = None
            t = perf_counter()
            self.seconds['encode'] += t - t_enc
            if inputs or due is not None:
                # Inputs between the cycles, in the general path's order: an input logged at t
                # after the outputs of the cycles before t.
                self._write_with_inputs(conns, c, arrays, inputs, due)
            else:
                self.out.write_cycles(conns, c, arrays)
            self.seconds['write'] += perf_counter() - t
        n_cl = self.p.commit_block(cb, a, b)
        rep.schedule.passed(bool(cb.any_clamped[L]))
        s = rep.summary
        s.cycles += n
        s.commands += n
        s.clamped_cycles += n_cl
        rep.k += n
        rep.last_cycle_ns = int(c[-1])
        mag = np.abs(tau_cmd)
        top = mag.max(axis=0)
        better = top > rep.peak
        if better.any():
            at = mag.argmax(axis=0)
            rep.peak[better] = top[better]
            rep.peak_t[better] = (c[at[better]] - rep.t0_ns) * 1e-9
        if rep.record:
            r = rep.rows
            r['t'].extend(c.tolist())
            r['q'].extend(q[sl][:, idx])
            r['qd'].extend(qd[sl][:, idx])
            r['qdd'].extend(qdd[sl][:, idx])
            r['tau'].extend(tau_cmd)
            r['terms'].extend(terms_cmd)
            r['source'].extend(['trajectory' if u else 'measured' for u in cb.use[sl].tolist()])
        self.stats['fast_cycles'] += n
        self.loop.progress.update(int(c[-1]))


BLOCK_MESSAGES = 20_000
"""Longest block, in messages: bounds the per-block arrays (a 10-minute 1 kHz bag is 30 blocks)."""
CHUNK_MESSAGES = 100_000
"""Messages read ahead at a time: bounds the memory of a long bag."""
