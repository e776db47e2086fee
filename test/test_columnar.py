"""The columnar fast path of bag replay gives what the one-message-at-a-time path gives:
the same output bag (topics, log times, serialized bytes), summary, events and series."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from rv12l_dynamics.bags.columnar import JointStateLayout, decode_joint_states
from rv12l_dynamics.bags.replay import NodeSetup, ReplayOptions, load_params_file, read_messages, replay_bag
from rv12l_dynamics.reference.synthbags import EPOCH_NS, Recording, write_recording

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
PARAMS = REPO / 'config' / 'rv12l.yaml'
SHIPPED = ('paper_seam_jump', 'paper_seam_smooth', 'seam_with_wrench', 'gravity_only')
NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_MID = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
AMP = np.radians([20.0, 10.0, 10.0, 30.0, 20.0, 40.0])
W = 2 * np.pi * np.array([0.10, 0.13, 0.17, 0.20, 0.23, 0.29])


def _ts():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def sine(t_s: float):
    return Q_MID + AMP * np.sin(W * t_s), AMP * W * np.cos(W * t_s)


@pytest.fixture(scope='module')
def setup() -> NodeSetup:
    return NodeSetup.from_values(load_params_file(PARAMS))


def _summary_lines(s) -> list[str]:
    return [line for line in s.format().splitlines()[1:] if not line.lstrip().startswith('duration:')]


def both(bag: Path, tmp: Path, setup: NodeSetup, with_inputs: bool = True, expect_fast: bool = True,
         parameters: dict | None = None, **kw):
    """Replay `bag` both ways (config/rv12l.yaml, then `parameters`); assert the outputs
    agree; return the fast summary."""
    if parameters:
        setup = NodeSetup.from_values({**load_params_file(PARAMS), **parameters})
    tmp.mkdir(parents=True, exist_ok=True)
    out = {}
    for col in (False, True):
        o = tmp / ('fast' if col else 'general') / bag.name
        o.parent.mkdir(exist_ok=True)
        s = replay_bag(bag, o, ReplayOptions(columnar=col, with_inputs=with_inputs, record=True, **kw), setup=setup)
        out[col] = (s, o)
    (g, og), (f, of) = out[False], out[True]
    mg, mf = read_messages(og), read_messages(of)
    assert len(mg) == len(mf)
    for a, b in zip(mg, mf):
        assert a == b, f'first difference at {a[:2]} / {b[:2]}'
    # Written in the same order, the storage files themselves are the same, byte for byte.
    files = sorted(p.name for p in og.iterdir())
    assert files == sorted(p.name for p in of.iterdir())
    for name in files:
        assert (og / name).read_bytes() == (of / name).read_bytes(), name
    assert _summary_lines(g) == _summary_lines(f)
    assert g.events == f.events
    for attr in ('cycles', 'commands', 'diagnostics', 'clamped_cycles', 'stale_cycles', 'inputs', 'rejected', 'duration_s',
                 'peak_torque_nm', 'peak_time_s', 't0_s', 'damaged', 'warnings'):
        assert getattr(g, attr) == getattr(f, attr), attr
    sg, sf = g.series, f.series
    assert sg.source == sf.source and sg.events == sf.events
    for attr in ('t_s', 'q_rad', 'qd_rad_s', 'qdd_rad_s2', 'tau_nm'):
        assert getattr(sg, attr).tobytes() == getattr(sf, attr).tobytes(), attr
    for k in sg.terms_nm:
        assert sg.terms_nm[k].tobytes() == sf.terms_nm[k].tobytes(), k
    assert (f.columnar or {}).get('mismatches', 0) == 0
    if expect_fast:
        assert f.columnar is not None and f.columnar['fast_cycles'] > 0, f.columnar
    return f


def write_bag(path: Path, messages: list[tuple[str, str, int, bytes]], storage: str = 'sqlite3') -> Path:
    """A bag of (topic, msgtype, log ns, raw CDR) messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = _ts()
    plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for topic, typ, t, raw in sorted(messages, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            w.write(conns[topic], t, raw)
    return path


def bag_messages(bag: Path) -> list[tuple[str, str, int, bytes]]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag], default_typestore=_ts()) as r:
        return [(c.topic, c.msgtype, t, bytes(raw)) for c, t, raw in r.messages()]


def joint_state_raw(t_ns: int, q, qd, names=NAMES, stamp_ns: int | None = None) -> bytes:
    ts = _ts()
    t = ts.types
    s = t_ns - 250_000 if stamp_ns is None else stamp_ns
    msg = t['sensor_msgs/msg/JointState'](
        header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=s // 10**9, nanosec=s % 10**9),
                                        frame_id=''),
        name=list(names), position=np.ascontiguousarray(q, dtype=np.float64),
        velocity=np.ascontiguousarray(qd, dtype=np.float64),
        effort=np.empty(0))
    return bytes(ts.serialize_cdr(msg, 'sensor_msgs/msg/JointState'))


def trajectory_raw(start_ns: int, q_from, q_to, duration_s: float, names=NAMES, first_k: int = 0) -> bytes:
    """11 points from q_from to q_to over duration_s (first_k 1: without the one at time 0, so
    that the motion starts from the state at its start)."""
    ts = _ts()
    t = ts.types
    pts = []
    for k in range(first_k, 11):
        f = k / 10
        d = round(f * duration_s * 1e9)
        pts.append(t['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.asarray(q_from + f * (q_to - q_from), dtype=np.float64),
            velocities=np.empty(0), accelerations=np.empty(0), effort=np.empty(0),
            time_from_start=t['builtin_interfaces/msg/Duration'](sec=d // 10**9, nanosec=d % 10**9)))
    msg = t['trajectory_msgs/msg/JointTrajectory'](
        header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=start_ns // 10**9,
                                                                               nanosec=start_ns % 10**9),
                                        frame_id=''),
        joint_names=list(names), points=pts)
    return bytes(ts.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory'))


# -- pieces ---------------------------------------------------------------------------------

def test_joint_state_decoding_matches_rosbags():
    ts = _ts()
    rng = np.random.default_rng(1)
    raws = [joint_state_raw(EPOCH_NS + k * 1_000_000, rng.normal(size=6), rng.normal(size=6)) for k in range(50)]
    raws.append(joint_state_raw(EPOCH_NS, rng.normal(size=6), rng.normal(size=6), names=NAMES[::-1]))
    raws.append(joint_state_raw(EPOCH_NS, [math.nan] * 6, np.zeros(6)))
    raws.append(joint_state_raw(EPOCH_NS, rng.normal(size=7), rng.normal(size=7), names=NAMES + ('rail',)))
    layout = JointStateLayout.parse(raws[0])
    cols = decode_joint_states(raws, layout)
    assert cols.ok.tolist() == [True] * 50 + [False, False, False]
    for k in range(50):
        m = ts.deserialize_cdr(raws[k], 'sensor_msgs/msg/JointState')
        assert cols.position[k].tobytes() == m.position.tobytes()
        assert cols.velocity[k].tobytes() == m.velocity.tobytes()
        assert (cols.sec[k], cols.nanosec[k]) == (m.header.stamp.sec, m.header.stamp.nanosec)
    with pytest.raises(ValueError):
        JointStateLayout.parse(b'\x01\x00\x00\x00' + raws[0][4:])  # big-endian


def test_sample_block_is_sample_bit_for_bit():
    from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler

    rng = np.random.default_rng(2)
    s = TrajectorySampler(NAMES)
    tfs = np.cumsum(rng.uniform(0.01, 0.2, 40))
    q = np.cumsum(rng.normal(scale=0.05, size=(40, 6)), axis=0)
    for v, a in ((None, None), (rng.normal(size=(40, 6)), None), (rng.normal(size=(40, 6)), rng.normal(size=(40, 6)))):
        s.set(JointTrajectoryData(NAMES, 100.5, tfs, q, v, a), 100.0, (np.zeros(6), None, None))
        times = np.concatenate([np.linspace(99.0, 100.5 + tfs[-1] + 1.0, 5001), 100.5 + tfs])
        block = s.sample_block(times)
        phase, cq, cqd, cqdd = block.phase, block.q_rad, block.qd_rad_s, block.qdd_rad_s2
        for k, t in enumerate(times.tolist()):
            ref = s.sample(t)
            assert int(ref.phase) == phase[k]
            assert ref.q_rad.tobytes() == cq[k].tobytes()
            assert ref.qd_rad_s.tobytes() == cqd[k].tobytes()
            assert ref.qdd_rad_s2.tobytes() == cqdd[k].tobytes()


# -- whole bags -----------------------------------------------------------------------------

@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_bags(name, setup, tmp_path):
    f = both(BAGS / name, tmp_path, setup)
    if name == 'paper_seam_jump':
        assert f.events  # the jump is found on the fast path too


def test_regular_sine_bag_is_almost_all_fast(setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=sine, states_duration_s=3.0, state_rate_hz=1000.0,
                                    state_offset_s=0.0), tmp_path / 'sine', 'sqlite3')
    for storage in ('mcap', 'sqlite3'):  # the default output storage, and the other
        f = both(bag, tmp_path / storage, setup, parameters={'control_rate_hz': 1000.0}, storage=storage)
        assert f.columnar['general_cycles'] <= 10
        assert f.columnar['fast_cycles'] >= 2900


def test_joint_states_as_rclpy_serializes_them(setup, tmp_path):
    """A bag of joint_states from a publisher of rclpy.serialization.serialize_message()
    bytes: Fast-CDR leaves its padding uninitialised (garbage after frame_id's NUL) and 8
    bytes of slack after an empty effort array, which rosbags alone refuses. Both paths
    replay every message, the same way, and the fast path takes the regular stretch."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    msgs = []
    for k in range(3000):
        t_ns = EPOCH_NS + k * 1_000_000
        q, qd = sine(k * 1e-3)
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns - 250_000, 1_000_000_000)
        m.name, m.position, m.velocity = list(NAMES), q.tolist(), qd.tolist()
        msgs.append(('/joint_states', 'sensor_msgs/msg/JointState', t_ns, serialize_message(m)))
    assert len(msgs[0][3]) > len(joint_state_raw(EPOCH_NS, *sine(0.0)))  # the slack is there
    bag = write_bag(tmp_path / 'rclpy_states', msgs)
    f = both(bag, tmp_path / 'out', setup, parameters={'control_rate_hz': 1000.0})
    assert f.inputs.get('joint_states') == 3000 and not f.warnings, (f.inputs, f.warnings)
    assert f.columnar['fast_cycles'] >= 2900


def test_trajectories_as_rclpy_serializes_them(setup, tmp_path):
    """Fast-CDR's end slack grows by 8 bytes a JointTrajectory point (800 for 100 points):
    such a trajectory in a bag is replayed, not skipped, the same way by both paths."""
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    start_ns = EPOCH_NS + 200_000_000
    traj = JointTrajectory()
    traj.header.stamp.sec, traj.header.stamp.nanosec = divmod(start_ns, 1_000_000_000)
    traj.joint_names = list(NAMES)
    for k in range(100):
        q, _ = sine(k * 0.01)
        traj.points.append(JointTrajectoryPoint(positions=q.tolist(), time_from_start=Duration(
            sec=0, nanosec=k * 10_000_000)))
    raw = serialize_message(traj)
    assert len(raw) - len(trajectory_raw(start_ns, Q_MID, Q_MID, 1.0)) > 500  # slack, and more points
    msgs = [('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', EPOCH_NS + 100_000_000, raw)]
    for k in range(1500):
        t_ns = EPOCH_NS + k * 1_000_000
        msgs.append(('/joint_states', 'sensor_msgs/msg/JointState', t_ns, joint_state_raw(t_ns, *sine(k * 1e-3))))
    bag = write_bag(tmp_path / 'rclpy_trajectory', msgs)
    f = both(bag, tmp_path / 'out', setup, parameters={'control_rate_hz': 1000.0})
    assert f.inputs.get('joint_trajectory') == 1 and not f.warnings, (f.inputs, f.warnings)
    assert 'trajectory' in set(f.series.source)


def test_trajectories_longer_than_their_preview_at_receipt(setup, tmp_path, monkeypatch):
    """Past preview.HORIZON_S the evaluation goes on as the cycles need it (in chunks of
    CHUNK_ROWS): the fast path extends it for its blocks as the pipeline's cycle does."""
    from rv12l_dynamics.engine import preview

    monkeypatch.setattr(preview, 'HORIZON_S', 0.2)
    monkeypatch.setattr(preview, 'CHUNK_ROWS', 61)
    test_trajectories_mid_bag(setup, tmp_path)


def test_small_chunks_and_blocks(setup, tmp_path, monkeypatch):
    import rv12l_dynamics.bags.columnar as columnar

    monkeypatch.setattr(columnar, 'CHUNK_MESSAGES', 777)
    monkeypatch.setattr(columnar, 'BLOCK_MESSAGES', 313)
    bag = write_recording(Recording(NAMES, states=_messy_states, states_duration_s=3.2, state_rate_hz=500.0),
                          tmp_path / 'messy', 'sqlite3')
    f = both(bag, tmp_path, setup)
    assert f.columnar['blocks'] >= 6
    both(bag, tmp_path / 'sqlite3', setup, storage='sqlite3')


def test_mcap_and_without_inputs(setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=sine, states_duration_s=1.5, state_rate_hz=500.0),
                          tmp_path / 'sine_mcap', 'mcap')
    both(bag, tmp_path, setup, with_inputs=False)


def _messy_states(t_s: float):
    """A motion with everything the detector looks at: jumps, velocity and acceleration
    spikes, a joint near and past its limit, the wrist through q5 = 0 (flip and
    singularity), a stretched elbow."""
    q, qd = sine(t_s)
    q = q.copy()
    qd = qd.copy()
    if 0.5 <= t_s < 0.52:
        q[1] += 0.4  # a position jump there and back
    if 0.8 <= t_s < 1.0:
        qd[0] = 3.0  # velocity spike
    if 1.2 <= t_s < 1.6:
        q[0] = np.radians(176.0) + (t_s - 1.2) * 0.5  # limit proximity, then past it
    if 1.7 <= t_s < 2.3:
        q[4] = 0.6 - 2.0 * (t_s - 1.7)  # wrist through zero, slowly
    if 2.0 <= t_s < 2.02:
        q[3] += 3.0
        q[5] -= 3.0  # a wrist flip-like swing
    if 2.4 <= t_s < 2.6:
        q[2] = np.radians(-90.0)  # elbow stretched
    if 2.8 <= t_s < 2.803:
        q[5] += 2 * np.pi  # wrap (of joint_6, whose range holds it: of another joint, a driver fault)
    return q, qd


def test_bag_with_jumps_and_singularities(setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=_messy_states, states_duration_s=3.2, state_rate_hz=500.0),
                          tmp_path / 'messy', 'sqlite3')
    f = both(bag, tmp_path, setup)
    both(bag, tmp_path / 'sqlite3', setup, storage='sqlite3')
    kinds = f.jumps_by_kind
    for kind in ('position_jump', 'velocity', 'limit_proximity', 'joint_limit', 'singularity', 'wrist_flip',
                 'torque_step', 'torque_rate', 'wrap'):
        assert kinds[kind], (kind, kinds)


def test_clamped_torques_and_other_parameters(setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=_messy_states, states_duration_s=3.2, state_rate_hz=500.0),
                          tmp_path / 'messy', 'sqlite3')
    f = both(bag, tmp_path, setup, parameters={'effort_limit_scale': 0.5})
    assert 0 < f.clamped_cycles < f.cycles / 2
    both(bag, tmp_path / 'x', setup, parameters={'effort_limit_scale': 0.3,
                                                 'stale_behavior': 'stop', 'joint_state_timeout_s': 0.0},
         storage='sqlite3')


def test_nan_names_and_stamps_mid_bag(setup, tmp_path):
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=2.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    out = []
    for k, (topic, typ, t, raw) in enumerate(msgs):
        q, qd = sine((t - EPOCH_NS) * 1e-9)
        if k in (100, 101, 102):
            raw = joint_state_raw(t, [math.nan] + list(q[1:]), qd)  # NaN position
        elif k == 300:
            raw = joint_state_raw(t, q, [math.inf] * 6)
        elif 400 <= k < 450:
            raw = joint_state_raw(t, q[::-1], qd[::-1], names=NAMES[::-1])  # another joint order
        elif k == 500:
            raw = joint_state_raw(t, q, qd, stamp_ns=t - 50_000_000)  # older than the last one
        elif k == 600:
            raw = joint_state_raw(t, q, qd, stamp_ns=t + 5_000_000_000)  # from the future
        elif k == 700:
            raw = raw[:20]  # undecodable
        out.append((topic, typ, t, raw))
    bag = write_bag(tmp_path / 'nan', out)
    f = both(bag, tmp_path, setup)
    assert f.rejected['joint_states'] >= 5


def test_trajectories_mid_bag(setup, tmp_path):
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=3.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    q0 = sine(0.5)[0]
    t1 = EPOCH_NS + 500_000_000
    t2 = EPOCH_NS + 1_400_000_000
    msgs.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', t1,
                 trajectory_raw(t1 + 100_000_000, q0, q0 + 0.3, 1.0)))
    # A second one replacing the first mid-way, starting later; then an invalid one.
    msgs.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', t2,
                 trajectory_raw(t2 + 50_000_000, q0 + 0.2, q0 - 0.2, 0.8)))
    msgs.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', t2 + 600_000_000,
                 trajectory_raw(t2, q0, q0, 0.5, names=NAMES[:5])))
    bag = write_bag(tmp_path / 'traj', msgs)
    f = both(bag, tmp_path, setup)
    assert 'trajectory' in f.series.source
    for source in ('trajectory', 'measured'):
        both(bag, tmp_path / source, setup, parameters={'command_source': source, 'trajectory_timeout_s': 0.3})


def test_trajectory_before_the_first_joint_state(setup, tmp_path):
    """Logged before any joint_states: it starts from the first one (the general path makes
    it active, the fast path goes on from there)."""
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=2.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    first = min(t for topic, _, t, _ in msgs if topic.endswith('joint_states'))
    q0 = sine(0.0)[0]
    msgs.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', first - 50_000_000,
                 trajectory_raw(0, q0, q0 + 0.3, 1.0)))
    bag = write_bag(tmp_path / 'early', msgs)
    f = both(bag, tmp_path, setup)
    s = f.series
    active = np.flatnonzero(np.array(s.source) == 'trajectory')
    assert len(active) > 100
    # It starts where the arm is, not at q = 0.
    np.testing.assert_allclose(s.q_rad[active[0]], q0, atol=0.05)


def test_trajectory_refused_when_the_first_state_comes(setup, tmp_path):
    """Its start state (1 rad from its first point, 0.1 s before it) makes the approach
    faster than the speed limit: a rejected trajectory, counted and said, on both paths.
    (An absurd position, which made the splines overflow, is now refused itself.)"""
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=1.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    first = min(t for topic, _, t, _ in msgs if topic.endswith('joint_states'))
    q0 = sine(0.0)[0]
    msgs = [m if m[2] != first or not m[0].endswith('joint_states')
            else (m[0], m[1], m[2], joint_state_raw(first, q0 - [0.0, 1.0, 0.0, 0.0, 0.0, 0.0], np.zeros(6)))
            for m in msgs]
    msgs.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', first - 50_000_000,
                 trajectory_raw(0, q0, q0 + 0.3, 1.0, first_k=1)))
    bag = write_bag(tmp_path / 'refused', msgs)
    f = both(bag, tmp_path, setup)
    assert f.rejected['joint_trajectory'] == 1
    assert any('first rejected joint_trajectory' in w for w in f.warnings), f.warnings
    assert 'trajectory' not in f.series.source
    assert any('on the way from the start state to point 0: joint_2 moves at' in w for w in f.warnings), f.warnings


def test_joint_states_stamped_behind_their_arrival(setup, tmp_path):
    """A driver whose clock lags by 150 ms: every cycle is stale by the stamps; the replay says
    so, and why, instead of reporting a clean seam."""
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=1.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = []
    for topic, typ, t, raw in bag_messages(base):
        if topic.endswith('joint_states'):
            q, qd = sine((t - EPOCH_NS) * 1e-9)
            raw = joint_state_raw(t, q, qd, stamp_ns=t - 150_000_000)
        msgs.append((topic, typ, t, raw))
    bag = write_bag(tmp_path / 'lag', msgs)
    f = both(bag, tmp_path, setup, expect_fast=False)
    assert f.stale_cycles >= f.cycles - 2 and f.cycles > 400
    said = [w for w in f.warnings if 'stale by their stamps' in w]
    assert len(said) == 1 and 'synchronised' in said[0], f.warnings
    assert 'with joint_states stale' in f.format()


def test_wrench_mid_bag(setup, tmp_path):
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=2.0, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    ts = _ts()
    t = ts.types
    for k in range(20):
        tn = EPOCH_NS + 1_000_000_000 + k * 10_000_000 + 300_000
        v = t['geometry_msgs/msg/Vector3']
        m = t['geometry_msgs/msg/WrenchStamped'](
            header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=tn // 10**9,
                                                                                   nanosec=tn % 10**9),
                                            frame_id='tool0'),
            wrench=t['geometry_msgs/msg/Wrench'](force=v(x=1.0, y=2.0, z=-30.0), torque=v(x=0.1, y=0.0, z=0.0)))
        msgs.append(('/tool_wrench', 'geometry_msgs/msg/WrenchStamped', tn,
                     bytes(ts.serialize_cdr(m, 'geometry_msgs/msg/WrenchStamped'))))
    bag = write_bag(tmp_path / 'wrench', msgs)
    both(bag, tmp_path, setup)


@pytest.mark.parametrize('rate', [100.0, 333.0])
def test_state_publish_rate(rate, setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=_messy_states, states_duration_s=2.0, state_rate_hz=500.0),
                          tmp_path / 'messy', 'sqlite3')
    both(bag, tmp_path, setup, parameters={'state_publish_rate_hz': rate})
    both(bag, tmp_path / 'no_inputs', setup, with_inputs=False, parameters={'state_publish_rate_hz': rate})
    both(bag, tmp_path / 'sqlite3', setup, parameters={'state_publish_rate_hz': rate}, storage='sqlite3')


def test_joint_states_trigger_takes_the_general_path(setup, tmp_path):
    bag = write_recording(Recording(NAMES, states=sine, states_duration_s=0.5, state_rate_hz=500.0),
                          tmp_path / 'trig', 'sqlite3')
    f = both(bag, tmp_path, setup, expect_fast=False, parameters={'cycle_trigger': 'joint_states'})
    assert f.columnar is None


def test_trajectory_decoding_matches_rosbags():
    from rv12l_dynamics.bags.columnar import decode_trajectory
    from rv12l_dynamics.engine.messages import trajectory_data
    from rv12l_dynamics.engine.trajectory import validate

    ts = _ts()
    t = ts.types
    rng = np.random.default_rng(5)
    for fields in ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)):
        for n_points in (1, 2, 7):
            pts = [t['trajectory_msgs/msg/JointTrajectoryPoint'](
                positions=rng.normal(size=6), velocities=rng.normal(size=6 * fields[1]),
                accelerations=rng.normal(size=6 * fields[2]), effort=np.empty(0),
                time_from_start=t['builtin_interfaces/msg/Duration'](sec=k, nanosec=int(rng.integers(0, 10**9))))
                for k in range(n_points)]
            msg = t['trajectory_msgs/msg/JointTrajectory'](
                header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=1_700_000_000,
                                                                                       nanosec=123_456_789),
                                                frame_id='x' * int(rng.integers(0, 5))),
                joint_names=list(NAMES[::-1]), points=pts)
            raw = bytes(ts.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory'))
            got = decode_trajectory(raw)
            ref = trajectory_data(ts.deserialize_cdr(raw, 'trajectory_msgs/msg/JointTrajectory'))
            assert got is not None
            assert got.joint_names == ref.joint_names and got.start_time_s == ref.start_time_s
            assert got.time_from_start_s.tobytes() == ref.time_from_start_s.tobytes()
            def checked(traj):
                try:
                    return validate(traj, NAMES, 1_699_999_999.0)
                except Exception as err:  # noqa: BLE001 - the same refusal either way
                    return str(err)

            va, vb = checked(got), checked(ref)
            if isinstance(vb, str):
                assert va == vb
                continue
            for f in ('positions', 'velocities', 'accelerations'):
                x, y = getattr(va, f), getattr(vb, f)
                assert (x is None and y is None) or x.tobytes() == y.tobytes(), f
    # mixed fields: not columnar (the general path reports the error)
    pts = [t['trajectory_msgs/msg/JointTrajectoryPoint'](
        positions=np.zeros(6), velocities=np.zeros(6 if k else 0), accelerations=np.empty(0), effort=np.empty(0),
        time_from_start=t['builtin_interfaces/msg/Duration'](sec=k, nanosec=0)) for k in range(3)]
    msg = t['trajectory_msgs/msg/JointTrajectory'](
        header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id=''),
        joint_names=list(NAMES), points=pts)
    assert decode_trajectory(bytes(ts.serialize_cdr(msg, 'trajectory_msgs/msg/JointTrajectory'))) is None


def test_truncated_mcap_bag(setup, tmp_path):
    import shutil

    bag = tmp_path / 'cut'
    shutil.copytree(BAGS / 'paper_seam_smooth', bag)
    f = next(bag.glob('*.mcap'))
    f.write_bytes(f.read_bytes()[: f.stat().st_size * 2 // 3])
    s = both(bag, tmp_path, setup, expect_fast=False)  # salvaged: the general path
    assert s.damaged and s.exit_status == 1


def test_storage_breaking_mid_stream(setup, tmp_path, monkeypatch):
    import rv12l_dynamics.bags.replay as replay

    real = replay._open_bag

    def breaking(*args, **kw):
        stream = real(*args, **kw)
        inner = stream.messages

        def gen():
            for k, m in enumerate(inner):
                if k == 1234:
                    raise OSError('disk gone')
                yield m
        stream.messages = gen()
        return stream

    monkeypatch.setattr(replay, '_open_bag', breaking)
    s = both(BAGS / 'paper_seam_jump', tmp_path, setup)
    assert s.damaged and 'disk gone' in s.damaged


@pytest.mark.parametrize('seed', [int(s) for s in os.environ.get('COLUMNAR_SEEDS', '11 12 13 14').split()])
def test_random_glitches(seed, setup, tmp_path):
    """A 2.5 s bag with glitches at random places: jumps, NaNs, out-of-order and future
    stamps, dropouts, another joint order, undecodable bytes, trajectories; random
    control rates and parameters."""
    rng = np.random.default_rng(seed)
    rate = float(rng.choice([250.0, 500.0, 1000.0]))
    state_rate = float(rng.choice([rate, 333.3, 500.0]))
    base = write_recording(Recording(NAMES, states=_messy_states if seed % 2 else sine, states_duration_s=2.5,
                                     state_rate_hz=state_rate, gaps_s=[(float(rng.uniform(0.3, 2.0)), 0.0)]),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    out = []
    n = len(msgs)
    glitch = {int(k): int(rng.integers(0, 8)) for k in rng.choice(n, size=12, replace=False)}
    gap = sorted(rng.choice(n, size=2, replace=False).tolist())
    for k, (topic, typ, t, raw) in enumerate(msgs):
        if gap[0] <= k < gap[0] + int(rng.integers(0, 80)):
            continue  # a dropout
        q, qd = (_messy_states if seed % 2 else sine)((t - EPOCH_NS) * 1e-9)
        g = glitch.get(k)
        if g == 1:
            raw = joint_state_raw(t, q + rng.normal(scale=0.5, size=6), qd)
        elif g == 2:
            bad = q.copy()
            bad[int(rng.integers(0, 6))] = math.nan
            raw = joint_state_raw(t, bad, qd)
        elif g == 3:
            raw = joint_state_raw(t, q, qd, stamp_ns=t - int(rng.integers(1, 10**8)))
        elif g == 4:
            raw = joint_state_raw(t, q, qd, stamp_ns=t + int(rng.integers(10**9, 3 * 10**9)))
        elif g == 5:
            raw = joint_state_raw(t, q[::-1], qd[::-1], names=NAMES[::-1])
        elif g == 6:
            raw = raw[: int(rng.integers(0, len(raw)))]
        elif g == 7:
            q0 = q + rng.normal(scale=0.1, size=6)
            out.append(('/joint_trajectory', 'trajectory_msgs/msg/JointTrajectory', t,
                        trajectory_raw(t + int(rng.integers(0, 3 * 10**8)), q0, q0 + rng.normal(scale=0.3, size=6),
                                       float(rng.uniform(0.1, 1.0)))))
        out.append((topic, typ, t, raw))
    bag = write_bag(tmp_path / 'glitches', out)
    params = {'control_rate_hz': rate,
              'command_source': str(rng.choice(['auto', 'auto', 'trajectory', 'measured'])),
              'effort_limit_scale': float(rng.choice([1.0, 0.6])),
              'joint_state_timeout_s': float(rng.choice([0.1, 0.02, 0.0])),
              'stale_behavior': str(rng.choice(['gravity_hold', 'stop'])),
              'diagnostics.period_s': float(rng.choice([1.0, 0.25]))}
    both(bag, tmp_path, setup, parameters=params, expect_fast=False, storage=('mcap', 'sqlite3')[seed % 2])


def test_the_fast_path_writes_no_other_class_s_state():
    """columnar.py decodes, calls the pipeline's block methods and writes: it assigns no
    attribute of the pipeline or the diagnostics schedule, of the detector only its carried
    DetectorState, and no private attribute of anything but itself (it once fast-forwarded
    30-odd of them)."""
    import ast

    from rv12l_dynamics.bags import columnar

    tree = ast.parse(Path(columnar.__file__).read_text())
    bad = []
    for node in ast.walk(tree):
        targets = (node.targets if isinstance(node, ast.Assign) else [node.target]
                   if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
        for t in targets:
            while isinstance(t, ast.Subscript):
                t = t.value
            if not isinstance(t, ast.Attribute):
                continue
            owner = ast.unparse(t.value)
            if (owner in ('p', 'self.p', 'sched', 'rep.schedule')
                    or owner in ('det', 'self.det') and t.attr != 'state'  # its explicit carried state only
                    or t.attr.startswith('_') and owner != 'self'):
                bad.append(f'line {t.lineno}: {ast.unparse(t)}')
    assert not bad, bad


def _wrench_raw(t_ns: int, stamp_ns: int, fz: float, frame_id: str = 'tool0') -> bytes:
    ts = _ts()
    t = ts.types
    v = t['geometry_msgs/msg/Vector3']
    m = t['geometry_msgs/msg/WrenchStamped'](
        header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                                               nanosec=stamp_ns % 10**9),
                                        frame_id=frame_id),
        wrench=t['geometry_msgs/msg/Wrench'](force=v(x=4.0, y=-2.5, z=fz), torque=v(x=0.3, y=0.2, z=0.05)))
    return bytes(ts.serialize_cdr(m, 'geometry_msgs/msg/WrenchStamped'))


@pytest.mark.parametrize('frame_id', ['tool0', 'base_link'])
def test_a_wrench_all_along_takes_the_fast_path(frame_id, setup, tmp_path):
    """A 100 Hz tool_wrench over the whole bag (a step in it, a gap that makes it stale, a
    rejected frame, a frame change) and 1 kHz joint_states: the wrench each
    cycle sees is a per-row input of the batched dynamics, byte for byte the general path,
    and most cycles are the fast path's."""
    if frame_id == 'base_link' and setup.robot.base_link != 'base_link':
        pytest.skip('base link named otherwise')
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=3.0, state_rate_hz=1000.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    first = min(m[2] for m in msgs)
    for k in range(300):
        if 120 <= k < 150:
            continue  # 0.3 s without: stale (> wrench_timeout_s), then back
        tn = first + k * 10_000_000 + 500_000
        fz = -30.0 - (40.0 if k >= 200 else 0.0) - 5.0 * np.sin(0.05 * k)  # N: a 40 N step at k = 200
        frame = 'elsewhere' if k == 60 else ('tool0' if k >= 250 else frame_id)
        msgs.append(('/tool_wrench', 'geometry_msgs/msg/WrenchStamped', tn, _wrench_raw(tn, tn - 200_000, fz, frame)))
    bag = write_bag(tmp_path / 'wrench_along', msgs)
    f = both(bag, tmp_path, setup)
    assert f.inputs['tool_wrench'] == 270 and f.rejected['tool_wrench'] == 1
    assert f.columnar['fast_cycles'] > 10 * f.columnar['general_cycles'], f.columnar
    assert any(abs(x) > 0 for x in f.series.terms_nm['external'][-1])


def test_dense_events_on_the_fast_path(setup, tmp_path):
    """A 0.4 rad position blip every 0.1 s (10 ms long): each event's cycles go through the
    pipeline's cycle, the cycles between them through the fast path, byte for byte, and no
    sample is checked twice."""
    def blips(t_s: float):
        q, qd = sine(t_s)
        if (t_s % 0.1) < 0.01:
            q = q.copy()
            q[1] += 0.4
        return q, qd

    bag = write_recording(Recording(NAMES, states=blips, states_duration_s=2.0, state_rate_hz=1000.0),
                          tmp_path / 'blips', 'sqlite3')
    f = both(bag, tmp_path, setup)
    assert len(f.events) >= 20
    assert f.columnar['fast_cycles'] > 3 * f.columnar['general_cycles'], f.columnar
    # Each stretch's samples are checked once, by its evaluation: the event cycles take its
    # check of their samples, and the detector the states it left before and after them.
    assert f.columnar['resumed'] > 0 and f.columnar['rechecked'] == 0, f.columnar


def test_far_out_positions_and_a_positioners_joint_states_agree(setup, tmp_path):
    """A driver fault (joint_2 at 1e10 rad, and at 90: degrees) in a few messages, and a
    positioner's own joint_states on the same topic at 100 Hz: both paths reject the same
    messages and ignore the positioner's, byte for byte, and say so; the fast path still
    runs the regular blocks."""
    base = write_recording(Recording(NAMES, states=sine, states_duration_s=1.5, state_rate_hz=500.0),
                           tmp_path / 'base', 'sqlite3')
    msgs = bag_messages(base)
    js = [m for m in msgs if m[0].endswith('joint_states')]
    bad = {js[k][2]: v for k, v in ((200, 1e10), (201, 1e10), (400, 90.0))}
    out = []
    for m in msgs:
        if m[2] in bad and m[0].endswith('joint_states'):
            q, qd = sine((m[2] - js[0][2]) * 1e-9)
            q = q.copy()
            q[1] = bad[m[2]]
            m = (m[0], m[1], m[2], joint_state_raw(m[2], q, qd))
        out.append(m)
    first = js[0][2]
    for k in range(150):  # the first one before the arm's first
        t = first - 1_000_000 + k * 10_000_000
        out.append(('/joint_states', 'sensor_msgs/msg/JointState', t,
                    joint_state_raw(t, np.array([0.3, -1.2]), np.zeros(2), names=('positioner_1', 'positioner_2'))))
    bag = write_bag(tmp_path / 'faults', sorted(out, key=lambda m: m[2]))
    f = both(bag, tmp_path, setup)
    assert f.rejected['joint_states'] == 3, f.rejected
    assert any('joint_2 at 1e+10 rad is more than 0.2 rad' in w for w in f.warnings), f.warnings
    assert any('name none of the arm\'s joints (positioner_1, positioner_2)' in w for w in f.warnings), f.warnings
    assert not any('joints missing' in w for w in f.warnings), f.warnings
