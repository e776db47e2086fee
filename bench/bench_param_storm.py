"""A storm of SetParameters requests on torque_node, over DDS: answered requests, command rate.

    .venv/bin/python bench/bench_param_storm.py [--rate-hz 100] [--seconds 10] [--domain 64]
                                                [--pythonpath DIR]
    .venv/bin/python bench/bench_param_storm.py rec OUT_FILE   (the recorder it starts)

A peer in this process (its own rclpy context, loopback DDS) publishes joint_states every
4 ms, counts the node's effort commands, and sends SetParameters requests at --rate-hz for
--seconds through rclpy's AsyncParameterClient, cycling through:

* diagnostics.hardware_id of 100 000 characters;
* diagnostics.period_s of 1e-6 s;
* payload.mass_kg 11 and 12 kg (valid: the dynamics are rebuilt);
* jumps.torque_step_nm.joint_2 200 and 180 N m (valid, stricter than at start-up: the jump
  thresholds are rebuilt).

(A node that takes the first two keeps them for the rest of the storm.) The effort
commands are counted by a recorder of their own (`bench_param_storm.py rec`, another
process: in this one the storm's own threads would slow the counting), stamped with
CLOCK_MONOTONIC, which is the same in both processes.

Figures: requests answered (within --grace s after the storm) over requests sent, and of
those how many succeeded; the effort commands received per second before the storm and in
each second of it (min / median / max); the node's CPU over the storm. `--pythonpath DIR`
makes torque_node import rv12l_dynamics from DIR first (the "before" figures:
`--pythonpath /work/main` on the tree before the change). Prints figures, asserts nothing.
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import argparse
import bisect
import statistics
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_loop import NAMES, Q_HOME, claim, cpu_s, load, node_command, ros_env, spawn, stop  # noqa: E402

REQUESTS = (
    ('diagnostics.hardware_id', 'x' * 100_000), ('diagnostics.period_s', 1e-6),
    ('payload.mass_kg', 11.0), ('payload.mass_kg', 12.0),
    ('jumps.torque_step_nm.joint_2', 200.0), ('jumps.torque_step_nm.joint_2', 180.0),
)


def per_second(times: list[float], start: float, end: float) -> list[int]:
    """Counts of the sorted `times` in each whole second from start to end."""
    return [bisect.bisect_left(times, t + 1.0) - bisect.bisect_left(times, t)
            for t in (start + i for i in range(int(end - start)))]


def record(out: str) -> int:
    """The recorder: arrival times (CLOCK_MONOTONIC, s) of the effort commands, written to
    `out` at SIGINT."""
    import signal

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64MultiArray

    stopped = []
    signal.signal(signal.SIGINT, lambda *_: stopped.append(1))
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ['ROS_DOMAIN_ID']),
               signal_handler_options=SignalHandlerOptions.NO)
    node = Node('storm_recorder', context=context)
    times: list[float] = []

    def on_effort(_msg):
        if not times:
            open(out + '.up', 'w').close()  # matched: the orchestrator may start its baseline
        times.append(time.monotonic())

    node.create_subscription(Float64MultiArray, 'effort_controller/commands', on_effort,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    while not stopped:
        executor.spin_once(timeout_sec=0.05)
    with open(out, 'w') as f:
        f.write('\n'.join(f'{t:.6f}' for t in times))
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    return 0


def main() -> int:
    if sys.argv[1:2] == ['rec']:
        return record(sys.argv[2])
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rate-hz', type=float, default=100.0, help='SetParameters requests per second')
    parser.add_argument('--seconds', type=float, default=10.0, help='length of the storm, s')
    parser.add_argument('--baseline', type=float, default=3.0, help='seconds of command rate before the storm')
    parser.add_argument('--grace', type=float, default=10.0, help='how long after the storm an answer counts, s')
    parser.add_argument('--control-rate', type=float, default=500.0, help='control_rate_hz of the node')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: a free one)')
    parser.add_argument('--pythonpath', help='import rv12l_dynamics for torque_node from this folder first')
    args = parser.parse_args()
    args.domain = claim(args.domain)
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    env = ros_env(args.domain)
    if args.pythonpath:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, (args.pythonpath, env.get('PYTHONPATH'))))
    proc = spawn([*node_command(), '--ros-args', '-p', f'control_rate_hz:={args.control_rate}'],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rec_file = tempfile.NamedTemporaryFile(prefix='storm_efforts_', suffix='.txt', delete=False).name
    rec = spawn([sys.executable, os.path.abspath(__file__), 'rec', rec_file], env=ros_env(args.domain))

    context = Context()
    rclpy.init(context=context, domain_id=args.domain)
    peer = Node('storm_peer', context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    js_pub = peer.create_publisher(JointState, 'joint_states', qos)
    commands = [0]  # seen here, only to know the node is up

    def on_effort(_msg):
        commands[0] += 1

    peer.create_subscription(Float64MultiArray, 'effort_controller/commands', on_effort, qos)
    state = JointState(name=list(NAMES), position=Q_HOME.tolist(), velocity=[0.0] * 6)

    def publish_state():
        state.header.stamp.sec, state.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        js_pub.publish(state)

    peer.create_timer(0.004, publish_state)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(peer)
    def spin():
        try:
            executor.spin()
        except ExternalShutdownException:
            pass  # the end: the context shut down

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    client = AsyncParameterClient(peer, 'torque_node')
    print(f'# bench_param_storm: {args.rate_hz:g} requests/s for {args.seconds:g} s, control_rate_hz '
          f'{args.control_rate:g}, pythonpath {args.pythonpath or "(installed)"}, load {load()}', flush=True)
    try:
        if not client.wait_for_services(timeout_sec=30.0) or not wait(lambda: commands[0] > 100 and os.path.exists(rec_file + '.up'), 30):
            print('the node did not come up')
            return 1
        time.sleep(args.baseline)
        t_storm = time.monotonic()
        cpu0 = cpu_s(proc.pid)
        futures = []
        period = 1.0 / args.rate_hz
        n = int(args.rate_hz * args.seconds)
        for i in range(n):
            name, value = REQUESTS[i % len(REQUESTS)]
            futures.append(client.set_parameters([Parameter(name, value=value)]))
            time.sleep(max(0.0, t_storm + (i + 1) * period - time.monotonic()))
        t_end = time.monotonic()
        cpu1 = cpu_s(proc.pid)
        wait(lambda: all(f.done() for f in futures), args.grace)
        answered = [f for f in futures if f.done() and f.result() is not None]
        ok = sum(1 for f in answered if f.result().results and f.result().results[0].successful)
        stop(rec)
        with open(rec_file) as f:
            times = sorted(float(x) for x in f.read().split())
        os.unlink(rec_file)
        os.unlink(rec_file + '.up')
        before = per_second(times, t_storm - args.baseline, t_storm)
        during = per_second(times, t_storm, t_end)
        print(f'requests answered: {len(answered)} of {n} ({ok} successful, {len(answered) - ok} refused) '
              f'within {args.grace:g} s of the storm\'s end')
        print(f'effort commands/s before the storm: {statistics.median(before):.0f} median '
              f'(target {args.control_rate:g})')
        print(f'effort commands/s during the storm: min {min(during)}, median {statistics.median(during):.0f}, '
              f'max {max(during)} over {len(during)} s')
        print(f'node CPU during the storm: {100 * (cpu1 - cpu0) / (t_end - t_storm):.0f} % of a core; '
              f'alive {proc.poll() is None}; load {load()}')
    finally:
        stop(proc)
        stop(rec)
        rclpy.try_shutdown(context=context)
        spinner.join(timeout=2)
        executor.shutdown()
        peer.destroy_node()
    return 0


def wait(predicate, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


if __name__ == '__main__':
    sys.exit(main())
