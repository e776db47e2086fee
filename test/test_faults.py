"""Faults around a running torque_node, over real topics; each test's docstring states the
node's behaviour it checks (docs/reliability.md quotes them).

The node runs as its own process; the publishers that fail are rclpy nodes in this process
(each with a context of its own, so that one can be destroyed and another started, as a
robot driver restarting), in the test's own ROS domain on loopback.
"""

from __future__ import annotations

import signal
import threading
import time

import numpy as np
import pytest

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.planning.planner import plan_joint
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler

from ros_peer import NodeProcess, Peer, to_duration, to_time

NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_A = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
QD_A = np.array([0.1, -0.1, 0.05, 0.2, 0.0, -0.1])
Q_B = np.radians([-25.0, 50.0, -10.0, 35.0, -30.0, 70.0])
QD_B = np.array([-0.05, 0.15, -0.1, 0.0, 0.1, 0.2])


def level(status) -> int:
    return status.level[0] if isinstance(status.level, (bytes, bytearray)) else int(status.level)


def kv(status) -> dict[str, str]:
    return {x.key: x.value for x in status.values}


def latest(peer, check, since=0.0):
    found = [s for _, s in peer.statuses(since) if s.name == f'torque_node: {check}']
    return found[-1] if found else None


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


class Driver:
    """A robot driver's joint_states publisher: its own rclpy context and node, streaming from
    a thread at rate_hz; pause() stalls it, close() kills it (a new Driver is a restart)."""

    def __init__(self, domain_id: int, q, qd, rate_hz: float = 250.0, name: str = 'fake_driver',
                 stamp_fn=None, names=NAMES):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, context=self.context)
        self.pub = self.node.create_publisher(
            JointState, 'joint_states', QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.q, self.qd = np.array(q, dtype=float), np.array(qd, dtype=float)
        self.names = list(names)
        self.period = 1.0 / rate_hz
        self.stamp_fn = stamp_fn or (lambda: self.node.get_clock().now().nanoseconds * 1e-9)
        self.sent = 0
        self.paused = threading.Event()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        msg = JointState()
        msg.name = self.names
        while not self._stop.is_set():
            if not self.paused.is_set():
                msg.header.stamp = clock_time(self.stamp_fn())
                msg.position = self.q.tolist()
                msg.velocity = self.qd.tolist()
                self.pub.publish(msg)
                self.sent += 1
            time.sleep(self.period)

    def close(self):
        self._stop.set()
        self.thread.join(timeout=30)  # (publishing while the node is destroyed can crash rclpy)
        if self.thread.is_alive():
            return
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


class Rig:
    def __init__(self, env, args=()):
        self.env = env
        self.domain = int(env['ROS_DOMAIN_ID'])
        self.node = NodeProcess(env, ['-p', 'control_rate_hz:=500.0', *args])
        self.peer = Peer(self.domain)
        self.drivers: list[Driver] = []

    def driver(self, q=Q_A, qd=QD_A, **kw) -> Driver:
        d = Driver(self.domain, q, qd, **kw)
        self.drivers.append(d)
        return d

    def efforts_since(self, t0):
        with self.peer.lock:
            return [(t, d) for t, d in self.peer.efforts if t > t0]

    def wait_output(self, expected, timeout_s=60.0, what=''):  # (60 s: a node's start took 15 s and more at load 10)
        def ok():
            with self.peer.lock:
                last = self.peer.efforts[-1][1] if self.peer.efforts else None
            return last is not None and np.allclose(last, expected, rtol=1e-9, atol=1e-9)
        assert self.peer.wait_for(ok, timeout_s, 0.005), (
            f'output never became {what}: last {self.peer.efforts[-1][1] if self.peer.efforts else None}\n'
            f'{self.node.output()[-3000:]}')

    def wait_status(self, check, pred, since, timeout_s=15.0):
        def ok():
            s = latest(self.peer, check, since)
            return s is not None and pred(s)
        assert self.peer.wait_for(ok, timeout_s, 0.01), (check, latest(self.peer, check, since))
        return latest(self.peer, check, since)

    def close(self):
        for d in self.drivers:
            d.close()
        self.peer.close()
        return self.node.stop()


@pytest.fixture
def rig(ros_env):
    r = Rig(ros_env)
    yield r
    r.close()


@pytest.fixture
def patient_rig(ros_env):
    """A rig whose node waits 2 s before joint_states are stale: for tests that compare the
    feedforward with a trajectory, which a driver thread stalled on a loaded machine would
    otherwise interrupt with gravity hold (whose feedforward is the measured q)."""
    r = Rig(ros_env, ['-p', 'joint_state_timeout_s:=2.0'])
    yield r
    r.close()


# -- the joint_states publisher --------------------------------------------------------------

def test_joint_states_stall_holds_gravity_then_recovers(rig, dyn):
    """joint_states stop for 2.5 s (a driver that stalls, then resumes).

    Behaviour: 0.1 s (joint_state_timeout_s) after the last message the node commands gravity
    compensation at the last measured position (no velocity term, no trajectory, no wrench),
    still at the control rate; input freshness goes to ERROR "joint_states stale ...;
    holding gravity compensation at the last measured position". When messages resume,
    the next cycle computes from them again and freshness returns to OK.
    """
    d = rig.driver()
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)), what='the measured-state torque')
    d.paused.set()
    t_stall = time.monotonic()
    rig.wait_output(dyn.gravity(Q_A), what='the gravity hold')
    s = rig.wait_status('input freshness', lambda s: level(s) == 2, t_stall)
    assert 'stale' in s.message and 'holding gravity' in s.message, s.message
    # Gravity hold goes on (not one last command): the next 100 commands, however long a
    # loaded machine takes over them (not those of a fixed window, which may hold the last
    # fresh ones, late, or few), are all gravity; and the stall lasts 2.5 s at least.
    n_hold = len(rig.peer.efforts)
    assert rig.peer.wait_for(lambda: len(rig.peer.efforts) >= n_hold + 100
                             and time.monotonic() > t_stall + 2.5, 30), rig.node.output()[-3000:]
    with rig.peer.lock:
        held = rig.peer.efforts[n_hold:]
    for _, e in held:
        np.testing.assert_allclose(e, dyn.gravity(Q_A), rtol=1e-9, atol=1e-9)
    t_resume = time.monotonic()
    d.q, d.qd = Q_B.copy(), QD_B.copy()
    d.paused.clear()
    rig.wait_output(dyn.torque(Q_B, QD_B, np.zeros(6)), what='the torque of the resumed state')
    rig.wait_status('input freshness', lambda s: level(s) == 0, t_resume)
    assert rig.node.alive()


def test_joint_states_publisher_restart(rig, dyn):
    """The driver's node dies and a new one (another rclpy context and node) starts 1 s later.

    Behaviour: while no publisher exists, gravity hold at the last position with freshness
    ERROR; the new publisher is discovered and matched with no action on the node's side,
    and its first messages bring back the measured-state torques (their stamps are newer,
    so they are accepted).
    """
    d = rig.driver()
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)))
    d.close()
    rig.drivers.remove(d)
    t_dead = time.monotonic()
    rig.wait_output(dyn.gravity(Q_A), what='the gravity hold')
    rig.wait_status('input freshness', lambda s: level(s) == 2, t_dead)
    time.sleep(1.0)
    t_new = time.monotonic()
    rig.driver(Q_B, QD_B, name='fake_driver_restarted')
    rig.wait_output(dyn.torque(Q_B, QD_B, np.zeros(6)), what='the torque of the new driver\'s state')
    rig.wait_status('input freshness', lambda s: level(s) == 0, t_new)
    assert rig.node.alive()


@pytest.mark.parametrize('q2', [1e10, 1e154, 1e300])
def test_absurd_measured_positions_are_rejected_and_the_last_good_held(rig, dyn, q2):
    """The driver starts reporting joint_2 at 1e10, 1e154 or 1e300 rad (a scaling or encoder
    fault) and goes on doing so.

    Behaviour: each such message is rejected: input validation WARN "joint_states rejected:
    joint_2 at ... rad is more than 0.2 rad (joint_state_limit_margin_rad) past its upper
    limit ...: a driver fault", the rejections counted; the node never computes at those
    angles: 0.1 s on, it holds gravity compensation at the last good state (finite torques),
    with input freshness ERROR.
    """
    d = rig.driver()
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)), what='the measured-state torque')
    t_bad = time.monotonic()
    bad = Q_A.copy()
    bad[1] = q2
    d.q = bad
    rig.wait_output(dyn.gravity(Q_A), what='the gravity hold at the last good state')
    t_held = time.monotonic()
    s = rig.wait_status('input validation', lambda s: 'driver fault' in s.message, t_bad)
    assert level(s) == 1 and f'joint_2 at {q2:.6g} rad' in s.message and 'upper limit +2.530727 rad' in s.message, s
    assert int(kv(s)['joint_states_rejected']) > 0, kv(s)
    time.sleep(0.5)
    for _, e in rig.efforts_since(t_bad):
        assert np.all(np.isfinite(e))
    for _, e in rig.efforts_since(t_held):  # only bad messages come: the hold goes on
        np.testing.assert_allclose(e, dyn.gravity(Q_A), rtol=1e-9, atol=1e-9)
    assert rig.node.alive()


def test_a_positioners_own_joint_states_are_not_the_arms(rig, dyn):
    """Next to the arm's driver, a positioner publishes joint_states of its own two joints
    on the same topic, at 100 Hz.

    Behaviour: those messages are not the arm's: ignored and counted (input validation value
    joint_states_not_the_arm), no "joints missing" warning; input validation stays OK with
    "inputs valid" and the torques are the arm's measured-state ones.
    """
    rig.driver()
    rig.driver(q=[0.3, -1.2], qd=[0.0, 0.0], rate_hz=100.0, name='positioner_driver',
               names=('positioner_rotate', 'positioner_tilt'))
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)), what='the measured-state torque')
    t0 = time.monotonic()
    assert rig.peer.wait_for(lambda: sum(1 for _, st in rig.peer.statuses(t0)
                                         if st.name == 'torque_node: input validation') >= 2, 15)
    for _, st in rig.peer.statuses(t0):
        if st.name == 'torque_node: input validation':
            assert level(st) == 0 and st.message == 'inputs valid', st.message
    values = kv(latest(rig.peer, 'input validation'))
    assert values['joint_states_rejected'] == '0' and int(values['joint_states_not_the_arm']) > 0, values
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)), what='the measured-state torque')
    assert rig.node.alive()


# -- the trajectory publisher ----------------------------------------------------------------

def test_trajectory_over_the_speed_or_position_limits_is_refused_at_receipt(patient_rig, robot, dyn):
    """While a 10 s trajectory runs, one arrives that moves joint_1 at 60 times its URDF
    speed limit, and another that puts joint_3 past its position limit.

    Behaviour: each is refused when it comes, input validation ERROR "trajectory rejected:
    ... joint_1 moves at 144 rad/s, over its URDF velocity limit 2.4 rad/s ..." (then "...
    joint_3 at 2.3 rad is past its upper limit +2.094395 rad"), trajectories_rejected
    counting them; the trajectory in force goes on (trajectories_accepted stays 1, the node
    commands along it), no effort clamped.
    """
    rig = patient_rig
    rig.driver()
    rig.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)))
    traj = plan_joint(robot, Q_A, Q_B, 10.0, 0.05)
    start = rig.peer.now_s() + 0.2
    rig.peer.publish_trajectory(NAMES, traj.t_s, traj.q, traj.qd, traj.qdd, start_s=start)
    rig.wait_status('input validation', lambda s: kv(s)['trajectories_accepted'] == '1', 0.0)
    q_fast = traj.q[0].copy()
    q_fast[0] += 60 * 2.4 * 0.01
    t_fast = time.monotonic()
    rig.peer.publish_trajectory(NAMES, [0.5, 0.51], [traj.q[0], q_fast])
    s = rig.wait_status('input validation', lambda s: 'joint_1 moves at' in s.message, t_fast)
    assert level(s) == 2 and 'over its URDF velocity limit 2.4 rad/s' in s.message, s.message
    assert (kv(s)['trajectories_accepted'], kv(s)['trajectories_rejected']) == ('1', '1'), kv(s)
    q_past = Q_B.copy()
    q_past[2] = 2.3
    t_past = time.monotonic()
    rig.peer.publish_trajectory(NAMES, [2.0], [q_past])
    s = rig.wait_status('input validation', lambda s: 'joint_3 at 2.3 rad is past its upper limit +2.094395 rad'
                        in s.message, t_past)
    assert (kv(s)['trajectories_accepted'], kv(s)['trajectories_rejected']) == ('1', '2'), kv(s)
    # Still the first trajectory: the desired positions on ~/feedforward are its samples.
    sampler = TrajectorySampler(robot.joint_names)
    sampler.set(JointTrajectoryData(NAMES, start, traj.t_s, traj.q, traj.qd, traj.qdd), start - 0.2, (Q_A, None, None))
    t_check = rig.peer.now_s() + 0.3
    assert rig.peer.wait_for(lambda: rig.peer.feedforward_past(t_check + 0.2), 30), rig.node.output()
    with rig.peer.lock:
        after = [m for m in rig.peer.feedforward if t_check < stamp(m) < start + traj.t_s[-1]]
    assert after
    for m in after:
        np.testing.assert_allclose(np.array(m.position), sampler.sample(stamp(m)).q_rad, atol=1e-6)
    assert kv(latest(rig.peer, 'effort limits'))['cycles_beyond_limits'] == '0'
    assert rig.node.alive()



def publish_trajectory_from_own_node(domain, t, q, qd, qdd, lead_s, live_s=0.3) -> float:
    """A planner that publishes one trajectory and dies live_s (s) after (mid-seam for the node).

    The trajectory starts lead_s after the planner has matched the node (discovery alone
    took over 1 s on a loaded machine); returns that start, s on the system clock."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('seam_planner', context=ctx)
    pub = node.create_publisher(JointTrajectory, 'joint_trajectory',
                                QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 10
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    start_s = node.get_clock().now().nanoseconds * 1e-9 + lead_s
    msg = JointTrajectory()
    msg.header.stamp = to_time(start_s)
    msg.joint_names = list(NAMES)
    for i, ti in enumerate(t):
        msg.points.append(JointTrajectoryPoint(positions=q[i].tolist(), velocities=qd[i].tolist(),
                                               accelerations=qdd[i].tolist(), time_from_start=to_duration(ti)))
    pub.publish(msg)
    time.sleep(live_s)  # let reliable delivery finish, then die mid-seam
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return start_s


@pytest.mark.parametrize('source', ['auto', 'trajectory'])
def test_trajectory_publisher_dies_mid_seam(ros_env, robot, dyn, source):
    """The trajectory's publisher dies 0.3 s into a 2 s trajectory.

    Behaviour: nothing changes for the node: a JointTrajectory is a whole plan, received
    at once, so the node follows it to its end, sample for sample as the core's sampler.
    After the last point, command_source "auto" compensates the measured joint_states
    (torque(q, qd, 0)); command_source "trajectory" holds the last point (position, zero
    velocity and acceleration: gravity there) for as long as trajectory_timeout_s allows
    (0, the default: forever), with input validation OK throughout.
    """
    # joint_state_timeout_s 2 s: a driver thread stalled on a loaded machine must not put the
    # node on gravity hold mid-trajectory (its feedforward is then the measured q).
    r = Rig(ros_env, ['-p', f'command_source:={source}', '-p', 'joint_state_timeout_s:=2.0'])
    try:
        r.driver()
        r.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)) if source == 'auto' else dyn.gravity(Q_A))
        traj = plan_joint(robot, Q_A, Q_B, 2.0, 0.01)
        # Its start 2 s after the planner matched the node (0.3 s before: a loaded machine's
        # receiver, pipe and worker could take that and more, and the cycles before the start
        # the node then ran are not the trajectory's); the planner dies 0.3 s into it.
        lead_s = 2.0
        start = publish_trajectory_from_own_node(r.domain, traj.t_s, traj.q, traj.qd, traj.qdd, lead_s, lead_s + 0.3)
        assert r.peer.wait_for(lambda: r.peer.feedforward_past(start + traj.t_s[-1] + 0.5), 30), r.node.output()
        sampler = TrajectorySampler(robot.joint_names)
        sampler.set(JointTrajectoryData(NAMES, start, traj.t_s, traj.q, traj.qd, traj.qdd), start - lead_s,
                    (Q_A, None, None))
        with r.peer.lock:
            during = [m for m in r.peer.feedforward if start + 0.35 < stamp(m) < start + traj.t_s[-1] - 0.01]
        # The part after the planner died: ~820 at 500 Hz; the floor, 1 % of that, fails only a
        # loop that all but stopped.
        assert len(during) >= 10, len(during)
        worst = max(float(np.max(np.abs(np.array(m.position) - sampler.sample(stamp(m)).q_rad))) for m in during)
        assert worst < 1e-6, worst
        after = dyn.torque(Q_A, QD_A, np.zeros(6)) if source == 'auto' else dyn.gravity(Q_B)
        r.wait_output(after, what='the post-trajectory command')
        s = r.wait_status('input validation', lambda s: True, time.monotonic())
        assert level(s) == 0 and kv(s)['trajectories_accepted'] == '1', s
        assert r.node.alive()
    finally:
        r.close()


# -- the clock -------------------------------------------------------------------------------

def clock_time(t_s: float):
    """builtin_interfaces/Time from integer nanoseconds (ros_peer.to_time wraps x.9999999995 s
    to x.0 s without carrying the second: a spurious 1 s jump back on /clock)."""
    ns = round(t_s * 1e9)
    return to_time(0.0).__class__(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class SimClock:
    """/clock from this process at real rate from t0 (s), as `ros2 bag play --clock`; jump_back
    moves it back, as a bag loop does."""

    def __init__(self, peer, t0=1000.0):
        self.pub = peer.node.create_publisher(Clock, '/clock', 10)
        self.lock = threading.Lock()
        self.t = t0
        self._last = time.monotonic()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def now(self) -> float:
        with self.lock:
            wall = time.monotonic()
            self.t += wall - self._last
            self._last = wall
            return self.t

    def _run(self):
        while not self._stop.is_set():
            self.pub.publish(Clock(clock=clock_time(self.now())))
            time.sleep(0.002)

    def jump_back(self, by_s):
        with self.lock:
            self.t -= by_s

    def close(self):
        self._stop.set()
        self.thread.join(timeout=2)


def test_sim_clock_jumps_back(ros_env, robot, dyn):
    """use_sim_time, and /clock goes back 5 s while joint_states (stamped on /clock) flow, as
    when `ros2 bag play --clock --loop` starts over.

    Behaviour: the node keeps commanding at the control rate; joint_states stamped on the
    new, earlier time line are accepted (the node sees its clock go back, so an older stamp
    is not "older than the last one"); the jump detector starts over on the new time line
    (no "time does not increase" error) and a trajectory in force is dropped (its times are
    on the old time line); input validation reports "clock jumped back 5.0 s" (WARN) for
    2 s, then OK; the periodic diagnostics keep coming, once per period.
    """
    r = Rig(ros_env, ['-p', 'use_sim_time:=true'])
    clock = SimClock(r.peer)
    try:
        d = r.driver(stamp_fn=clock.now)
        r.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)), what='the measured-state torque on sim time')
        # A long trajectory in force at the jump.
        traj = plan_joint(robot, Q_A, Q_B, 20.0, 0.05)
        r.peer.publish_trajectory(NAMES, traj.t_s, traj.q, traj.qd, traj.qdd, start_s=clock.now() + 0.2)
        r.wait_status('input validation', lambda s: kv(s)['trajectories_accepted'] == '1', 0.0)
        time.sleep(1.0)
        t_jump = time.monotonic()
        clock.jump_back(5.0)
        d.q, d.qd = Q_B.copy(), QD_B.copy()
        # Fresh states on the new time line rule the output again (the trajectory is gone).
        r.wait_output(dyn.torque(Q_B, QD_B, np.zeros(6)), what='the torque of the state after the jump')
        s = r.wait_status('input validation', lambda s: 'clock jumped back' in s.message, t_jump)
        assert level(s) == 1, s
        r.wait_status('input validation', lambda s: level(s) == 0, t_jump + 0.5)
        r.wait_status('trajectory continuity', lambda s: level(s) == 0, t_jump + 0.5)
        r.wait_status('input freshness', lambda s: level(s) == 0, t_jump + 0.5)
        # The periodic set keeps its period on the new time line.
        t0 = time.monotonic()
        assert r.peer.wait_for(lambda: sum(1 for _, s in r.peer.statuses(t0)
                                           if s.name == 'torque_node: loop timing') >= 3, 10)
        n = len(r.efforts_since(t0))
        assert n > 0 and r.node.alive()
    finally:
        clock.close()
        r.close()


# -- the node process ------------------------------------------------------------------------

def test_sigkill_and_restart_keeps_no_state(ros_env, robot, dyn):
    """torque_node is killed with SIGKILL during a 10 s trajectory and started again.

    Behaviour: the new process starts from nothing: no trajectory (the one published before
    the kill is not resumed: the node's subscription is volatile, so not even a latched
    publisher's copy would reach it), counters at zero, and the first fresh joint_states
    give the measured-state torque; the peer's publishers and subscriptions match the new
    process without being restarted.
    """
    # (joint_states stale only after 2 s, both nodes: this process's driver thread stalls over
    # the default 0.1 s on a loaded machine, and the gravity hold is not what is checked here)
    patience = ['-p', 'joint_state_timeout_s:=2.0']
    r = Rig(ros_env, patience)
    try:
        d = r.driver()
        r.wait_output(dyn.torque(Q_A, QD_A, np.zeros(6)))
        traj = plan_joint(robot, Q_A, Q_B, 10.0, 0.05)
        r.peer.publish_trajectory(NAMES, traj.t_s, traj.q, traj.qd, traj.qdd, start_s=r.peer.now_s() + 0.1)
        r.wait_status('input validation', lambda s: kv(s)['trajectories_accepted'] == '1', 0.0)
        time.sleep(1.0)
        code, _ = r.node.stop(signal.SIGKILL)
        assert code == -signal.SIGKILL
        t_restart = time.monotonic()
        r.node = NodeProcess(r.env, ['-p', 'control_rate_hz:=500.0', *patience])
        d.q, d.qd = Q_B.copy(), QD_B.copy()
        r.wait_output(dyn.torque(Q_B, QD_B, np.zeros(6)), what='the measured-state torque after restart')
        s = r.wait_status('input validation', lambda s: True, t_restart)
        assert kv(s)['trajectories_accepted'] == '0' and level(s) == 0, s
        # The old trajectory would now be mid-way: the next 100 commands are the measured
        # state's (or its gravity hold, if this process's driver thread stalled even so: a
        # fixed 0.5 s wait then saw the hold), never the trajectory's.
        n0 = len(r.peer.efforts)
        assert r.peer.wait_for(lambda: len(r.peer.efforts) >= n0 + 100, 30), r.node.output()[-3000:]
        allowed = (dyn.torque(Q_B, QD_B, np.zeros(6)), dyn.gravity(Q_B))
        with r.peer.lock:
            after = [e for _, e in r.peer.efforts[n0:]]
        for e in after:
            assert any(np.allclose(e, a, rtol=1e-9, atol=1e-9) for a in allowed), e
        assert r.node.alive()
    finally:
        r.close()


# -- run-time parameters ---------------------------------------------------------------------

def parameter_client(peer):
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(peer.node, 'torque_node')
    assert client.wait_for_services(timeout_sec=10.0)
    return client


def call(peer, request):
    """request(): a parameter service call's future; its result (Peer.call: asked again if lost)."""
    return peer.call(request)


INVALID = [
    ('payload.mass_kg', -3.0), ('payload.mass_kg', float('nan')), ('payload.mass_kg', float('inf')),
    ('payload.com_m', [0.0, 0.1]), ('payload.inertia_kgm2', [0.1, -0.1, 0.1]),
    ('effort_limits_nm.joint_2', 0.0), ('effort_limits_nm.joint_2', -50.0),
    ('effort_limit_scale', 0.0), ('diagnostics.period_s', 0.0), ('joint_state_timeout_s', -1.0),
    ('command_source', 'bogus'), ('stale_behavior', 'explode'), ('wrench_timeout_s', float('nan')),
    ('jumps.torque_step_nm.joint_2', 0.0), ('payload.mass_kg', 'heavy'), ('clamp_efforts', 3),
    ('control_rate_hz', 100.0), ('qos.depth', 5),
]


def test_invalid_runtime_parameters_are_refused(rig, dyn):
    """Parameters set at run time to invalid values (out of range, NaN, wrong length, wrong
    type, unknown choice, read-only).

    Behaviour: each set is refused with a reason naming the parameter, the old value stays
    (get_parameters returns it) and the output does not change; a batch with one bad value
    is refused as a whole (set_parameters_atomically); a valid change afterwards applies.
    """
    from rclpy.parameter import Parameter

    rig.driver()
    expected = dyn.torque(Q_A, QD_A, np.zeros(6))
    rig.wait_output(expected)
    client = parameter_client(rig.peer)
    names = sorted({n for n, _ in INVALID})
    before = {n: v for n, v in zip(names, call(rig.peer, lambda: client.get_parameters(names)).values)}
    reasons = {}
    for name, value in INVALID:
        res = call(rig.peer, lambda: client.set_parameters([Parameter(name, value=value)])).results[0]
        assert not res.successful, (name, value)
        assert res.reason, (name, value)
        reasons[f'{name}={value!r}'] = res.reason
    after = {n: v for n, v in zip(names, call(rig.peer, lambda: client.get_parameters(names)).values)}
    assert after == before
    batch = call(rig.peer, lambda: client.set_parameters_atomically(
        [Parameter('payload.mass_kg', value=4.0), Parameter('payload.com_m', value=[0.0])])).result
    assert not batch.successful and 'payload.com_m' in batch.reason, batch
    # The output is still the old one (once a stall of this process's driver over 0.1 s has
    # passed, if one came: a fixed 0.2 s wait then saw the gravity hold); a refused 4 kg
    # applied all the same would never give it again.
    rig.wait_output(expected, what='the torque with the old torch')
    print('\nrefusals:\n' + '\n'.join(f'  {k}: {v}' for k, v in reasons.items()))
    # Arrays arrive over the parameter service as array.array: refused for their values,
    # not their container.
    assert 'must be 3 finite numbers' in reasons['payload.com_m=[0.0, 0.1]'], reasons
    assert 'every value must be >= 0' in reasons['payload.inertia_kgm2=[0.1, -0.1, 0.1]'], reasons
    ok = call(rig.peer, lambda: client.set_parameters([Parameter('payload.mass_kg', value=6.0),
                                               Parameter('payload.com_m', value=[0.0, 0.05, 0.2])])).results
    assert all(x.successful for x in ok), ok
    from rv12l_dynamics.robot.payload import Payload

    torch = Payload(mass_kg=6.0, com_m=(0.0, 0.05, 0.2), inertia_kgm2=(0.06, 0.06, 0.03))
    rig.wait_output(InverseDynamics(dyn.robot.with_payload(torch)).torque(Q_A, QD_A, np.zeros(6)),
                    what='the torque with the new torch')
    assert rig.node.alive()
