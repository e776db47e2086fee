"""The longest gap between torque_node's effort commands while big inputs arrive (issue 13, item 3).

    .venv/bin/python bench/bench_big_inputs.py [--pythonpath TREE]... [--receiver MODE[,MODE]...] [--rate 500] [--fifo P]

For each tree (each --pythonpath, the folder rv12l_dynamics is imported from; default: this
one), three processes on this machine, loopback DDS: torque_node at --rate Hz; a peer
(`bench_big_inputs.py peer`) that publishes joint_states at 250 Hz and stamps the arrival of
every effort command (CLOCK_MONOTONIC); and this process, which publishes, one phase after
another, pre-serialized (so that its own work does not pace them):

* baseline: nothing;
* traj_99999: one trajectory of 99 999 points (1 ms apart, positions only: 8.8 MB);
* traj_99999_x5: five of them, 1 s apart;
* names_1e6: a one-point trajectory naming 10^6 joints;
* positions_2e7: a one-point trajectory with 2x10^7 positions (160 MB, over the default
  inputs.max_trajectory_bytes of 64 MiB);
* joint_states_names_1e6: a joint_states message with 10^6 names (over inputs.max_message_bytes);
* joint_states_names_1e6_again: the same message once more (rclpy's take of it in the node
  touches fresh pages the first time, those the kept heap holds the next: rv12l_dynamics/heap.py).

Printed per phase (from its first publication to the next phase's): the longest gap between
two effort commands arriving at the peer that overlaps the phase, ms (at 500 Hz a command is
due every 2 ms), how many such gaps were longer than 10 ms (issue 13's target; one stall of
the whole machine makes the longest, the count tells it from a stall per input), the commands
that arrived, and the largest RSS of the node and of its child processes (the trajectory
receiver), MiB. The figures depend on the machine and its
load, printed with them. Run two trees in one call to compare them, e.g. before and after:

    bench/bench_big_inputs.py --pythonpath /work/main --pythonpath .

or the node taking trajectories itself against the receiver process, in one tree:

    bench/bench_big_inputs.py --pythonpath . --pythonpath . --receiver node,process

With --fifo P the node (thread_priority:=P) and the peer run under SCHED_FIFO, as a cell's
controller would: the figures then show what the inputs cost, less what other work on a
shared machine does to the scheduling (the trajectory receiver stays at normal priority).
"""

from __future__ import annotations

import os

# Before rclpy is imported anywhere: DDS discovery stays on loopback.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

import argparse
import array
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent))
from bench_loop import NAMES, Q_HOME, claim, load, node_command, ros_env, rss_kib, spawn, stop  # noqa: E402

PHASE_S = 3.0
"""Seconds each phase lasts after its (last) publication."""

LONG_GAP_S = 0.010
"""A gap between two effort commands longer than this is counted (issue 13 item 3's target)."""




def run_peer(args: argparse.Namespace) -> int:
    """joint_states at 250 Hz out, effort command arrival times in; written on SIGINT."""
    import signal
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init()
    node = rclpy.create_node('bench_big_inputs_peer')
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    arrivals = array.array('d')
    node.create_subscription(Float64MultiArray, 'effort_controller/commands',
                             lambda _msg: arrivals.append(time.monotonic()), qos)
    pub = node.create_publisher(JointState, 'joint_states', qos)
    done = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: done.set())
    signal.signal(signal.SIGTERM, lambda *_: done.set())

    def states() -> None:
        msg = JointState(name=list(NAMES), position=Q_HOME.tolist(), velocity=[0.0] * 6)
        nxt = time.monotonic()
        while not done.is_set():
            msg.header.stamp = node.get_clock().now().to_msg()
            pub.publish(msg)
            nxt += 0.004
            time.sleep(max(0.0, nxt - time.monotonic()))
    threading.Thread(target=states, daemon=True).start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not done.is_set():
        executor.spin_once(timeout_sec=0.05)
    Path(args.out).write_bytes(arrivals.tobytes())
    return 0


def inputs() -> list[tuple[str, str, list[bytes], float]]:
    """(phase, topic, serialized messages, seconds between them)."""
    from builtin_interfaces.msg import Duration
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    def trajectory(names, points) -> bytes:
        return serialize_message(JointTrajectory(joint_names=list(names), points=points))

    q = array.array('d', Q_HOME.tolist())
    long = trajectory(NAMES, [JointTrajectoryPoint(positions=q, time_from_start=Duration(
        sec=(i + 1) // 1000, nanosec=(i + 1) % 1000 * 1_000_000)) for i in range(99_999)])
    one = [JointTrajectoryPoint(positions=q, time_from_start=Duration(sec=1))]
    names = [f'joint_{i}' for i in range(1_000_000)]
    big_state = serialize_message(JointState(name=names, position=array.array('d', bytes(8 * len(names)))))
    return [
        ('traj_99999', 'joint_trajectory', [long], 0.0),
        ('traj_99999_x5', 'joint_trajectory', [long] * 5, 1.0),
        ('names_1e6', 'joint_trajectory', [trajectory(names, one)], 0.0),
        ('positions_2e7', 'joint_trajectory', [trajectory(NAMES, [JointTrajectoryPoint(
            positions=array.array('d', bytes(8 * 20_000_000)), time_from_start=Duration(sec=1))])], 0.0),
        ('joint_states_names_1e6', 'joint_states', [big_state], 0.0),
        ('joint_states_names_1e6_again', 'joint_states', [big_state], 0.0),
    ]


def one_tree(tree: str | None, rate: float, domain: int, phases, tmp: Path, fifo: int = 0,
             receiver: str = 'process', params: tuple[str, ...] = ()) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    env = ros_env(domain)
    if tree:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, (str(Path(tree).resolve()), env.get('PYTHONPATH'))))
    log = open(tmp / f'node_{domain}.log', 'w')
    # (a tree before the parameter says it ignores it, and takes trajectories itself)
    node = spawn([*node_command(), '--ros-args', '-p', f'control_rate_hz:={rate}',
                             '-p', f'thread_priority:={fifo}', '-p', f'inputs.trajectory_receiver:={receiver}',
                             *(a for p in params for a in ('-p', p))],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    out = tmp / f'arrivals_{domain}.bin'
    peer = spawn([*(['chrt', '-f', str(fifo)] if fifo else []), sys.executable, str(HERE), 'peer',
                             '--out', str(out)], env=env)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    me = rclpy.create_node('bench_big_inputs', context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {'joint_trajectory': me.create_publisher(JointTrajectory, 'joint_trajectory', qos),
            'joint_states': me.create_publisher(JointState, 'joint_states', qos)}
    marks: list[tuple[str, float]] = []
    rss: dict[str, int] = {}
    child_rss: dict[str, int] = {}

    def wait(seconds: float, phase: str) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if node.poll() is None:
                rss[phase] = max(rss.get(phase, 0), rss_kib(node.pid))
                child_rss[phase] = max(child_rss.get(phase, 0), children_rss_kib(node.pid))
            time.sleep(0.05)
    try:
        deadline = time.monotonic() + 30
        while pubs['joint_trajectory'].get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.1)
        wait(2.0, 'start')  # the peer's commands start flowing
        marks.append(('baseline', time.monotonic()))
        wait(2.0, 'baseline')
        for phase, topic, messages, every_s in phases:
            marks.append((phase, time.monotonic()))
            for i, raw in enumerate(messages):
                if i:
                    wait(every_s, phase)
                pubs[topic].publish(raw)
            wait(PHASE_S, phase)
        marks.append(('end', time.monotonic()))
    finally:
        alive = node.poll() is None
        stop(peer)
        stop(node)
        log.close()
        me.destroy_node()
        rclpy.try_shutdown(context=context)
    arrivals = np.frombuffer(out.read_bytes(), dtype=float) if out.exists() else np.zeros(0)
    rows = {}
    # A stall that lasts to the end of the run is a gap too.
    arrivals = np.concatenate([arrivals, [marks[-1][1]]])
    gaps = np.diff(arrivals)
    for (phase, start), (_, end) in zip(marks, marks[1:]):
        # Every gap that overlaps the phase (one that spans two phases counts in both).
        over = (arrivals[:-1] < end) & (arrivals[1:] > start)
        gap = float(np.max(gaps[over])) if over.any() else end - start
        n_long = int((gaps[over] > LONG_GAP_S).sum()) if over.any() else 1
        n = int(((arrivals[:-1] >= start) & (arrivals[:-1] < end)).sum())
        rows[phase] = (gap * 1e3, n_long, n, rss.get(phase, 0) / 1024, child_rss.get(phase, 0) / 1024)
    return {'rows': rows, 'alive': alive, 'log': (tmp / f'node_{domain}.log').read_text()}


def children_rss_kib(pid: int) -> int:
    """The RSS of pid's child processes (the trajectory receiver), KiB; 0: none."""
    total = 0
    try:
        for tid in os.listdir(f'/proc/{pid}/task'):
            with open(f'/proc/{pid}/task/{tid}/children') as f:
                for child in f.read().split():
                    try:
                        total += rss_kib(int(child))
                    except OSError:
                        pass  # ended meanwhile
    except OSError:
        pass
    return total


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='cmd')
    p = sub.add_parser('peer')
    p.add_argument('--out', required=True)
    parser.add_argument('--pythonpath', action='append',
                        help='import rv12l_dynamics for torque_node from this folder first (repeat to compare trees)')
    parser.add_argument('--rate', type=float, default=500.0, help='control_rate_hz, Hz')
    parser.add_argument('--domain', type=int, default=None, help='first ROS domain id (one per tree; default: free ones)')
    parser.add_argument('--phases', help='comma-separated phases to run (default: all)')
    parser.add_argument('--log', help='keep the node logs in this folder')
    parser.add_argument('--receiver', default='process',
                        help='inputs.trajectory_receiver of the nodes, process or node; comma-separated, one per '
                             '--pythonpath tree (the last one for the trees after), e.g. node,process')
    parser.add_argument('--param', action='append', default=[], metavar='NAME:=VALUE',
                        help='another torque_node parameter for every node (repeat), e.g. '
                             'outputs.joint_trajectory_controller:=false')
    parser.add_argument('--fifo', type=int, default=0,
                        help='SCHED_FIFO priority of the node (thread_priority) and of the peer that stamps '
                             'the commands: other work on the machine then delays neither (0: normal scheduling)')
    args = parser.parse_args()
    if args.log:
        Path(args.log).mkdir(parents=True, exist_ok=True)  # (it opened a log in a folder not made)
    if args.cmd == 'peer':
        return run_peer(args)
    trees = args.pythonpath or [str(HERE.parent.parent)]
    receivers = args.receiver.split(',')
    if not set(receivers) <= {'process', 'node'}:
        parser.error(f'--receiver: process or node, comma-separated; got {args.receiver}')
    receivers += receivers[-1:] * (len(trees) - len(receivers))
    print(f'serializing the inputs... (load average {load()})', flush=True)
    phases = [p for p in inputs() if not args.phases or p[0] in args.phases.split(',')]
    for phase, _, messages, _ in phases:
        print(f'  {phase}: {len(messages)} x {len(messages[0]) / 1e6:.1f} MB')
    with tempfile.TemporaryDirectory() as tmp:
        for k, tree in enumerate(trees):
            domain = claim(None if args.domain is None else args.domain + k)
            res = one_tree(tree, args.rate, domain, phases, Path(args.log or tmp), args.fifo, receivers[k],
                           tuple(args.param))
            print(f'\ntree {tree}, receiver {receivers[k]}{"".join(" -p " + p for p in args.param)}: '
                  f'torque_node at {args.rate:g} Hz'
                  f'{f", SCHED_FIFO {args.fifo} (node and peer)" if args.fifo else ""}, load average {load()}, '
                  f'node {"alive" if res["alive"] else "DEAD"} at the end')
            print(f'  {"phase":24s} {"longest gap ms":>15s} {"gaps > 10 ms":>13s} {"commands":>9s} '
                  f'{"max RSS MiB":>12s} {"children MiB":>13s}')
            for phase, (gap, n_long, n, rss, child) in res['rows'].items():
                print(f'  {phase:24s} {gap:15.1f} {n_long:13d} {n:9d} {rss:12.1f} {child:13.1f}')
            interesting = [line for line in res['log'].splitlines()
                           if 'prepared in' in line or 'rejected' in line or 'rror' in line or 'receiver' in line]
            for line in interesting[:12]:
                print(f'  | {line[:200]}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
