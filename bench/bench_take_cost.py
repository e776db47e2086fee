"""What rclpy's take of one raw message costs the taking process, by size (issue 13 item 3's floor).

    .venv/bin/python bench/bench_take_cost.py [--names 1000,100000,1000000] [--repeats 3] [--domain D]
        [--keep-heap MiB]

A publisher process sends joint_states messages of N names and N positions (10^6: 27.6 MB, as
bench_big_inputs' joint_states phase) one at a time; this process takes each with the call
rclpy's executor makes for a raw subscription (`Subscription.handle.take_message(type, True)`)
and times the one call that returns the message: wall time and this thread's CPU time, ms.
rclpy holds the GIL for the whole call (no gil_scoped_release in Subscription::take_message)
while the bytes are copied three times (Fast DDS's DataReader::take into a FastBuffer, into the
rmw serialized message, into a Python bytes), so every other Python thread of the process,
the control loop's included, waits at least that long. The size is known only after the take:
there is no byte cap that acts before it. Not a test: the figures depend on the machine and its
load (printed).

Most of that time is the kernel's: first touches of fresh pages (minor faults, printed), not the
copies. With --keep-heap MiB this process first calls rv12l_dynamics.heap.keep_heap with that pad
(torque_node's main() calls it with heap.HEAP_PAD_BYTES): the pages of one message's copies are
kept for the next one, if the pad holds them all.
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'  # before rclpy is imported

import argparse
from pathlib import Path
import resource
import subprocess
import sys
import time

from children import spawn  # noqa: E402

HERE = Path(__file__).resolve()
TOPIC = 'bench_take_cost/joint_states'


def _qos():
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


def publisher(names: list[int], repeats: int) -> int:
    """On each line of stdin, publish the next message (N names, N positions)."""
    import array

    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('bench_take_cost_pub')
    pub = node.create_publisher(JointState, TOPIC, _qos())
    for n in names:
        raw = serialize_message(JointState(name=[f'joint_{i}' for i in range(n)],
                                           position=array.array('d', bytes(8 * n))))
        for _ in range(repeats):
            sys.stdin.readline()
            pub.publish(raw)
            print(len(raw), flush=True)
    sys.stdin.readline()
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('role', nargs='?', default='run', choices=('run', 'pub'))
    ap.add_argument('--names', default='1000,100000,1000000', help='names per message, comma-separated')
    ap.add_argument('--repeats', type=int, default=3, help='messages of each size')
    ap.add_argument('--domain', type=int, default=None, help='ROS domain id (default: a free one)')
    ap.add_argument('--keep-heap', type=float, default=None, metavar='MiB',
                    help='call heap.keep_heap with this pad first (default: not called)')
    args = ap.parse_args()
    names = [int(n) for n in args.names.split(',')]
    if args.role == 'pub':
        return publisher(names, args.repeats)

    sys.path.insert(0, str(HERE.parent.parent))
    from rv12l_dynamics.heap import keep_heap
    from rv12l_dynamics.ros.domains import claim_domain

    if args.keep_heap is not None:
        print(f'heap kept, pad {args.keep_heap:g} MiB: {keep_heap(int(args.keep_heap * 2**20))}')

    domain, _lock = claim_domain(args.domain)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('bench_take_cost')
    sub = node.create_subscription(JointState, TOPIC, lambda _raw: None, _qos(), raw=True)
    pub = spawn([sys.executable, str(HERE), 'pub', '--names', args.names, '--repeats', str(args.repeats)],
                           env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    print(f'load average {"/".join(f"{x:.2f}" for x in os.getloadavg())}', flush=True)
    print(f'{"names":>9s} {"MB":>7s} {"wall ms":>9s} {"CPU ms":>8s} {"CPU ms/MB":>10s} {"faults":>7s}')
    try:
        deadline = time.monotonic() + 30
        while sub.get_publisher_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)  # (the publisher's side of the match)
        for n in names:
            for _ in range(args.repeats):
                pub.stdin.write('\n')
                pub.stdin.flush()
                size = int(pub.stdout.readline())
                while True:
                    faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
                    wall, cpu = time.perf_counter(), time.thread_time()
                    taken = sub.handle.take_message(JointState, True)
                    wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
                    faults = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - faults
                    if taken is not None:
                        break
                    time.sleep(0.001)  # (not yet whole: the take returns nothing, at once)
                assert len(taken[0]) == size
                print(f'{n:9d} {size / 1e6:7.2f} {wall * 1e3:9.2f} {cpu * 1e3:8.2f} {cpu * 1e3 / (size / 1e6):10.2f} {faults:7d}',
                      flush=True)
                del taken
        pub.stdin.write('\n')
        pub.stdin.flush()
    finally:
        pub.wait(10)
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'load average {"/".join(f"{x:.2f}" for x in os.getloadavg())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
