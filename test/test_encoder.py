"""The one encoder of the node's outputs (engine/encoder.py): its bytes are rosbags'
serialization of the same messages, and rclpy reads them back as the messages the node
used to build field by field."""

from __future__ import annotations

import numpy as np
import pytest

from rv12l_dynamics.engine.diagnostics import Status
from rv12l_dynamics.engine.encoder import OutputEncoder, diagnostic_array
from rv12l_dynamics.engine.messages import TORQUE_TERMS, torque_terms_layout

JOINTS = tuple(f'joint_{i}' for i in range(1, 7))
T_NS = 1_700_000_000_123_456_789
STATUSES = [Status(2, 'torque_node: jumps', 'joint_5 flipped', 'rv12l', [('joint', 'joint_5'), ('été', 'ünïcode')]),
            Status(0, 'torque_node: loop', '', '', [])]


def _values(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return tuple(rng.normal(size=(n, len(JOINTS))) for _ in range(3)) + (rng.normal(size=(n, len(TORQUE_TERMS), len(JOINTS))),)


@pytest.mark.parametrize('joints', [JOINTS, JOINTS[:3], ('a',)])
def test_bytes_are_rosbags_serialization(joints):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    n = len(joints)
    tau, q, qd, terms = (v[0, ..., :n] for v in _values(1))
    enc = OutputEncoder(joints)
    stamp = t['builtin_interfaces/msg/Time'](sec=T_NS // 10 ** 9, nanosec=T_NS % 10 ** 9)
    header = t['std_msgs/msg/Header'](stamp=stamp, frame_id='')
    layout, dim = t['std_msgs/msg/MultiArrayLayout'], t['std_msgs/msg/MultiArrayDimension']
    effort = t['std_msgs/msg/Float64MultiArray'](layout=layout(dim=[], data_offset=0), data=tau)
    assert enc.effort(tau) == bytes(ts.serialize_cdr(effort, 'std_msgs/msg/Float64MultiArray'))
    ff = t['sensor_msgs/msg/JointState'](header=header, name=list(joints), position=q, velocity=qd, effort=tau)
    assert enc.feedforward(T_NS, q, qd, tau) == bytes(ts.serialize_cdr(ff, 'sensor_msgs/msg/JointState'))
    dims = [dim(label=lb, size=s, stride=st) for lb, s, st in torque_terms_layout(joints)]
    msg = t['std_msgs/msg/Float64MultiArray'](layout=layout(dim=dims, data_offset=0), data=terms.ravel())
    assert enc.terms(terms) == bytes(ts.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray'))
    ds, kv = t['diagnostic_msgs/msg/DiagnosticStatus'], t['diagnostic_msgs/msg/KeyValue']
    arr = t['diagnostic_msgs/msg/DiagnosticArray'](header=header, status=[
        ds(level=s.level, name=s.name, message=s.message, hardware_id=s.hardware_id,
           values=[kv(key=k, value=v) for k, v in s.values]) for s in STATUSES])
    assert diagnostic_array(STATUSES, T_NS) == bytes(ts.serialize_cdr(arr, 'diagnostic_msgs/msg/DiagnosticArray'))


def test_many_cycles_are_the_single_ones_and_the_templates():
    enc = OutputEncoder(JOINTS)
    tau, q, qd, terms = _values(5, seed=3)
    t_ns = T_NS + np.arange(5, dtype=np.int64) * 999_999_937
    eff, ff, trm = enc.cycles(t_ns, tau, q, qd, terms)
    effort_t, ff_t, terms_t = enc.templates()
    for k in range(5):
        assert eff[k].tobytes() == enc.effort(tau[k])
        assert ff[k].tobytes() == enc.feedforward(int(t_ns[k]), q[k], qd[k], tau[k])
        assert trm[k].tobytes() == enc.terms(terms[k])
        effort_t.arrays[0][:] = tau[k]
        ff_t.set_stamp_ns(int(t_ns[k]))
        for arr, v in zip(ff_t.arrays, (q[k], qd[k], tau[k])):
            arr[:] = v
        terms_t.arrays[0][:] = terms[k].ravel()
        assert (effort_t.bytes(), ff_t.bytes(), terms_t.bytes()) == (eff[k].tobytes(), ff[k].tobytes(),
                                                                     trm[k].tobytes())


def test_rclpy_reads_them_as_the_messages():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    enc = OutputEncoder(JOINTS)
    tau, q, qd, terms = (v[0] for v in _values(1, seed=7))
    m = deserialize_message(enc.effort(tau), Float64MultiArray)
    assert list(m.data) == tau.tolist() and not m.layout.dim
    m = deserialize_message(enc.feedforward(T_NS, q, qd, tau), JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == divmod(T_NS, 10 ** 9)
    assert tuple(m.name) == JOINTS and list(m.position) == q.tolist() and list(m.velocity) == qd.tolist()
    assert list(m.effort) == tau.tolist()
    m = deserialize_message(enc.terms(terms), Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in m.layout.dim] == torque_terms_layout(JOINTS)
    assert list(m.data) == terms.ravel().tolist()
    m = deserialize_message(diagnostic_array(STATUSES, T_NS), DiagnosticArray)
    assert [(s.level, s.name, s.message, s.hardware_id, [(v.key, v.value) for v in s.values]) for s in m.status] == [
        (bytes([s.level]), s.name, s.message, s.hardware_id, s.values) for s in STATUSES]
