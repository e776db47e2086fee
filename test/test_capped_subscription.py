"""The node's input reader (ros/capped_subscription.py) over real DDS, in this process: a
publisher and a CappedReader on one node of a context of the test's own domain. Nothing drains
the inboxes here, so what the reader keeps is seen as the node's loop would find it."""

from __future__ import annotations

import time

import pytest

from rv12l_dynamics.ros import capped_subscription

pytestmark = pytest.mark.skipif(capped_subscription.supported() is not None,
                                reason=f'reader not supported here: {capped_subscription.supported()}')


@pytest.fixture
def pair(ros_env):
    """(node, publishers {topic: publisher}, reader of depth 3, cap 4096 bytes), torn down after."""
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('capped_reader_test', context=context)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {'joint_states': node.create_publisher(JointState, 'joint_states', qos),
            'tool_wrench': node.create_publisher(WrenchStamped, 'tool_wrench', qos)}
    reader = capped_subscription.CappedReader(
        node, [('joint_states', JointState, qos, 4096), ('tool_wrench', WrenchStamped, qos, 4096)], depth=3)
    reader.start()
    try:
        end = time.monotonic() + 10
        while any(p.get_subscription_count() == 0 for p in pubs.values()) and time.monotonic() < end:
            time.sleep(0.01)
        yield node, pubs, reader
    finally:
        reader.stop()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def wait_for(predicate, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_messages_arrive_as_the_bytes_published_and_a_flood_keeps_to_its_topic(pair):
    from rclpy.serialization import serialize_message
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    _, pubs, reader = pair
    state = serialize_message(JointState(name=['joint_1'], position=[0.5]))
    pubs['joint_states'].publish(state)
    assert wait_for(lambda: len(reader.inboxes['joint_states']) == 1)
    wrenches = [serialize_message(WrenchStamped(header=Header(frame_id=f'w{i}')))
                for i in range(20)]
    for raw in wrenches:
        pubs['tool_wrench'].publish(raw)
    # Nobody drains: the wrench inbox keeps its last 3, the state stays.
    assert wait_for(lambda: list(reader.inboxes['tool_wrench']) == wrenches[-3:]), list(reader.inboxes['tool_wrench'])
    assert list(reader.inboxes['joint_states']) == [state]
    assert not reader.refused and reader.take_errors == 0


def test_a_message_over_the_cap_is_refused_unread_and_the_next_one_taken(pair):
    import array

    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    _, pubs, reader = pair
    big = serialize_message(JointState(name=[f'j{i}' for i in range(2000)], position=array.array('d', bytes(16000))))
    small = serialize_message(JointState(name=['joint_1'], position=[0.25]))
    pubs['joint_states'].publish(big)
    pubs['joint_states'].publish(small)
    assert wait_for(lambda: len(reader.inboxes['joint_states']) == 1)
    assert list(reader.refused) == [capped_subscription.TooBig('joint_states', len(big))]
    assert list(reader.inboxes['joint_states']) == [small]


def test_stop_ends_the_thread(pair):
    _, _, reader = pair
    assert reader.alive()
    reader.stop()
    assert not reader.alive()
    reader.stop()  # (again, as the node's teardown may: nothing happens)
