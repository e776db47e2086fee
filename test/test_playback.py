"""ros/playback: a bag's player waits for its publishers to match the subscribers it sees."""

from __future__ import annotations

import subprocess
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from std_msgs.msg import String

from rv12l_dynamics.ros.playback import PlaybackError, _qos, wait_for_peers, wait_matched

SUBSCRIBER = """
import sys, rclpy
from rclpy.node import Node
from std_msgs.msg import String
rclpy.init()
node = Node('listener')
got = []
node.create_subscription(String, '/played', lambda m: got.append(m.data), 10)
print('subscribed', flush=True)
while not got:
    rclpy.spin_once(node, timeout_sec=0.1)
print('got', got[0], flush=True)
"""


def test_the_first_message_after_wait_matched_reaches_a_subscriber_just_seen(ros_env):
    """A subscriber in another process appears in the graph; a publisher created then and
    waited for with wait_matched() has matched it, and its first message arrives (with a
    fixed 0.5 s, the demo's first trajectory reached no one once under load: its writer had
    not matched the trajectory receiver that had just appeared)."""
    listener = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], env=ros_env, stdout=subprocess.PIPE, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    try:
        node = Node('player', context=context)
        assert listener.stdout.readline().strip() == 'subscribed'
        deadline = time.monotonic() + 30
        while node.count_subscribers('/played') == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        pub = node.create_publisher(String, '/played', _qos())
        wait_matched(node, [pub])
        assert pub.get_subscription_count() == node.count_subscribers('/played') == 1
        pub.publish(String(data='first'))
        out, _ = listener.communicate(timeout=30)  # (a lost message: it waits, killed after 30 s)
        assert out.strip() == 'got first'
    finally:
        listener.kill()
        listener.wait()
        rclpy.try_shutdown(context=context)


def test_a_player_that_subscribes_the_topic_itself_waits_for_another_subscriber(ros_env):
    """The demo's recorder subscribes joint_trajectory too: counted as a subscriber, it let the
    demo play before torque_node's trajectory receiver (a process of its own, discovered apart)
    was in the graph, and the one trajectory reached no one (both seams, at load 12).
    wait_for_peers() does not count the node's own endpoints."""
    context = Context()
    rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    listener = None
    try:
        node = Node('player', context=context)
        node.create_subscription(String, '/played', lambda _m: None, _qos())
        assert node.count_subscribers('/played') == 1  # what the demo waited for
        started = time.monotonic()
        try:
            wait_for_peers(node, subscribed=['/played'], timeout_s=1.0)
        except PlaybackError as err:
            assert 'a subscriber of /played' in str(err)
        else:
            raise AssertionError("wait_for_peers returned with only the node's own subscription")
        assert time.monotonic() - started >= 1.0
        listener = subprocess.Popen([sys.executable, '-c', SUBSCRIBER], env=ros_env, stdout=subprocess.PIPE, text=True)
        assert listener.stdout.readline().strip() == 'subscribed'
        wait_for_peers(node, subscribed=['/played'], timeout_s=30.0)
        pub = node.create_publisher(String, '/played', _qos())
        wait_matched(node, [pub])
        pub.publish(String(data='first'))
        out, _ = listener.communicate(timeout=30)  # (a lost message: it waits, killed after 30 s)
        assert out.strip() == 'got first'
    finally:
        if listener is not None:
            listener.kill()
            listener.wait()
        rclpy.try_shutdown(context=context)


def test_a_topic_or_remap_the_bag_does_not_have_is_one_line(ros_env):
    """`--topics /joint_state` (for /joint_states): a KeyError traceback after the whole bag was
    opened (rosbags reads every connection when given none); `--remap /joint_state:=...`
    played the bag unremapped, silently."""
    from pathlib import Path

    bag = Path(__file__).resolve().parent.parent / 'bags' / 'gravity_only'
    for extra, message in ((['--topics', '/joint_state'], '--topics /joint_state: the bag has no such topic'),
                           (['--remap', '/joint_state:=/cell_1/joint_states'],
                            '--remap /joint_state: the bag has no such topic')):
        out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', 'play', str(bag), *extra], env=ros_env,
                             capture_output=True, text=True, timeout=60)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and message in lines[0], out.stderr
        assert '/joint_states' in lines[0], lines  # what the bag has
