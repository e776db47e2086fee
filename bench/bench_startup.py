"""Start-up of torque_node: from process start to the first effort command, over DDS.

    .venv/bin/python bench/bench_startup.py [--runs 7] [--rate 1000] [--domain 61]

A peer in this process (its own rclpy context, loopback DDS, domain --domain) publishes
joint_states every 2 ms. Each run spawns `torque_node` (the pip-installed executable, as
`ros2 run` would) and times, from just before the spawn (time.monotonic):

* ready: the node's "commanding ..." log line (its constructor has finished: parameters,
  URDF, Pinocchio model, jump thresholds, publishers and subscriptions);
* first effort: the first effort_controller/commands message received here (adds DDS
  discovery and matching in both directions, and the first cycle).

The node is stopped with SIGINT after each run. Prints every run, then min and median.
"""

from __future__ import annotations

import os

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import argparse
import statistics
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_loop import NAMES, Q_HOME, claim, load, node_command, ros_env, spawn, stop  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--runs', type=int, default=7)
    parser.add_argument('--rate', type=float, default=1000.0, help='control_rate_hz of the node')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: a free one)')
    parser.add_argument('--timeout', type=float, default=20.0, help='give up on a run after this, s')
    parser.add_argument('--pythonpath', help='import rv12l_dynamics for torque_node from this folder first')
    args = parser.parse_args()
    args.domain = claim(args.domain)
    os.environ['ROS_DOMAIN_ID'] = str(args.domain)

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    context = Context()
    rclpy.init(context=context, domain_id=args.domain)
    peer = Node('startup_peer', context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    js_pub = peer.create_publisher(JointState, 'joint_states', qos)
    first: dict[str, float] = {}

    def on_effort(_msg):
        first.setdefault('effort', time.monotonic())

    peer.create_subscription(Float64MultiArray, 'effort_controller/commands', on_effort, qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(peer)
    running = [True]

    def spin():
        while running[0] and context.ok():
            executor.spin_once(timeout_sec=0.01)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    msg = JointState()
    msg.name = list(NAMES)
    msg.position = Q_HOME.tolist()
    msg.velocity = [0.0] * 6

    env = ros_env(args.domain)
    if args.pythonpath:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, (args.pythonpath, env.get('PYTHONPATH'))))
    print(f'# bench_startup: {args.runs} runs, control_rate_hz {args.rate:g}, domain {args.domain}, '
          f'load {load()}', flush=True)
    ready_s, effort_s = [], []
    for run in range(args.runs):
        first.clear()
        time.sleep(0.5)  # the previous node's effort commands still in flight
        first.clear()
        t0 = time.monotonic()
        proc = spawn([*node_command(), '--ros-args', '-p', f'control_rate_hz:={args.rate}'], env=env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

        def read_log(p=proc):
            for line in p.stdout:
                if 'commanding' in line:
                    first.setdefault('ready', time.monotonic())

        reader = threading.Thread(target=read_log, daemon=True)
        reader.start()
        deadline = t0 + args.timeout
        while 'effort' not in first and time.monotonic() < deadline and proc.poll() is None:
            now_ns = time.time_ns()
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 1_000_000_000)
            js_pub.publish(msg)
            time.sleep(0.002)
        stop(proc)
        reader.join(timeout=2)
        if 'effort' not in first:
            print(f'run {run + 1}: no effort command within {args.timeout:g} s (exit {proc.returncode})')
            continue
        ready = first.get('ready', float('nan')) - t0
        effort = first['effort'] - t0
        ready_s.append(ready)
        effort_s.append(effort)
        print(f'run {run + 1}: ready {ready:6.3f} s, first effort command {effort:6.3f} s  (load {load()})', flush=True)
    running[0] = False
    spinner.join(timeout=2)
    executor.shutdown()
    peer.destroy_node()
    rclpy.try_shutdown(context=context)
    if effort_s:
        print(f'ready:        min {min(ready_s):.3f} s, median {statistics.median(ready_s):.3f} s')
        print(f'first effort: min {min(effort_s):.3f} s, median {statistics.median(effort_s):.3f} s, '
              f'max {max(effort_s):.3f} s over {len(effort_s)} runs (target < 2 s)')
    return 0 if len(effort_s) == args.runs else 1


if __name__ == '__main__':
    sys.exit(main())
