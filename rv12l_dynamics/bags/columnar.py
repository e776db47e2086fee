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
where a preview starts or stops serving, and every cycle with a jump event. Between them the
pipeline's own state (KNOWN_STATE) is set to what its cycles would have left. Messages
outside blocks (trajectories, wrenches, irregular joint_states) go through the general path
one by one; after the first tool_wrench the rest of the bag does.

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

from rv12l_dynamics.robot.dynamics import TorqueTerms
from rv12l_dynamics.engine.messages import TORQUE_TERMS, JointStateLayout
from rv12l_dynamics.engine.trajectory import Phase

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.bags.replay import Replayer

JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT_ARRAY = 'std_msgs/msg/Float64MultiArray'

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

def _first_at_or_after(idx: np.ndarray, p: int) -> int:
    """First element of sorted `idx` >= p, or a large number."""
    i = bisect_left(idx, p) if isinstance(idx, list) else int(np.searchsorted(idx, p))
    return int(idx[i]) if i < len(idx) else 1 << 62


KNOWN_STATE = {
    '_clock_s', '_names_cache', '_margin_bounds', '_no_clamp', '_zero', 'clamp_count', 'config', 'detector', 'dynamics', 'faults',
    '_not_the_arm', 'have_state', 'incident_torques', 'joint_states_not_the_arm', 'last', 'nonfinite_count',
    'origin_s', 'pending_trajectory', 'q_meas', 'qd_meas', 'refused_on_activation', 'late_start', 'rejected', 'robot',
    'sampler', 'stale', 'stale_cause', 'steps', 'undecoded',
    'state_arrival_s', 'state_stamp_s', 'trajectories_accepted', 'trajectories_rejected', 'wrench',
    'wrench_arrival_s', 'wrench_frame', 'wrench_stamp_s', 'evaluations', 'preview', '_served_s', '_predicting',
    '_preview_engines'}
"""The pipeline's attributes whose evolution over the cycles of a block the fast path
reproduces (or that do not change in a cycle); the jump detector's state is its own
(JumpDetector.update_block carries it). Other attributes, new state the fast path would not
carry, turn it off (NotColumnar) until it is taught them: then test/test_columnar.py, which
asserts the fast path runs, fails and says so."""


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
        extra = set(vars(p)) - KNOWN_STATE
        if extra:
            raise NotColumnar(f'TorquePipeline has state the columnar path does not know: {", ".join(sorted(extra))}')
        if p.robot.nq != len(p.robot.joint_names):
            raise NotColumnar('model with nq != joints')
        self.dyn = p.dynamics
        self.encoder = rep.encoder
        self.stats = {'fast_cycles': 0, 'general_cycles': 0, 'blocks': 0, 'general_messages': 0}
        self.seconds = dict.fromkeys(('read', 'decode', 'sample', 'dynamics', 'screen', 'detector', 'encode',
                                      'write', 'general'), 0.0)
        """Wall time (s) per part of the fast path, for the benchmark's profile."""
        self.layout: JointStateLayout | None = None
        from rv12l_dynamics.engine.evaluation import Engine

        cfg = p.config
        self.engine = Engine(p.robot, self.det.thresholds, effort_limits_nm=cfg.effort_limits_nm,
                             clamp_efforts=cfg.clamp_efforts)
        self.evaluated = None  # (first cycle, end, the cycles with events) of the stretch _detect evaluated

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
                rows.append((self.out.connection(topic, JOINT_STATE), t_in, raw))
                m += 1
            for j, (conn, part) in enumerate(zip(conns, parts)):
                if j == 0 or due is None or due[k]:
                    rows.append((conn, t_list[k], part[k]))
        for topic, t_in, raw in inputs[m:]:
            rows.append((self.out.connection(topic, JOINT_STATE), t_in, raw))
        self.out.write_rows(rows)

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
        self.t_ns = np.fromiter(map(itemgetter(1), msgs), dtype=np.int64, count=len(msgs))
        ok = np.zeros(n, dtype=bool)
        js_topics = {t for t, name in topics.items() if name == 'joint_states'}
        if len(js_topics) == 1:
            (top,) = js_topics
            js = [i for i in range(n) if msgs[i][0] == top]
        else:
            js = [i for i in range(n) if msgs[i][0] in js_topics]
        self.q = self.qd = self.stamp = None
        if js:
            t = perf_counter()
            try:
                self._decode(js, ok, loop)
            except NotColumnar:
                ok[:] = False
            self.seconds['decode'] += perf_counter() - t
        bad = np.flatnonzero(~ok)
        i = 0
        p = self.p
        while i < n:
            if ok[i] and self.rep.t0_ns is not None and p.wrench_arrival_s == -math.inf:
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
        # messages.stamp_s: sec + nanosec * 1e-9 (int + float, as floats)
        self.stamp[rows] = cols.sec.astype(np.float64) + cols.nanosec.astype(np.float64) * 1e-9
        self.layout, self.names_key, self.names_idx = layout, names, idx

    # -- one block of regular joint_states --

    def _block(self, i: int, j: int) -> int:
        """Feed messages [i, j) (regular joint_states) and run the cycles before message j
        (to the end when j is the last); returns the next message index."""
        from rv12l_dynamics.engine.pipeline import FUTURE_STAMP_S

        rep, p, loop = self.rep, self.p, self.loop
        rep.run_until(int(self.t_ns[i]))
        t_msg = self.t_ns[i:j]
        now_m = t_msg * 1e-9
        stamp = self.stamp[i:j]
        st_state = np.minimum(stamp, now_m)
        prev = np.empty(j - i)
        prev[0] = p.state_stamp_s if p.have_state else -math.inf
        prev[1:] = st_state[:-1]
        rejected = (stamp > now_m + FUTURE_STAMP_S) | (stamp < prev)
        if p.pending_trajectory is not None:
            rejected[0] = True  # the first state makes a trajectory active: the general path
        if rejected.any():
            r = int(np.argmax(rejected))
            if r == 0:
                loop.message(*self.msgs[i])
                self.stats['general_messages'] += 1
                return i + 1
            j = i + r
            t_msg, now_m, stamp, st_state = t_msg[:r], now_m[:r], stamp[:r], st_state[:r]
        self.stats['blocks'] += 1
        self.block_i = i
        self.fed = i - 1  # last message of the block fed to the pipeline
        # The block's cycles: before message j, or when j is the end, up to and including the
        # first at or after the last message (Replayer.finish).
        t0, period = rep.t0_ns, rep.period_ns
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
            self._cycles(c, i, t_msg, now_m, st_state)
        self._sync_inputs(j - 1)
        return j

    def _cycles(self, c: np.ndarray, i: int, t_msg: np.ndarray, now_m: np.ndarray, st_state: np.ndarray) -> None:
        rep, p, det = self.rep, self.p, self.det
        cfg = p.config
        N = len(c)
        nowc = c * 1e-9
        mi = np.searchsorted(t_msg, c, side='right') - 1  # message (block index) each cycle sees
        self.mi = mi
        qm, qdm = self.q[i + mi], self.qd[i + mi]
        age = np.maximum(nowc - st_state[mi], nowc - now_m[mi])
        timeout = cfg.joint_state_timeout_s
        special = (age > timeout) if timeout > 0 else np.zeros(N, dtype=bool)
        sampler = p.sampler
        has_traj = sampler.has_trajectory
        t = perf_counter()
        if has_traj:
            block = sampler.sample_block(nowc)
            phase, qt, qdt, qddt = block.phase, block.q_rad, block.qd_rad_s, block.qdd_rad_s2
        self.seconds['sample'] += perf_counter() - t
        if cfg.command_source == 'trajectory':
            use = np.ones(N, dtype=bool)
            if not has_traj:
                special[:] = True
            elif cfg.trajectory_timeout_s > 0:
                special |= nowc > sampler.end_time_s + cfg.trajectory_timeout_s
        elif cfg.command_source == 'auto' and has_traj:
            use = phase == int(Phase.ACTIVE)
        else:
            use = np.zeros(N, dtype=bool)
        if has_traj and use.any():
            q = np.where(use[:, None], qt, qm)
            qd = np.where(use[:, None], qdt, qdm)
            qdd = np.where(use[:, None], qddt, 0.0)
        else:
            q, qd, qdd = qm, qdm, np.zeros_like(qm)
        finite = np.isfinite(q).all(1) & np.isfinite(qd).all(1) & np.isfinite(qdd).all(1)
        if not finite.all():
            special |= ~finite
            q, qd, qdd = (np.where(finite[:, None], a, 0.0) for a in (q, qd, qdd))
        t = perf_counter()
        terms = self.dyn.terms_batch(q, qd, qdd)
        self.seconds['dynamics'] += perf_counter() - t
        t_screen = perf_counter()
        tau = terms['tau']
        special |= ~np.isfinite(tau).all(1)
        lim = cfg.effort_limits_nm
        clamped = np.abs(tau) > lim
        any_cl = clamped.any(1)
        tau_out = tau
        if cfg.clamp_efforts and any_cl.any():
            tau_out = tau.copy()
            tau_out[any_cl] = np.clip(tau[any_cl], -lim, lim)
        special[0] = True
        # A classified trajectory step (a flip the trajectory's points make) and the cycle
        # after it go through the detector, which names them by the step.
        for _, steps in p.steps.values():
            for step in steps.values():
                inside = (nowc >= step.begin_s) & (nowc < step.end_s)
                special |= inside
                special[1:] |= inside[:-1] | ((nowc[:-1] < step.end_s) & (step.begin_s < nowc[1:]))
        # The cycles whose events the trajectory's preview holds (TorquePipeline.command serves
        # them: the detector does not run); where that starts or stops, or the trajectory
        # changes, the pipeline's cycle hands over.
        served = np.full(N, -1, dtype=np.int64)
        if has_traj and use.any() and p.evaluations:
            if cfg.extend_previews:  # as far as the block's cycles would make command() extend them
                p.extend_previews(float(nowc[use][-1]))
            for gen, ev in p.evaluations.items():
                served[use & (block.generation == gen) & (ev.activation_s <= nowc) & (nowc <= ev.end_s)] = gen
        if N > 1:
            special[1:] |= any_cl[1:] & ~any_cl[:-1]  # a clamp starts: statuses go out
            special[1:] |= served[1:] != served[:-1]
        self.cyc = dict(c=c, nowc=nowc, q=q, qd=qd, qdd=qdd, tau=tau, tau_out=tau_out, clamped=clamped,
                        any_cl=any_cl, use=use, terms=terms, served=served,
                        gen=block.generation if has_traj else None)
        static = np.flatnonzero(special)
        self.seconds['screen'] += perf_counter() - t_screen
        sched = rep.schedule
        force = False
        self.evaluated = None
        pos = 0
        while pos < N:
            s = pos if force else self._next_special(pos, static, nowc, any_cl, sched)
            if s > pos:
                s = self._detect(pos, s)
            if s > pos:
                self._commit(pos, s)
            if s >= N:
                break
            t = perf_counter()
            self._sync_inputs(i + int(mi[s]))
            rep.cycle(int(c[s]))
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
                    last.q_rad.tobytes() != q[s].tobytes() or last.tau_nm.tobytes() != tau_out[s].tobytes()):
                self.stats['mismatches'] = self.stats.get('mismatches', 0) + 1
            pos = s + 1

    def _next_special(self, pos: int, static: np.ndarray, nowc: np.ndarray, any_cl: np.ndarray, sched) -> int:
        """The next cycle from `pos` on that the pipeline itself must run: one of `static`,
        a /diagnostics period, a clamp that starts."""
        if sched.next_s is None or nowc[pos] < sched.next_s - sched.period_s:
            return pos
        if any_cl[pos] and not sched._was_clamped:
            return pos
        best = min(_first_at_or_after(static, pos), int(np.searchsorted(nowc, sched.next_s, side='left')))
        return max(best, pos)

    def _detect(self, a: int, b: int) -> int:
        """The jump checks of cycles [a, b) of the block by the detector's own block check
        (JumpDetector.update_block, the node's per-cycle check batched), up to the first
        cycle with an event, whose index is returned (it is the pipeline's: its statuses go
        out), else b. Where the events are is found once per stretch, by the engine's
        evaluation of it from the detector's state (on its own detector)."""
        det, cy = self.det, self.cyc
        gen = int(cy['served'][a])
        if gen >= 0:
            return self._served(a, b, gen)
        t = perf_counter()
        nowc, q, qd, qdd, tau = cy['nowc'], cy['q'], cy['qd'], cy['qdd'], cy['tau']
        if self.evaluated is None or not (self.evaluated[0] <= a and b <= self.evaluated[1]):
            sl = slice(a, b)
            ev = self.engine.evaluate(nowc[sl], q[sl], qd[sl], qdd[sl], det.state.copy(), tau_rnea_nm=tau[sl])
            rows = np.unique(np.fromiter((e.index - ev.first_index for e in ev.events), dtype=np.int64,
                                         count=len(ev.events))) + a
            self.evaluated = (a, b, rows)
        end = min(b, _first_at_or_after(self.evaluated[2], a))
        if end > a:
            sl = slice(a, end)
            events = det.update_block(nowc[sl], q[sl], qd[sl], qdd[sl], tau[sl])
            if events:
                raise RuntimeError(f'columnar replay: the detector found {events[0].kind.value} at '
                                   f't={events[0].t_s:.6f} s, where the engine\'s evaluation found none')
        self.seconds['detector'] += perf_counter() - t
        return end

    def _served(self, a: int, b: int, gen: int) -> int:
        """_detect for cycles whose events the preview of trajectory `gen` holds: up to the
        first that serves one (TorquePipeline._serve), which is the pipeline's."""
        p, nowc = self.p, self.cyc['nowc']
        ev = p.evaluations[gen]
        events = ev.events_in(p._served_s.get(gen, ev.served_after_s), float(nowc[b - 1]))
        if events:
            b = min(b, int(np.searchsorted(nowc, min(e.t_s for e in events), side='left')))
        if b > a:
            p._served_s[gen] = float(nowc[b - 1])
        return b

    def _sync_inputs(self, upto: int, write: bool = True) -> list[tuple[str, int, Any]]:
        """Feed the block's messages up to index `upto` as Replayer.feed would (all accepted);
        with_inputs, write them (or, write False, return them for the caller to write)."""
        if upto <= self.fed:
            return []
        from rv12l_dynamics.engine.pipeline import FAULT_HOLD_S

        a, b = self.fed + 1, upto
        p, rep, loop = self.p, self.rep, self.loop
        t_b = int(self.t_ns[b])
        now_b = t_b * 1e-9
        stamp_b = float(self.stamp[b])
        p.q_meas[:] = self.q[b]
        p.qd_meas[:] = self.qd[b]
        p.have_state = True
        p.state_stamp_s = min(stamp_b, now_b)
        p.state_arrival_s = now_b
        p._names_cache = (self.names_key, self.names_idx)
        if hasattr(p, '_clock_s'):
            p._clock_s = max(p._clock_s, now_b)
        f = p.faults.get('joint_states')
        if f is not None:
            nows = self.t_ns[a:b + 1] * 1e-9
            if (~((0.0 <= nows - f.t_s) & (nows - f.t_s < FAULT_HOLD_S))).any():
                del p.faults['joint_states']
        count = b - a + 1
        rep.summary.inputs['joint_states'] += count
        fed = []
        if self.out is not None and self.with_inputs:
            fed = self.msgs[a:b + 1]
            if write:
                self.out.write_rows([(self.out.connection(m[0], JOINT_STATE), m[1], m[2]) for m in fed])
                fed = []
        loop.read += count
        loop.last_ns = t_b
        loop.progress.update(t_b)
        self.fed = b
        return fed

    def _commit(self, a: int, b: int) -> None:
        """Cycles [a, b) of the current block, none of which can raise an event, a status or
        a state change beyond what is fast-forwarded here."""
        from rv12l_dynamics.engine.pipeline import FAULT_HOLD_S, CycleResult

        rep, p, cy = self.rep, self.p, self.cyc
        inputs = self._sync_inputs(self.block_i + int(self.mi[b - 1]), write=False)
        n = b - a
        L = b - 1
        c, nowc = cy['c'], cy['nowc']
        q, qd, qdd, tau, tau_out = cy['q'], cy['qd'], cy['qdd'], cy['tau'], cy['tau_out']
        terms = cy['terms']
        idx = rep.idx
        sl = slice(a, b)
        tau_cmd = tau_out[sl][:, idx]
        terms_cmd = np.stack([terms[name][sl][:, idx] for name in TORQUE_TERMS], axis=1)
        if self.out is not None:
            t_enc = perf_counter()
            arrays = self.encoder.cycles(c[sl], tau_cmd, q[sl][:, idx], qd[sl][:, idx], terms_cmd)
            conns = self._conn_ids()
            # Replayer._publish: ~/feedforward and ~/torque_terms when the state schedule says
            # so (every cycle at state_publish_rate_hz 0), asked once per published cycle.
            sched = getattr(rep, 'state_schedule', None)
            due = None
            if sched is not None and sched.period_s != 0.0:
                due = [sched.due(x) for x in (c[sl] * 1e-9).tolist()]
                if all(due):
                    due = None
            t = perf_counter()
            self.seconds['encode'] += t - t_enc
            if inputs or due is not None:
                # Inputs between the cycles, in the general path's order: an input logged at t
                # after the outputs of the cycles before t.
                self._write_with_inputs(conns, c[sl], arrays, inputs, due)
            else:
                self.out.write_cycles(conns, c[sl], arrays)
            self.seconds['write'] += perf_counter() - t
        # The pipeline, as n cycles of TorquePipeline.cycle would leave it.
        p.faults.pop('freshness', None)
        for name in ('output', 'clock'):  # TorquePipeline._clear(name, now) in every such cycle
            f = p.faults.get(name)
            if f is not None:
                d = nowc[sl] - f.t_s
                if (~((0.0 <= d) & (d < FAULT_HOLD_S))).any():
                    del p.faults[name]
        if hasattr(p, '_clock_s'):
            p._clock_s = float(nowc[L])
        p.stale = False
        p.stale_cause = None
        n_cl = int(np.count_nonzero(cy['any_cl'][sl]))
        p.clamp_count += n_cl
        src = 'trajectory' if cy['use'][L] else 'measured'
        origin = p.origin_s if cy['use'][L] else None  # as TorquePipeline.command(): no trajectory, no start
        if cy['use'][L] and cy['gen'] is not None:
            step_origin = p.steps.get(int(cy['gen'][L]), (None, None))[0]
            origin = origin if step_origin is None else step_origin
        p.last = CycleResult(True, src, tau_out[L].copy(), q[L].copy(), qd[L].copy(), qdd[L].copy(),
                             TorqueTerms(**{k: v[L].copy() for k, v in terms.items()}), cy['clamped'][L].copy(), [],
                             tau_rnea_nm=tau[L].copy(), origin_s=origin, predicted=bool(cy['served'][L] >= 0))
        rep.schedule._was_clamped = bool(cy['any_cl'][L])
        s = rep.summary
        s.cycles += n
        s.commands += n
        s.clamped_cycles += n_cl
        rep.k += n
        rep.last_cycle_ns = int(c[L])
        mag = np.abs(tau_cmd)
        top = mag.max(axis=0)
        better = top > rep.peak
        if better.any():
            at = mag.argmax(axis=0)
            rep.peak[better] = top[better]
            rep.peak_t[better] = (c[sl][at[better]] - rep.t0_ns) * 1e-9
        if rep.record:
            r = rep.rows
            r['t'].extend(c[sl].tolist())
            r['q'].extend(q[sl][:, idx])
            r['qd'].extend(qd[sl][:, idx])
            r['qdd'].extend(qdd[sl][:, idx])
            r['tau'].extend(tau_cmd)
            r['terms'].extend(terms_cmd)
            r['source'].extend(['trajectory' if u else 'measured' for u in cy['use'][sl].tolist()])
        self.stats['fast_cycles'] += n
        self.loop.progress.update(int(c[L]))


BLOCK_MESSAGES = 20_000
"""Longest block, in messages: bounds the per-block arrays (a 10-minute 1 kHz bag is 30 blocks)."""
CHUNK_MESSAGES = 100_000
"""Messages read ahead at a time: bounds the memory of a long bag."""
