"""Message conversions and serialized templates, checked against rosbags' own CDR serializer."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from rv12l_dynamics.engine.messages import SerializedTemplate

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types


def joint_state(stamp, q, qd, tau):
    return T['sensor_msgs/msg/JointState'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=stamp[0], nanosec=stamp[1]),
                                         frame_id=''),
        name=[f'joint_{i}' for i in range(1, 7)], position=np.asarray(q, float), velocity=np.asarray(qd, float),
        effort=np.asarray(tau, float))


def test_patched_joint_state_is_the_serialization_of_the_message():
    s = np.arange(1, 19, dtype=float) * 1.0000001 + 0.5
    raw = bytes(TS.serialize_cdr(joint_state((1_234_567_890, 123_456_789), s[:6], s[6:12], s[12:]),
                                 'sensor_msgs/msg/JointState'))
    tmpl = SerializedTemplate(raw, [s[:6], s[6:12], s[12:]], stamp=(1_234_567_890, 123_456_789))
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, qd, tau = rng.normal(size=(3, 6)) * 100
        t_ns = int(rng.integers(0, 2**31 - 1)) * 1_000_000_000 + int(rng.integers(0, 999_999_999))
        for view, values in zip(tmpl.arrays, (q, qd, tau)):
            view[:] = values
        tmpl.set_stamp_ns(t_ns)
        expected = TS.serialize_cdr(joint_state(divmod(t_ns, 1_000_000_000), q, qd, tau), 'sensor_msgs/msg/JointState')
        assert tmpl.bytes() == bytes(expected)


def test_a_field_found_twice_is_refused():
    s = np.ones(6)
    raw = bytes(TS.serialize_cdr(joint_state((1, 2), s, s, s), 'sensor_msgs/msg/JointState'))
    with pytest.raises(ValueError, match='exactly once'):
        SerializedTemplate(raw, [s])


def rclpy_joint_state(names, q, qd, tau=(), stamp=(12, 345_000_000), frame_id=''):
    """The CDR bytes DDS delivers: rclpy's (Fast-CDR's) serialization, padding bytes and all."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = stamp
    m.header.frame_id = frame_id
    m.name, m.position, m.velocity, m.effort = list(names), list(q), list(qd), list(tau)
    return serialize_message(m)


def test_joint_state_decoder_reads_what_rclpy_serializes():
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from rv12l_dynamics.engine.messages import JointStateDecoder, stamp_s

    rng = np.random.default_rng(7)
    dec = JointStateDecoder()
    layouts = [(['joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5', 'joint_6'], 6, ''),
               (['a', 'bb', 'ccc', 'dddd', 'eeeee'], 5, 'base_link'),  # names that leave padding
               (['j1', 'j2', 'j3'], 0, 'x'),  # no velocities
               (['j1', 'j2', 'j3'], 2, ''),  # lengths that disagree: the pipeline rejects them
               ([], 0, '')]
    for names, n_vel, frame in layouts:
        for _ in range(30):
            q = rng.normal(size=len(names))
            qd = rng.normal(size=n_vel)
            stamp = (int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9)))
            raw = rclpy_joint_state(names, q, qd, rng.normal(size=int(rng.integers(0, 3))), stamp, frame)
            got = dec.decode(raw)
            msg = deserialize_message(raw, JointState)
            assert got is not None
            assert got[0] == tuple(msg.name)
            # (Tuples of Python floats: the same doubles, bit for bit.)
            assert np.asarray(got[1], float).tobytes() == np.asarray(msg.position, float).tobytes()
            assert np.asarray(got[2], float).tobytes() == np.asarray(msg.velocity, float).tobytes()
            assert got[3] == stamp_s(msg.header.stamp)


def test_joint_state_decoder_notices_a_changed_layout_and_refuses_other_bytes():
    from rv12l_dynamics.engine.messages import FLOATS_AS_PYTHON, JointStateDecoder

    dec = JointStateDecoder()
    six = [f'joint_{i}' for i in range(1, 7)]
    assert dec.decode(rclpy_joint_state(six, np.ones(6), np.zeros(6)))[0] == tuple(six)
    # Same size, one name changed: the fixed bytes differ, the layout is learnt again.
    renamed = six[:5] + ['joint_X']
    assert dec.decode(rclpy_joint_state(renamed, np.ones(6), np.zeros(6)))[0] == tuple(renamed)
    nan = dec.decode(rclpy_joint_state(six, [np.nan] * 6, np.zeros(6)))
    assert np.isnan(nan[1]).all()  # decoded as sent: the pipeline rejects it
    # More values than FLOATS_AS_PYTHON: a numpy view of the bytes, the same doubles.
    many = [f'j{i}' for i in range(FLOATS_AS_PYTHON + 1)]
    long = dec.decode(rclpy_joint_state(many, np.arange(len(many), dtype=float), np.ones(len(many))))
    assert isinstance(long[1], np.ndarray) and long[1].tolist() == list(range(len(many)))
    assert type(dec.decode(rclpy_joint_state(six, np.ones(6), np.zeros(6)))[1]) is tuple
    raw = rclpy_joint_state(six, np.ones(6), np.zeros(6))
    assert dec.decode(raw[:40]) is None  # truncated
    assert dec.decode(b'\x00\x00' + raw[2:]) is None  # big-endian encapsulation: rclpy decodes those
    assert dec.decode(raw + bytes(64)) is None  # trailing bytes far beyond Fast-CDR's slack
    assert dec.decode(b'') is None
    # rosbags' serializer writes no end padding; both are read.
    ts_raw = bytes(TS.serialize_cdr(joint_state((5, 6), np.arange(6.0), np.ones(6), []), 'sensor_msgs/msg/JointState'))
    got = dec.decode(ts_raw)
    assert list(got[1]) == list(np.arange(6.0)) and got[3] == 5 + 6e-9


# -- trajectory_msgs/JointTrajectory from its CDR bytes ------------------------------------

from hypothesis import given, settings, strategies as st  # noqa: E402

from rv12l_dynamics.engine.messages import CdrError, decode_joint_trajectory, trajectory_data  # noqa: E402
from rv12l_dynamics.engine.trajectory import TrajectoryError  # noqa: E402

any_float = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def trajectory_messages(draw):
    """rclpy JointTrajectory messages: regular (every point with the same array lengths) or not."""
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    m = JointTrajectory()
    m.header.stamp.sec = draw(st.integers(-2**31, 2**31 - 1))
    m.header.stamp.nanosec = draw(st.integers(0, 2**32 - 1))
    m.header.frame_id = draw(st.text(max_size=5))
    m.joint_names = draw(st.lists(st.text(max_size=6), max_size=4))
    regular = draw(st.booleans())
    lengths = [draw(st.integers(0, 4)) for _ in range(4)]
    for _ in range(draw(st.integers(0, 7))):
        if not regular:
            lengths = [draw(st.integers(0, 4)) for _ in range(4)]
        p = JointTrajectoryPoint()
        p.positions, p.velocities, p.accelerations, p.effort = (
            [draw(any_float) for _ in range(n)] for n in lengths)
        p.time_from_start.sec = draw(st.integers(-2**31, 2**31 - 1))
        p.time_from_start.nanosec = draw(st.integers(0, 2**32 - 1))
        m.points.append(p)
    return m


def assert_same_trajectory(got, want):
    assert got.joint_names == want.joint_names
    assert got.start_time_s == want.start_time_s
    assert np.array_equal(got.time_from_start_s, want.time_from_start_s)
    for field in ('positions', 'velocities', 'accelerations'):
        mine, theirs = getattr(got, field), getattr(want, field)
        rows = [] if mine is None else list(mine)
        if mine is None:  # the regular path's "no point has any"
            assert all(len(p) == 0 for p in theirs), field
            continue
        assert len(rows) == len(theirs), field
        for a, b in zip(rows, theirs):
            assert np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True), field


def rclpy_trajectory(raw):
    from rclpy.serialization import deserialize_message
    from trajectory_msgs.msg import JointTrajectory

    return trajectory_data(deserialize_message(raw, JointTrajectory))


@settings(max_examples=300, deadline=None)
@given(msg=trajectory_messages())
def test_trajectory_decoder_reads_what_rclpy_deserializes(msg):
    from rclpy.serialization import serialize_message

    raw = serialize_message(msg)
    assert_same_trajectory(decode_joint_trajectory(raw, max_names=10, max_points=10), rclpy_trajectory(raw))


@settings(max_examples=300, deadline=None)
@given(msg=trajectory_messages(), data=st.data())
def test_a_cut_trajectory_is_refused_where_rclpy_refuses_it(msg, data):
    """A message cut anywhere: refused where rclpy refuses it; where the decoder reads it
    (a cut in trailing padding), rclpy gives the same. The decoder is the stricter one:
    rclpy's typesupport prints "sequence size exceeds remaining buffer" for an array cut
    off at the end and returns the message without it."""
    from rclpy.serialization import serialize_message

    raw = serialize_message(msg)
    cut = raw[:data.draw(st.integers(0, len(raw) - 1))]
    try:
        got = decode_joint_trajectory(cut, max_names=10, max_points=10)
    except CdrError:
        return
    assert_same_trajectory(got, rclpy_trajectory(cut))


def test_malformed_trajectory_bytes_are_refused_with_the_reason():
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    m = JointTrajectory(joint_names=['joint_1'], points=[JointTrajectoryPoint(positions=[0.5])])
    raw = bytearray(serialize_message(m))
    raw[12:16] = (0x7fffffff).to_bytes(4, 'little')  # header.frame_id's length
    with pytest.raises(CdrError, match=r'header.frame_id \(2147483647 bytes\) at byte 16'):
        decode_joint_trajectory(bytes(raw), max_names=6, max_points=10)
    with pytest.raises(CdrError, match='not plain CDR'):
        decode_joint_trajectory(b'garbage bytes', max_names=6, max_points=10)
    with pytest.raises(CdrError, match='points claims 4294967295 elements'):
        decode_joint_trajectory(b'\x00\x01\x00\x00' + bytes(8) + b'\x01\x00\x00\x00\x00\x00\x00\x00'
                                + bytes(4) + b'\xff' * 4, max_names=6, max_points=2**32)


def test_too_many_names_points_or_values_are_refused_before_the_rest_is_read():
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def raw(names, points, values):
        return serialize_message(JointTrajectory(
            joint_names=[f'j{i}' for i in range(names)],
            points=[JointTrajectoryPoint(positions=[0.0] * values) for _ in range(points)]))
    with pytest.raises(TrajectoryError, match='names 7 joints, more than the 6'):
        decode_joint_trajectory(raw(7, 1, 6), max_names=6, max_points=10)
    with pytest.raises(TrajectoryError, match='has 11 points, more than the limit of 10'):
        decode_joint_trajectory(raw(6, 11, 6), max_names=6, max_points=10)
    with pytest.raises(TrajectoryError, match=r'points\[0\].positions has 7 values'):
        decode_joint_trajectory(raw(6, 2, 7), max_names=6, max_points=10)


@settings(max_examples=100, deadline=None)
@given(msg=trajectory_messages(), little_endian=st.booleans())
def test_trajectory_decoder_reads_both_byte_orders_as_rosbags_writes_them(msg, little_endian):
    """rosbags' serializer (a bag's bytes), little- and big-endian CDR."""
    def duration(d):
        return T['builtin_interfaces/msg/Duration'](sec=d.sec, nanosec=d.nanosec)

    ros = T['trajectory_msgs/msg/JointTrajectory'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            sec=msg.header.stamp.sec, nanosec=msg.header.stamp.nanosec), frame_id=msg.header.frame_id),
        joint_names=list(msg.joint_names),
        points=[T['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=np.array(p.positions, float), velocities=np.array(p.velocities, float),
            accelerations=np.array(p.accelerations, float), effort=np.array(p.effort, float),
            time_from_start=duration(p.time_from_start)) for p in msg.points])
    raw = bytes(TS.serialize_cdr(ros, 'trajectory_msgs/msg/JointTrajectory', little_endian=little_endian))
    assert_same_trajectory(decode_joint_trajectory(raw, max_names=10, max_points=10), trajectory_data(ros))


def _rosbags_trajectory(ann, frame_id=''):
    Duration = T['builtin_interfaces/msg/Duration']
    return T['trajectory_msgs/msg/JointTrajectory'](
        header=T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](
            *divmod(int(round(ann.start_time_s * 1e9)), 1_000_000_000)), frame_id=frame_id),
        joint_names=list(ann.joint_names),
        points=[T['trajectory_msgs/msg/JointTrajectoryPoint'](
            positions=ann.positions[i], velocities=ann.velocities[i], accelerations=ann.accelerations[i],
            effort=ann.effort[i], time_from_start=Duration(*divmod(int(ann.time_from_start_ns[i]), 1_000_000_000)))
            for i in range(len(ann.time_from_start_ns))])


@pytest.mark.parametrize('n_joints, n_points, names', [
    (6, 7, tuple(f'joint_{i}' for i in range(1, 7))), (3, 5, ('a', 'bb', 'ccc')), (1, 1, ('x',)), (2, 0, ('p', 'q')),
    (6, 20_000, tuple('abcdef'))])
def test_an_annotated_trajectory_encodes_as_rosbags_serializes_it(n_joints, n_points, names):
    """engine.messages.encode_joint_trajectory: byte for byte rosbags' CDR of the same JointTrajectory,
    names of every length (every alignment of the points), more points than one encoding slice."""
    from rv12l_dynamics.engine.annotate import AnnotatedTrajectory
    from rv12l_dynamics.engine.messages import decode_joint_trajectory, encode_joint_trajectory

    rng = np.random.default_rng(n_points)
    fields = [rng.normal(size=(n_points, n_joints)) * 100 for _ in range(4)]
    t_ns = np.cumsum(rng.integers(1, 3_000_000_000, size=n_points))
    ann = AnnotatedTrajectory(names, 1_765_432_100.123456789, t_ns, *fields, 100.0, 0)
    raw = encode_joint_trajectory(ann, 'base_link')
    assert raw == bytes(TS.serialize_cdr(_rosbags_trajectory(ann, 'base_link'), 'trajectory_msgs/msg/JointTrajectory'))
    if n_points:  # and the node's own decoder reads it back
        back = decode_joint_trajectory(bytes(raw), max_names=n_joints, max_points=n_points)
        np.testing.assert_array_equal(back.positions, fields[0])
        np.testing.assert_array_equal(back.accelerations, fields[2])
        np.testing.assert_array_equal(np.round(back.time_from_start_s * 1e9), t_ns)
