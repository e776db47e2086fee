"""Bags over DDS: play a bag's messages with their timing, record topics into a bag.

`ros2 bag play` and `ros2 bag record` are not installable from PyPI; these two small tools
do what the demo and the tests need of them with rclpy and rosbags. Messages travel as the
serialized bytes the bag holds (rclpy publishes and receives raw CDR), so nothing is
converted on the way. rclpy is imported only when they run.
"""

from __future__ import annotations

from dataclasses import dataclass
import importlib
from pathlib import Path
import time
from typing import TYPE_CHECKING

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.bags.outputs import BAG, claim

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence


class PlaybackError(Rv12lError):
    """A bag that cannot be played, or a recording that cannot be written."""


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    pkg, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError) as err:
        raise PlaybackError(f'message type {msgtype} is not installed') from err


def _qos(depth: int = 1000):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


DISCOVERY_TIMEOUT_S = 10.0
"""How long (s) play() waits for its new publishers to match the subscriptions the graph
already shows, before the first message goes out."""


def wait_matched(node, pubs, timeout_s: float = DISCOVERY_TIMEOUT_S) -> None:
    """Wait (at least 0.5 s, at most timeout_s) until each of the publishers `pubs` has matched
    as many subscriptions as `node`'s graph shows on its topic. The graph sees a subscriber
    before a new publisher's DDS writer has matched it: a message published in between reaches
    no one (the demo's first trajectory, to a trajectory receiver that had just appeared, was
    lost under load after a fixed 0.5 s)."""
    start = time.monotonic()
    time.sleep(0.5)  # (the subscriber's side of the match, which no count shows)
    while (any(pub.get_subscription_count() < node.count_subscribers(pub.topic_name) for pub in pubs)
           and time.monotonic() - start < timeout_s):
        time.sleep(0.01)


def wait_for_peers(node, *, subscribed: Sequence[str] = (), published: Sequence[str] = (),
                   timeout_s: float = 60.0) -> None:
    """Wait until each topic of `subscribed` has a subscription, and each of `published` a
    publisher, of a node other than `node` in its graph (endpoints of unknown node count: DDS
    has them).

    `node`'s own endpoints do not count: the demo's recorder of joint_trajectory passed for
    torque_node's trajectory receiver, whose process is discovered apart from the node's, and
    the bag's one trajectory went out before the receiver was known (lost in both seams of a
    demo at load 12).

    Raises:
        PlaybackError: not all there within timeout_s (the topics missing named).
    """
    me = (node.get_namespace().rstrip('/'), node.get_name())

    def others(infos) -> bool:
        return any((info.node_namespace.rstrip('/'), info.node_name) != me for info in infos)

    deadline = time.monotonic() + timeout_s
    while True:
        missing = ([f'a subscriber of {t}' for t in subscribed if not others(node.get_subscriptions_info_by_topic(t))]
                   + [f'a publisher of {t}' for t in published if not others(node.get_publishers_info_by_topic(t))])
        if not missing:
            return
        if time.monotonic() > deadline:
            raise PlaybackError(f'no other node showed {" or ".join(missing)} within {timeout_s:g} s')
        time.sleep(0.05)


@dataclass
class PlayStats:
    """What play() sent: messages, bag span (s) and wall time it took (s)."""

    messages: int
    bag_duration_s: float
    wall_s: float


def play(node, bag: str | Path, *, rate: float = 1.0, clock_hz: float = 0.0,
         topics: Sequence[str] | None = None, remap: Mapping[str, str] | None = None,
         spin: Callable[[float], None] | None = None, should_stop: Callable[[], bool] | None = None) -> PlayStats:
    """Publish a bag's messages from `node` at their recorded times (scaled by 1/rate).

    Args:
        node: an rclpy Node to publish from.
        bag: the bag directory (sqlite3 or MCAP).
        rate: playback speed factor (2.0: twice as fast).
        clock_hz: also publish /clock (rosgraph_msgs/Clock) at this rate, s of bag time, as
            `ros2 bag play --clock HZ` does, for nodes with use_sim_time; 0: no clock.
        topics: only these topics (default: all).
        remap: topic name changes, bag name to published name.
        spin: called with the seconds to wait between messages (e.g. an executor's
            spin_once), default time.sleep.
        should_stop: polled between messages; True ends the playback early.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from rosgraph_msgs.msg import Clock

    remap = dict(remap or {})
    wait = spin or time.sleep
    try:
        reader = AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        reader.open()
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a bad bag
        raise PlaybackError(f'cannot open bag {bag}: {err}') from err
    clock_pub = node.create_publisher(Clock, '/clock', 10) if clock_hz > 0 else None
    try:
        # A topic named that the bag lacks (a typo): rosbags reads every connection when given
        # none (a KeyError here), and a remap of it changes nothing.
        have = sorted({c.topic for c in reader.connections})
        for option, names in (('--topics', topics or ()), ('--remap', remap)):
            missing = [t for t in names if t not in have]
            if missing:
                raise PlaybackError(f'{option} {missing[0]}: the bag has no such topic (it has {", ".join(have)})')
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        pubs = {c.id: node.create_publisher(message_class(c.msgtype), remap.get(c.topic, c.topic), _qos())
                for c in conns}
        wait_matched(node, [*pubs.values(), *([clock_pub] if clock_pub is not None else [])])
        t0_bag = reader.start_time
        t0_wall = time.monotonic()
        clock_period_ns = int(1e9 / clock_hz) if clock_hz > 0 else 0
        next_clock_ns = t0_bag
        count = 0

        def publish_clock(upto_ns: int) -> None:
            nonlocal next_clock_ns
            while clock_pub is not None and next_clock_ns <= upto_ns:
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(next_clock_ns, 1_000_000_000)
                clock_pub.publish(msg)
                next_clock_ns += clock_period_ns

        def wait_until(t_ns: int) -> None:
            while True:
                due = t0_wall + (t_ns - t0_bag) * 1e-9 / rate
                left = due - time.monotonic()
                if left <= 0:
                    return
                if clock_pub is not None and next_clock_ns < t_ns:
                    # Sleep only to the next clock tick, then publish it.
                    tick_due = t0_wall + (next_clock_ns - t0_bag) * 1e-9 / rate
                    wait(max(0.0, tick_due - time.monotonic()))
                    publish_clock(min(t_ns, t0_bag + int((time.monotonic() - t0_wall) * rate * 1e9)))
                else:
                    wait(min(left, 0.05))

        for conn, t_ns, raw in reader.messages(connections=conns):
            if should_stop is not None and should_stop():
                break
            wait_until(t_ns)
            publish_clock(t_ns)
            pubs[conn.id].publish(bytes(raw))
            count += 1
        end_ns = reader.end_time
        return PlayStats(count, (end_ns - t0_bag) * 1e-9, time.monotonic() - t0_wall)
    finally:
        reader.close()


class Recorder:
    """Records topics received by `node` into memory, then writes them as a bag.

    Messages are kept as the serialized bytes DDS delivered, stamped with the node's
    clock at reception (sim time with use_sim_time), as `ros2 bag record` does.
    """

    def __init__(self, node, topics: Mapping[str, str]) -> None:
        """topics: name to message type ('sensor_msgs/msg/JointState')."""
        self.node = node
        self.topics: dict[str, str] = {}
        self._resolved: dict[str, str] = {}
        self.messages: list[tuple[str, int, bytes]] = []
        for topic, msgtype in topics.items():
            # The bag holds fully qualified names, as `ros2 bag record` writes them.
            name = self._resolved[topic] = node.resolve_topic_name(topic)
            node.create_subscription(message_class(msgtype), name,
                                     lambda raw, name=name: self._take(name, raw), _qos(), raw=True)
            self.topics[name] = msgtype

    def _take(self, topic: str, raw: bytes) -> None:
        self.messages.append((topic, self.node.get_clock().now().nanoseconds, raw))

    def count(self, topic: str) -> int:
        """Messages recorded on `topic` (as given to the constructor, or fully qualified)."""
        name = self._resolved.get(topic, topic)
        return sum(1 for t, _, _ in self.messages if t == name)

    def write(self, path: str | Path, storage: str = 'sqlite3') -> Path:
        """Write what was recorded to a new bag at `path` (outputs.claim'ed; temporary name,
        then renamed; storage file NAME_0.<ext> as `ros2 bag record` names it)."""
        from rv12l_dynamics.bags.writer import write_bag

        messages = ((topic, self.topics[topic], t_ns, raw) for topic, t_ns, raw in
                    sorted(self.messages, key=lambda m: m[1]))
        return write_bag(claim(path, BAG), messages, storage, connections=list(self.topics.items()))
