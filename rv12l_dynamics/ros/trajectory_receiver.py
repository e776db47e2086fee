"""The trajectory receiver: a process of torque_node's own that takes its joint_trajectory messages.

Taking a big message holds the GIL of the process that takes it while rmw copies it (an 8.8 MB
trajectory stalled a 2 ms timer of the taking process 19-46 ms, even from another thread's
executor; in another process 7-10 ms: bench/bench_take_stall.py). So with
trajectory_receiver "process" the node does not subscribe joint_trajectory itself: this process
does (same topic after the node's namespace and remaps, same domain, the node's QoS), refuses a
message over inputs.max_trajectory_bytes unread, decodes the others (read_trajectory(), as the
node would) and sends the outcome down a pipe (engine/trajectory_transfer), where the node's
thread reads it with the GIL released and its worker prepares it as any other.

The receiver also publishes what the node sends the other way, down its stdin: the accepted
trajectory annotated for joint_trajectory_controller (outputs.joint_trajectory_controller). A
99 999-point seam makes 21.6 MB of CDR, and publishing it held the node's GIL 34-44 ms (the
loop's longest gap at 500 Hz, bench/bench_big_inputs.py); writing it to this pipe releases the
GIL, and the copy into DDS happens here. So in this mode the controller's trajectory comes from
'<node>_trajectory_receiver', not from the node.

Lifetimes: the receiver ends when the node does, however the node ends (its stdin, a pipe from
the node, reaches end of file; and PR_SET_PDEATHSIG); it ignores SIGINT, so that Ctrl-C in a
terminal stops the node, not the receiver under it. The node sees the receiver end (the
outcome pipe reaches end of file), says so (log and /diagnostics) and starts another;
after RESTARTS_BEFORE_FALLBACK quick deaths in a row it takes the trajectories itself.
"""

from __future__ import annotations

import argparse
from collections import deque
import ctypes
import os
from pathlib import Path
import pickle
import signal
import subprocess
import sys
import threading
import time

from rv12l_dynamics.engine.trajectory_transfer import (ControllerTrajectory, OutcomeReader, Ready, Unread,
                                                       byte_cap_reason, read_trajectory, send)

RECEIVER_SUFFIX = '_trajectory_receiver'
"""The receiver's node name: the node's name with this suffix, in the node's namespace."""

QUICK_DEATH_S = 10.0
"""A receiver that ends within this many seconds (steady clock) of its start died quickly."""

RESTARTS_BEFORE_FALLBACK = 3
"""Quick deaths in a row after which the node stops restarting the receiver and takes the
trajectories itself (a receiver that cannot start would otherwise be restarted forever)."""

LINGER_S = 1.0
"""How long (s) a receiver whose pipe has ended may take to exit before the node kills it
(the node looks without waiting: the control loop's thread does the looking)."""

_PR_SET_PDEATHSIG = 1


def trajectory_qos():
    """The QoS joint_trajectory is taken with, in the node or in the receiver: reliable, and
    every sample kept until taken (KEEP_ALL). With KEEP_LAST qos.depth, DDS replaced the
    samples not yet taken, uncounted: of 201 trajectories published back to back, the
    receiver saw the last 10, the node 47. Taken, every one is counted (one more than
    qos.depth waiting to be prepared supersedes the oldest, which is counted as rejected)."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=0, history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)


class TrajectoryReceiver:
    """The node's side: starts the receiver process, reads its outcomes in a thread, and
    tells the control loop's thread (poll()) when it has ended.

    Outcomes wait in `received` (a deque the node's thread empties); the thread appends,
    the loop pops: no lock needed for a deque.
    """

    def __init__(self, *, node_name: str, namespace: str, topic: str, domain_id: int,
                 max_bytes: int, max_names: int, max_points: int,
                 controller_topic: str = '', controller_depth: int = 10, on_outcome=None) -> None:
        """controller_topic: where the receiver publishes what publish_to_controller() sends it
        (the resolved joint_trajectory_controller topic, reliable, KEEP_LAST controller_depth);
        empty for none. on_outcome(): called in the reading thread after each outcome is in
        `received`, and when the receiver's pipe ends (the node wakes its loop's thread with it,
        instead of waiting for its next poll)."""
        self._command = [
            '--topic', topic, '--domain', str(domain_id), *_schedule_args(),
            '--max-bytes', str(max_bytes), '--max-names', str(max_names), '--max-points', str(max_points),
            '--controller-topic', controller_topic, '--controller-depth', str(controller_depth),
            '--ros-args', '-r', f'__node:={node_name}{RECEIVER_SUFFIX}', '-r', f'__ns:={namespace}']
        # The package as this process imports it (a colcon install, a source tree on PYTHONPATH).
        package_parent = str(Path(__file__).resolve().parents[2])
        path = os.environ.get('PYTHONPATH')
        self._env = dict(os.environ, PYTHONPATH=package_parent + (os.pathsep + path if path else ''))
        self.topic = topic
        self.received: deque = deque()
        self.proc: subprocess.Popen | None = None
        self.deaths = 0  # receivers that ended while the node ran
        self.quick_deaths = 0  # of them in a row, each within QUICK_DEATH_S of its start
        self.last_end = ''  # how the last one ended, for the log and the diagnostic
        self.fell_back = False
        self._ended = threading.Event()
        self._ready = threading.Event()
        self._read_error = ''
        self._started_s = 0.0
        self._ended_s = 0.0
        self._stopping = False
        self._stdin_lock = threading.Lock()  # the worker writes, stop() closes
        self._on_outcome = on_outcome or (lambda: None)

    def start(self) -> None:
        read_fd, write_fd = os.pipe()
        try:
            # -P: the working directory is not put first on sys.path (started from a source
            # tree, `-m` imported that tree's receiver, not this one's: an old node's receiver
            # died on an argument it did not know, three times, and the node fell back).
            self.proc = subprocess.Popen([sys.executable, '-P', '-m', __name__, '--fd', str(write_fd), *self._command],
                                         env=self._env,
                                         stdin=subprocess.PIPE, pass_fds=(write_fd,))
        finally:
            os.close(write_fd)  # the child's copy is the only one: its end is the pipe's end
        self._started_s = time.monotonic()
        self._ended.clear()
        self._ready.clear()
        threading.Thread(target=self._read, args=(OutcomeReader(read_fd),), name='trajectory_receiver',
                         daemon=True).start()

    def _read(self, reader: OutcomeReader) -> None:
        try:
            while True:
                try:
                    outcome = reader.read()
                except Exception as err:  # noqa: BLE001 - a frame that is not one: the receiver is broken
                    self._read_error = f'sent what is not an outcome ({type(err).__name__}: {err})'
                    self.proc.kill()
                    outcome = None
                if outcome is None:
                    break
                if isinstance(outcome, Ready):
                    self._ready.set()
                else:
                    self.received.append(outcome)
                    self._on_outcome()
        finally:
            reader.close()
            self._ended_s = time.monotonic()
            self._ended.set()
            self._on_outcome()

    def wait_ready(self, timeout_s: float) -> bool:
        """Wait until the receiver subscribes (True), it ends or timeout_s passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.05):
            if self._ended.is_set() or time.monotonic() > deadline:
                return False
        return True

    def poll(self) -> str | None:
        """In the loop's thread: a line for the log (ERROR) when the receiver has ended since
        the last call, after starting another one or falling back (fell_back); else None."""
        if self._stopping or self.fell_back or not self._ended.is_set():
            return None
        proc = self.proc
        status = proc.poll()
        if status is None:  # its pipe has ended, the process not yet
            if time.monotonic() - self._ended_s < LINGER_S:
                return None
            proc.kill()
            status = proc.wait()
        how = self._read_error or (f'killed by signal {-status}' if status < 0 else f'exit status {status}')
        self._read_error = ''
        self.deaths += 1
        quick = time.monotonic() - self._started_s < QUICK_DEATH_S
        self.quick_deaths = self.quick_deaths + 1 if quick else 0
        self.last_end = f'pid {proc.pid}, {how}'
        line = (f'the trajectory receiver process ended ({self.last_end}): trajectories published meanwhile '
                'are lost; ')
        if self.quick_deaths >= RESTARTS_BEFORE_FALLBACK:
            self.fell_back = True
            return line + (f'it died {self.quick_deaths} times within {QUICK_DEATH_S:g} s of its start: the node '
                           'takes joint_trajectory itself from now on (a big trajectory stalls the control loop)')
        self.start()
        return line + f'started another (pid {self.proc.pid})'

    def status(self, node_name: str, hardware_id: str):
        """'<node>: trajectory receiver' (a diagnostics.Status): OK while the first one runs,
        WARN once one has ended."""
        # Here, not at the top: the receiver process imports this module, and diagnostics
        # brings Pinocchio (~50 MiB of RSS it has no use for).
        from rv12l_dynamics.engine import diagnostics

        values = [('mode', 'in node (fallback)' if self.fell_back else 'process'), ('topic', self.topic),
                  ('deaths', str(self.deaths))]
        if self.fell_back:
            return diagnostics.Status(diagnostics.WARN, f'{node_name}: trajectory receiver',
                                      f'the receiver process died {self.quick_deaths} times in a row (last: '
                                      f'{self.last_end}): joint_trajectory is taken in the node', hardware_id, values)
        values.append(('pid', str(self.proc.pid)))
        if self.deaths:
            return diagnostics.Status(diagnostics.WARN, f'{node_name}: trajectory receiver',
                                      f'restarted {self.deaths} times (last end: {self.last_end})', hardware_id, values)
        return diagnostics.Status(diagnostics.OK, f'{node_name}: trajectory receiver',
                                  f'taking {self.topic} in process {self.proc.pid}', hardware_id, values)

    def publish_to_controller(self, cdr) -> str | None:
        """In the worker thread: hand a serialized JointTrajectory (bytes-like, not copied) to
        the receiver, which publishes it on controller_topic. The GIL is released while the pipe takes it (a
        receiver busy taking a trajectory makes this wait, not the loop). None when handed
        over, else why not (the receiver has ended or is ending)."""
        with self._stdin_lock:
            proc = self.proc
            if self._stopping or self.fell_back or proc is None or proc.poll() is not None:
                return 'the trajectory receiver process, which publishes it, is not running'
            try:
                send(proc.stdin.fileno(), ControllerTrajectory(pickle.PickleBuffer(cdr)))
            except (OSError, ValueError) as err:  # its end of the pipe closed (it died)
                return f'the trajectory receiver process, which publishes it, ended ({type(err).__name__}: {err})'
        return None

    def stop(self, timeout_s: float = 2.0) -> None:
        """End the receiver (it sees its stdin close); killed if it lingers."""
        self._stopping = True
        proc = self.proc
        if proc is None or proc.poll() is not None:
            return
        try:
            # The worker may be writing a trajectory for the controller that the receiver does
            # not read (stuck): then it is killed, which ends that write too.
            if not self._stdin_lock.acquire(timeout=timeout_s):
                raise subprocess.TimeoutExpired(proc.args, timeout_s)
            try:
                proc.stdin.close()
            finally:
                self._stdin_lock.release()
            proc.wait(timeout_s)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()


def _schedule_args() -> list[str]:
    """The scheduling this process has now (before torque_node's main puts its threads under
    thread_priority and cpu_affinity), for every receiver it starts, the first and the restarted.

    A child inherits the policy and the CPUs of the thread that forks it: the first receiver
    is started before the node's threads go under SCHED_FIFO, a restarted one from the
    loop's thread, and ran at the loop's real-time priority and on its core (a receiver
    decoding a big trajectory there takes a core from the loop: FIFO threads of one priority
    do not take turns)."""
    try:
        policy = os.sched_getscheduler(0)
        return ['--policy', str(policy), '--priority', str(os.sched_getparam(0).sched_priority),
                '--cpus', ','.join(map(str, sorted(os.sched_getaffinity(0))))]
    except (OSError, AttributeError):  # not Linux
        return []


def _take_schedule(policy: int, priority: int, cpus: str) -> None:
    """At the receiver's start, while it has one thread (those it starts inherit): the
    scheduling the node had when it was made (_schedule_args); said on stderr if refused."""
    try:
        if cpus:
            os.sched_setaffinity(0, {int(c) for c in cpus.split(',')})
        if policy >= 0 and (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) != (policy, priority):
            os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (OSError, AttributeError, ValueError) as err:
        print(f'trajectory_receiver: could not take the node\'s scheduling ({err}): it runs as it was started',
              file=sys.stderr, flush=True)


def _die_with_parent(stop: threading.Event, to_controller) -> None:
    """Stop when the node ends: its end of stdin closes (any death, kill -9 too), or the
    kernel's PR_SET_PDEATHSIG sends SIGTERM. What the node sends down stdin before that
    (ControllerTrajectory) goes to to_controller."""
    parent = os.getppid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: stdin alone
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the node; this one follows it
    if os.getppid() != parent:  # the node ended before prctl
        stop.set()

    def watch_stdin() -> None:
        reader = OutcomeReader(sys.stdin.fileno())
        try:
            while isinstance(item := reader.read(), ControllerTrajectory):
                to_controller(bytes(item.cdr))
        finally:  # end of file (the node is gone), or what is not a frame: the node is broken
            stop.set()

    threading.Thread(target=watch_stdin, name='parent_watch', daemon=True).start()


def main(argv: list[str] | None = None) -> int:
    """`python -m rv12l_dynamics.ros.trajectory_receiver` (started by torque_node, not by hand)."""
    argv = sys.argv[1:] if argv is None else argv
    cut = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    parser = argparse.ArgumentParser(prog='trajectory_receiver')
    for name in ('--fd', '--domain', '--max-bytes', '--max-names', '--max-points'):
        parser.add_argument(name, type=int, required=True)
    parser.add_argument('--topic', required=True)
    parser.add_argument('--policy', type=int, default=-1)
    parser.add_argument('--priority', type=int, default=0)
    parser.add_argument('--cpus', default='')
    parser.add_argument('--controller-topic', default='')
    parser.add_argument('--controller-depth', type=int, default=10)
    args = parser.parse_args(argv[:cut])
    _take_schedule(args.policy, args.priority, args.cpus)
    stop = threading.Event()
    controller: list = []  # its publisher, once made

    def to_controller(cdr: bytes) -> None:
        # (Said on stderr, which is the node's: this process's logger is not the node's.)
        if not controller:
            print(f'trajectory_receiver: not started yet, the trajectory for {args.controller_topic or "(none)"} '
                  'is dropped', file=sys.stderr, flush=True)
            return
        try:
            controller[0].publish(cdr)
        except Exception as err:  # noqa: BLE001 - said; the receiver goes on taking trajectories
            print(f'trajectory_receiver: publishing on {args.controller_topic} failed ({type(err).__name__}: {err})',
                  file=sys.stderr, flush=True)

    _die_with_parent(stop, to_controller)
    # (Not niced: on a busy machine a niced receiver fell far behind a burst of trajectories.)

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from trajectory_msgs.msg import JointTrajectory

    rclpy.init(args=['trajectory_receiver', *argv[cut:]], domain_id=args.domain,
               signal_handler_options=SignalHandlerOptions.NO)
    node = Node('trajectory_receiver')
    lock = threading.Lock()

    def on_trajectory(raw: bytes) -> None:
        reason = byte_cap_reason(len(raw), 'inputs.max_trajectory_bytes', args.max_bytes)
        outcome = (Unread(reason) if reason else
                   read_trajectory(raw, max_names=args.max_names, max_points=args.max_points))
        del raw
        try:
            with lock:
                send(args.fd, outcome)
        except BrokenPipeError:
            stop.set()  # the node is gone

    node.create_subscription(JointTrajectory, args.topic, on_trajectory, trajectory_qos(), raw=True)
    if args.controller_topic:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        controller.append(node.create_publisher(
            JointTrajectory, args.controller_topic,
            QoSProfile(depth=args.controller_depth, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.RELIABLE)))
    with lock:
        send(args.fd, Ready())
    node.get_logger().info(f'taking {args.topic} for {node.get_namespace().rstrip("/")}/'
                           f'{node.get_name().removesuffix(RECEIVER_SUFFIX)}')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
