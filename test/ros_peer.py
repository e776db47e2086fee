"""A user's side of torque_node for end-to-end tests: a real rclpy peer in the test process.

The node under test runs as its own process; this peer publishes joint states, trajectories
and wrenches to it over DDS (loopback only, a domain of the test's own), and records what it
publishes, as a user's trajectory publisher and a forward_command_controller would.
"""

from __future__ import annotations

from collections.abc import Callable
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

REPO = Path(__file__).resolve().parent.parent


def _sec_nanosec(t_s: float) -> tuple[int, int]:
    # Through integer nanoseconds, so that x.9999999995 s carries into the next second.
    return divmod(int(round(t_s * 1e9)), 1_000_000_000)


def to_time(t_s: float) -> Time:
    sec, nanosec = _sec_nanosec(t_s)
    return Time(sec=sec, nanosec=nanosec)


def to_duration(t_s: float) -> Duration:
    sec, nanosec = _sec_nanosec(t_s)
    return Duration(sec=sec, nanosec=nanosec)


def node_command() -> list[str]:
    """The pip-installed `torque_node` executable of this environment."""
    return [str(Path(sys.prefix) / 'bin' / 'torque_node')]


STARTED: list[NodeProcess] = []
"""Every NodeProcess of this test process: conftest's ros_env stops those of its domain that a
test left running (a failed assertion before its stop), before the domain is released."""


class NodeProcess:
    """torque_node as a child process, stopped with SIGINT (as Ctrl-C in a terminal)."""

    def __init__(self, env: dict[str, str], args: list[str] = (), command: list[str] | None = None) -> None:
        self.domain = env.get('ROS_DOMAIN_ID')
        STARTED.append(self)
        self.log_path = Path(os.environ.get('PYTEST_TMP', '/tmp')) / f'torque_node_{os.getpid()}_{time.monotonic_ns()}.log'
        self.log = open(self.log_path, 'w+')
        self.proc = subprocess.Popen([*(command or node_command()), '--ros-args', *args], env=env,
                                     stdout=self.log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        self.log.flush()
        return self.log_path.read_text()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def exit_lines(self, timeout_s: float = 30.0) -> tuple[int, list[str]]:
        """Wait for a node that stops by itself (a refused start): (exit status, its output lines)."""
        try:
            self.proc.wait(timeout_s)
        finally:
            self.stop()
        return self.proc.returncode, self.output().strip().splitlines()

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> tuple[int, float]:
        """Send sig, wait; returns (exit status, seconds it took)."""
        start = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode, time.monotonic() - start


class Peer:
    """Publishes to and records from torque_node in one ROS domain."""

    def __init__(self, domain_id: int, namespace: str = '', state_topics: bool = True) -> None:
        """state_topics False: only the effort commands and /diagnostics are taken (as
        forward_command_controller and a diagnostics aggregator), until listen_state_topics()."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('test_peer', context=self.context)
        ns = namespace.rstrip('/')
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.joint_state_pub = self.node.create_publisher(JointState, f'{ns}/joint_states', reliable)
        self.trajectory_pub = self.node.create_publisher(JointTrajectory, f'{ns}/joint_trajectory', reliable)
        self.wrench_pub = self.node.create_publisher(WrenchStamped, f'{ns}/tool_wrench', reliable)
        self.lock = threading.Lock()
        self.efforts: list[tuple[float, list[float]]] = []
        self.feedforward: list[JointState] = []
        self.terms: list[Float64MultiArray] = []
        self.diagnostics: list[tuple[float, DiagnosticArray]] = []
        self.controller_trajectories: list[JointTrajectory] = []  # as a joint_trajectory_controller gets them
        self.on_effort: Callable[[float, list[float]], None] | None = None
        self.node.create_subscription(Float64MultiArray, f'{ns}/effort_controller/commands', self._effort, reliable)
        self.node.create_subscription(JointTrajectory, f'{ns}/joint_trajectory_controller/joint_trajectory',
                                      self._controller_trajectory, reliable)
        self._ns, self._reliable = ns, reliable
        if state_topics:
            self.listen_state_topics()
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._diag, reliable)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def listen_state_topics(self) -> None:
        """Subscribe to ~/feedforward and ~/torque_terms."""
        ns, reliable = self._ns, self._reliable
        self.node.create_subscription(JointState, f'{ns}/torque_node/feedforward', self._ff, reliable)
        self.node.create_subscription(Float64MultiArray, f'{ns}/torque_node/torque_terms', self._terms, reliable)

    def _spin(self) -> None:
        while self._running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _effort(self, msg: Float64MultiArray) -> None:
        t = time.monotonic()
        data = list(msg.data)
        with self.lock:
            self.efforts.append((t, data))
        if self.on_effort:
            self.on_effort(t, data)

    def _controller_trajectory(self, msg: JointTrajectory) -> None:
        with self.lock:
            self.controller_trajectories.append(msg)

    def publishers_of(self, topic: str) -> list[str]:
        """The nodes publishing on topic (a name relative to the peer's namespace)."""
        name = f'{self._ns}/{topic}'
        return [f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in self.node.get_publishers_info_by_topic(name)]

    def _ff(self, msg: JointState) -> None:
        with self.lock:
            self.feedforward.append(msg)

    def feedforward_past(self, stamp_s: float) -> bool:
        """A ~/feedforward message stamped after stamp_s (s, node clock) has come: all those
        stamped before it are here then (one reliable writer keeps its order), however late a
        loaded machine lets this process take them. Waiting for the clock to pass stamp_s does
        not say so: the node's messages may still be on their way (a test that counted the
        feedforward of a window then found none at load 9)."""
        with self.lock:
            m = self.feedforward[-1] if self.feedforward else None
        return m is not None and m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > stamp_s

    def _terms(self, msg: Float64MultiArray) -> None:
        with self.lock:
            self.terms.append(msg)

    def _diag(self, msg: DiagnosticArray) -> None:
        with self.lock:
            self.diagnostics.append((time.monotonic(), msg))

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish_joint_state(self, names, position, velocity=(), stamp_s: float | None = None, effort=()) -> None:
        msg = JointState()
        msg.header.stamp = to_time(self.now_s() if stamp_s is None else stamp_s)
        msg.name = list(names)
        msg.position = [float(x) for x in position]
        msg.velocity = [float(x) for x in velocity]
        msg.effort = [float(x) for x in effort]
        self.joint_state_pub.publish(msg)

    def publish_trajectory(self, names, times_s, positions, velocities=None, accelerations=None,
                           start_s: float = 0.0) -> None:
        msg = JointTrajectory()
        msg.header.stamp = to_time(start_s)
        msg.joint_names = list(names)
        for i, t in enumerate(times_s):
            p = JointTrajectoryPoint()
            p.positions = [float(x) for x in positions[i]]
            if velocities is not None:
                p.velocities = [float(x) for x in velocities[i]]
            if accelerations is not None:
                p.accelerations = [float(x) for x in accelerations[i]]
            p.time_from_start = to_duration(t)
            msg.points.append(p)
        self.wait_trajectory_subscriber()
        self.trajectory_pub.publish(msg)

    def wait_trajectory_subscriber(self, timeout_s: float = 60.0) -> None:
        """Until joint_trajectory has a subscriber (the node's receiver process is discovered
        apart from the node: a trajectory published before would reach nobody). 60 s, and
        asserted: at a load of 12 the receiver subscribed 12 s after the node started (15 s,
        not asserted: a trajectory published to nobody, failing later, unexplained)."""
        assert self.wait_for(lambda: self.trajectory_pub.get_subscription_count() > 0, timeout_s), (
            f'no subscriber on joint_trajectory (the node\'s trajectory receiver) within {timeout_s:g} s')

    def publish_wrench(self, frame_id: str, force, torque, stamp_s: float | None = None) -> None:
        msg = WrenchStamped()
        msg.header.stamp = to_time(self.now_s() if stamp_s is None else stamp_s)
        msg.header.frame_id = frame_id
        (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z) = (float(v) for v in force)
        (msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) = (float(v) for v in torque)
        self.wrench_pub.publish(msg)

    def statuses(self, since: float = 0.0):
        """Every DiagnosticStatus received after monotonic time `since`."""
        with self.lock:
            return [(t, s) for t, arr in self.diagnostics if t >= since for s in arr.status]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float = 10.0, period_s: float = 0.02) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(period_s)
        return predicate()

    def call(self, request: Callable, tries: int = 3, each_s: float = 10.0):
        """request(): a service call's future (a parameter service's: asking again is
        harmless); its result. Asked again when no answer comes within each_s: Fast DDS's
        service drops its response when the client's response reader is not matched yet,
        100 ms after the request came (ros2/ros2#1253). wait_for_service does not wait for that
        match, and on a loaded machine it came later: a first request was never answered
        (test_node_safety beside CPU-bound work)."""
        for _ in range(tries):
            future = request()
            if self.wait_for(future.done, each_s):
                return future.result()
        raise AssertionError(f'no answer to {tries} requests, {each_s:g} s each')

    def close(self) -> None:
        # The spin thread must be out of spin_once before the node goes: destroying a node an
        # executor is still waiting on crashed the test process (rclpy, under load). A thread
        # that does not stop leaves the node to the process's end rather than crash it.
        self._running = False
        self.thread.join(timeout=30)
        if self.thread.is_alive():
            return
        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
