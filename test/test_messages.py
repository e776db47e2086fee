"""Message conversions and serialized templates, checked against rosbags' own CDR serializer."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from rv12l_dynamics.messages import SerializedTemplate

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

    from rv12l_dynamics.messages import JointStateDecoder, stamp_s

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
            assert got[1].tobytes() == np.asarray(msg.position, float).tobytes()
            assert got[2].tobytes() == np.asarray(msg.velocity, float).tobytes()
            assert got[3] == stamp_s(msg.header.stamp)


def test_joint_state_decoder_notices_a_changed_layout_and_refuses_other_bytes():
    from rv12l_dynamics.messages import JointStateDecoder

    dec = JointStateDecoder()
    six = [f'joint_{i}' for i in range(1, 7)]
    assert dec.decode(rclpy_joint_state(six, np.ones(6), np.zeros(6)))[0] == tuple(six)
    # Same size, one name changed: the fixed bytes differ, the layout is learnt again.
    renamed = six[:5] + ['joint_X']
    assert dec.decode(rclpy_joint_state(renamed, np.ones(6), np.zeros(6)))[0] == tuple(renamed)
    nan = dec.decode(rclpy_joint_state(six, [np.nan] * 6, np.zeros(6)))
    assert np.isnan(nan[1]).all()  # decoded as sent: the pipeline rejects it
    raw = rclpy_joint_state(six, np.ones(6), np.zeros(6))
    assert dec.decode(raw[:40]) is None  # truncated
    assert dec.decode(b'\x00\x00' + raw[2:]) is None  # big-endian encapsulation: rclpy decodes those
    assert dec.decode(raw + bytes(64)) is None  # trailing bytes far beyond Fast-CDR's slack
    assert dec.decode(b'') is None
    # rosbags' serializer writes no end padding; both are read.
    ts_raw = bytes(TS.serialize_cdr(joint_state((5, 6), np.arange(6.0), np.ones(6), []), 'sensor_msgs/msg/JointState'))
    got = dec.decode(ts_raw)
    assert got[1].tolist() == list(np.arange(6.0)) and got[3] == 5 + 6e-9
