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
