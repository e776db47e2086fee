"""Where a big message stalls a 500 Hz rclpy timer: in the process that takes it, or anywhere.

    .venv/bin/python bench/bench_take_stall.py [--points 99999 | --joint-states 1000000] [--count 5] [--domain 65]

A bare rclpy node runs a 2 ms timer and records the gaps between its ticks while a publisher
process sends `--count` serialized JointTrajectory messages of 99 999 points (8.8 MB) 1 s apart
(or, with --joint-states N, JointState messages of N names and positions: 10^6 is 27.6 MB, as
bench_big_inputs' joint_states phase). Four set-ups, one after the other:

* nobody: the publisher sends, nobody subscribes (the baseline of the timer);
* in-process: the timer's node also subscribes to them (raw), in the same executor;
* other thread: a second node subscribes, spun by a second executor in another thread;
* other process: a separate process subscribes; the timer's process takes nothing.

Printed: the longest gap and the 99.9th percentile, ms, per set-up (the issue 13 item 3 target is
a longest gap under 10 ms). Not a test: figures depend on the machine and its load (printed).
The question it answers for a design: does taking big messages in a receiver process, and not
in torque_node's, keep the control loop's timer on time?
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'  # before rclpy is imported

import argparse
import sys
import threading
import time

from children import spawn  # noqa: E402

TOPIC = 'bench_take_stall/big'


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def _type(joint_states: int):
    if joint_states:
        from sensor_msgs.msg import JointState
        return JointState
    from trajectory_msgs.msg import JointTrajectory
    return JointTrajectory


def publisher(domain: int, points: int, count: int, joint_states: int) -> None:
    import array

    import rclpy
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import JointTrajectoryPoint

    rclpy.init(domain_id=domain)
    node = rclpy.create_node('bench_take_stall_pub')
    msg_type = _type(joint_states)
    pub = node.create_publisher(msg_type, TOPIC, _qos())
    msg = msg_type()
    if joint_states:
        msg.name = [f'joint_{i}' for i in range(joint_states)]
        msg.position = array.array('d', bytes(8 * joint_states))
    else:
        msg.joint_names = [f'joint_{i}' for i in range(1, 7)]
        q = array.array('d', [0.1] * 6)
        msg.points = [JointTrajectoryPoint(positions=q, time_from_start=Duration(sec=i // 1000, nanosec=(i % 1000) * 1_000_000))
                      for i in range(points)]
    raw = serialize_message(msg)
    print(f'    (publishing {len(raw) / 1e6:.1f} MB messages)', flush=True)
    time.sleep(3.0)  # discovery
    for _ in range(count):
        pub.publish(raw)
        time.sleep(1.0)
    time.sleep(2.0)


def receiver(domain: int, seconds: float, joint_states: int) -> None:
    import rclpy

    rclpy.init(domain_id=domain)
    node = rclpy.create_node('bench_take_stall_rx')
    got = []
    node.create_subscription(_type(joint_states), TOPIC, lambda raw: got.append(len(raw)), _qos(), raw=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(f'    (receiver process took {len(got)} messages)')


def timed(domain: int, setup: str, seconds: float, joint_states: int) -> tuple[float, float, int]:
    """(longest gap ms, 99.9th percentile ms, messages taken here) of a 2 ms timer."""
    import numpy as np
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    msg_type = _type(joint_states)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('bench_take_stall_ctl', context=context)
    gaps, last, got = [], [None], []

    def tick() -> None:
        t = time.monotonic()
        if last[0] is not None:
            gaps.append(t - last[0])
        last[0] = t
    node.create_timer(0.002, tick)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    if setup == 'in-process':
        node.create_subscription(msg_type, TOPIC, lambda raw: got.append(len(raw)), _qos(), raw=True)
    elif setup == 'other thread':
        rx = rclpy.create_node('bench_take_stall_rx_thread', context=context)
        rx.create_subscription(msg_type, TOPIC, lambda raw: got.append(len(raw)), _qos(), raw=True)
        other = SingleThreadedExecutor(context=context)
        other.add_node(rx)

        def spin_other() -> None:
            try:
                other.spin()
            except ExternalShutdownException:
                pass  # the context shut down at the end of the run
        threading.Thread(target=spin_other, daemon=True).start()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    rclpy.try_shutdown(context=context)
    g = np.array(gaps) * 1e3
    return float(g.max()), float(np.percentile(g, 99.9)), len(got)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('role', nargs='?', default='run', choices=('run', 'pub', 'rx'))
    ap.add_argument('--points', type=int, default=99_999, help='trajectory points per message (99 999: 8.8 MB)')
    ap.add_argument('--joint-states', type=int, default=0, metavar='N',
                    help='JointState messages of N names instead (10^6: 27.6 MB)')
    ap.add_argument('--count', type=int, default=5, help='messages, 1 s apart')
    ap.add_argument('--domain', type=int, default=65, help='ROS domain id of the runs')
    args = ap.parse_args()
    seconds = 3.0 + args.count + 2.0
    if args.role == 'pub':
        publisher(args.domain, args.points, args.count, args.joint_states)
        return 0
    if args.role == 'rx':
        receiver(args.domain, seconds, args.joint_states)
        return 0
    me = [sys.executable, __file__, '--points', str(args.points), '--count', str(args.count),
          '--domain', str(args.domain), '--joint-states', str(args.joint_states)]
    what = f'joint_states of {args.joint_states} names' if args.joint_states else f'trajectories of {args.points} points'
    print(f'load average {os.getloadavg()[0]:.2f}; {args.count} {what}, 1 s apart')
    print(f'  {"set-up":<15}{"longest gap ms":>16}{"p99.9 ms":>10}{"taken here":>12}')
    for setup in ('nobody', 'in-process', 'other thread', 'other process'):
        procs = [spawn([*me, 'pub'])]
        if setup == 'other process':
            procs.append(spawn([*me, 'rx']))
        worst, p999, taken = timed(args.domain, setup, seconds, args.joint_states)
        for p in procs:
            p.wait(timeout=60)
        print(f'  {setup:<15}{worst:>16.1f}{p999:>10.1f}{taken:>12d}')
    print(f'load average {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
