"""torque_node's trajectory receiver process (issue 13 item 3): the outcome's pipe format, and the
node with its receiver over real DDS: it commands, takes, refuses and reports as it does alone,
says when the receiver dies and starts another, and leaves none behind when it ends."""

from __future__ import annotations

import os
import pickle
import re
import signal
import threading
import time

import numpy as np
import pytest

from rv12l_dynamics.engine.trajectory import JointTrajectoryData
from rv12l_dynamics.engine.trajectory_transfer import (ControllerTrajectory, OutcomeReader, Ready, Refused, Unread,
                                                       read_trajectory, send)

from test_faults import NAMES, Rig, kv, latest, level
from test_robustness import big_trajectory_bytes


PROCESS = ['-p', 'inputs.trajectory_receiver:=process']
"""The receiver process (opt-in; said, so that these tests do not depend on the default)."""


def _round_trip(*outcomes):
    read_fd, write_fd = os.pipe()
    reader = OutcomeReader(read_fd)
    got = []
    for outcome in outcomes:
        # Written from another thread: an outcome bigger than the pipe's buffer is read as it goes.
        writer = threading.Thread(target=send, args=(write_fd, outcome))
        writer.start()
        got.append(reader.read())
        writer.join()
    os.close(write_fd)
    got.append(reader.read())  # end of file: None
    reader.close()
    return got


def test_outcomes_come_through_the_pipe_as_they_were_sent():
    q = np.radians(np.arange(600.0).reshape(100, 6))
    regular = JointTrajectoryData(tuple(NAMES), 12.5, np.arange(100) * 0.01, q, q * 2, None)
    ragged = JointTrajectoryData(('joint_1',), 0.0, np.array([0.1, 0.2]), [np.array([1.0]), np.array([])], [], [])
    cdr = os.urandom(3 << 20)  # the node's trajectory for a JTC, down the receiver's stdin: 3 MiB, > a pipe's buffer
    got = _round_trip(regular, ragged, Unread('cannot decode (x)'), Refused('trajectory rejected: y'), Ready(),
                      ControllerTrajectory(pickle.PickleBuffer(cdr)))
    a, b, unread, refused, ready, to_controller, end = got
    assert bytes(to_controller.cdr) == cdr
    a, b = a.unpack(), b.unpack()
    assert a.joint_names == regular.joint_names and a.start_time_s == 12.5 and a.accelerations is None
    for field in ('time_from_start_s', 'positions', 'velocities'):
        np.testing.assert_array_equal(getattr(a, field), getattr(regular, field))
    assert b.joint_names == ('joint_1',) and [list(p) for p in b.positions] == [[1.0], []]
    assert unread == Unread('cannot decode (x)') and refused == Refused('trajectory rejected: y')
    assert ready == Ready() and end is None


def test_read_trajectory_sorts_what_it_refuses():
    raw = big_trajectory_bytes(np.zeros(6), 3)
    assert read_trajectory(raw, max_names=6, max_points=10).positions.shape == (3, 6)
    assert isinstance(read_trajectory(raw[:40], max_names=6, max_points=10), Unread)
    refused = read_trajectory(raw, max_names=6, max_points=2)
    assert isinstance(refused, Refused) and 'more than the limit of 2' in refused.reason


def assert_trajectories_taken(rig, since):
    """A trajectory is taken (published again and again: the peer may count a killed
    receiver's subscription until DDS sees it gone)."""
    def taken():
        rig.peer.publish_trajectory(NAMES, [0.5, 1.0], [np.zeros(6), np.full(6, 0.1)])
        s = latest(rig.peer, 'input validation', since)
        return s is not None and int(kv(s)['trajectories_accepted']) >= 1
    assert rig.peer.wait_for(taken, 20, 0.5), rig.node.output()[-3000:]


def receiver_pid(rig, since=0.0) -> int:
    rig.wait_status('trajectory receiver', lambda s: 'pid' in kv(s), since)
    return int(kv(latest(rig.peer, 'trajectory receiver', since))['pid'])


def wait_commands(rig, n=20):
    t0 = time.monotonic()
    # (60 s: at load 19 the node had printed nothing yet after 15 s)
    assert rig.peer.wait_for(lambda: len(rig.efforts_since(t0)) >= n, 60), rig.node.output()[-3000:]


def trajectory_counts(rig, since, accepted, rejected):
    """Wait for input validation's counts; returns that status."""
    return rig.wait_status('input validation', lambda s: (kv(s)['trajectories_accepted'], kv(s)['trajectories_rejected'])
                           == (str(accepted), str(rejected)), since)


def test_with_the_receiver_the_node_takes_refuses_and_reports_as_alone(ros_env):
    """A good trajectory executed; one naming a seventh joint, one over the byte cap and CDR
    garbage refused, each counted and reported as the node reports them itself."""
    rig = Rig(ros_env, ['-p', 'inputs.max_trajectory_bytes:=100000', *PROCESS])
    try:
        rig.driver()
        wait_commands(rig)
        pid = receiver_pid(rig)
        assert pid != rig.node.proc.pid and 'taking /joint_trajectory for /torque_node' in rig.node.output()
        since = time.monotonic()
        rig.peer.publish_trajectory(NAMES, [0.5, 1.0], [np.zeros(6), np.full(6, 0.1)])
        trajectory_counts(rig, since, 1, 0)
        rig.peer.publish_trajectory([*NAMES, 'joint_7'], [0.5], [np.zeros(7)])
        s = trajectory_counts(rig, since, 1, 1)
        assert 'trajectory rejected: the trajectory names 7 joints, more than the 6' in s.message, s.message
        big = big_trajectory_bytes(np.zeros(6), 2000)
        rig.peer.trajectory_pub.publish(big)
        s = trajectory_counts(rig, since, 1, 2)
        assert f'{len(big)} bytes, more than inputs.max_trajectory_bytes (100000)' in s.message, s.message
        rig.peer.trajectory_pub.publish(b'\x00\x01\x00\x00' + b'\xff' * 20)
        s = trajectory_counts(rig, since, 1, 3)
        assert 'cannot decode' in s.message and kv(s)['joint_trajectory_undecoded'] == '2', s
        wait_commands(rig)
        assert rig.node.alive()
    finally:
        rig.close()


def test_a_killed_receiver_is_reported_and_another_started(ros_env):
    rig = Rig(ros_env, PROCESS)
    try:
        rig.driver()
        wait_commands(rig)
        pid = receiver_pid(rig)
        since = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        s = rig.wait_status('trajectory receiver', lambda s: kv(s)['deaths'] == '1' and 'pid' in kv(s), since)
        assert level(s) == 1 and 'killed by signal 9' in s.message, s.message
        assert int(kv(s)['pid']) != pid
        assert re.search(rf'ERROR.*the trajectory receiver process ended \(pid {pid}, killed by signal 9\).*'
                         r'started another', rig.node.output()), rig.node.output()[-3000:]
        wait_commands(rig)  # the node commanded throughout
        # The new receiver takes trajectories, and publishes the one made for a JTC.
        assert rig.peer.wait_for(lambda: rig.node.output().count('taking /joint_trajectory') == 2, 15)
        assert_trajectories_taken(rig, since)

        def to_controller():
            with rig.peer.lock:
                return len(rig.peer.controller_trajectories) >= 1
        assert rig.peer.wait_for(to_controller, 20), rig.node.output()[-3000:]
        # (the killed one's publisher may stay in the graph until DDS times it out, under load
        # with its node's name not yet known: '_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_')
        def only_the_new_one():
            return set(rig.peer.publishers_of('joint_trajectory_controller/joint_trajectory')) == {
                '/torque_node_trajectory_receiver'}
        assert rig.peer.wait_for(only_the_new_one, 60, 0.1), rig.peer.publishers_of(
            'joint_trajectory_controller/joint_trajectory')
    finally:
        rig.close()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # A zombie until its parent (init, once the node is gone) reaps it.
    with open(f'/proc/{pid}/stat') as f:
        return f.read().split(') ')[1][0] == 'Z'


@pytest.mark.parametrize('how', ['SIGKILL', 'SIGINT to the process group'])
def test_the_receiver_ends_with_the_node(ros_env, how):
    """However the node ends (kill -9; Ctrl-C in a terminal, which signals the receiver too),
    its receiver ends; a Ctrl-C is no receiver death to report."""
    rig = Rig(ros_env, PROCESS)
    try:
        rig.driver()
        wait_commands(rig)
        pid = receiver_pid(rig)
        node = rig.node.proc
        if how == 'SIGKILL':
            node.kill()
        else:
            os.kill(pid, signal.SIGINT)  # as the terminal sends it to both
            node.send_signal(signal.SIGINT)
        node.wait(15)
        assert rig.peer.wait_for(lambda: _gone(pid), 15), f'receiver {pid} outlived the node'
        if how != 'SIGKILL':
            assert node.returncode == 0 and 'receiver process ended' not in rig.node.output(), rig.node.output()
    finally:
        rig.close()


def test_in_node_mode_starts_no_receiver(ros_env):
    rig = Rig(ros_env, ['-p', 'inputs.trajectory_receiver:=node'])
    try:
        rig.driver()
        wait_commands(rig)
        since = time.monotonic()
        rig.peer.publish_trajectory(NAMES, [0.5, 1.0], [np.zeros(6), np.full(6, 0.1)])
        trajectory_counts(rig, since, 1, 0)
        assert latest(rig.peer, 'trajectory receiver') is None and 'receiver' not in rig.node.output()
    finally:
        rig.close()


def test_a_receiver_that_keeps_dying_leaves_the_node_taking_trajectories_itself(ros_env):
    """Killed at once three times in a row, the receiver is not started a fourth time: the node
    says so (log ERROR, WARN on /diagnostics) and subscribes joint_trajectory itself."""
    from rv12l_dynamics.ros.trajectory_receiver import RESTARTS_BEFORE_FALLBACK

    rig = Rig(ros_env, PROCESS)
    try:
        rig.driver()
        wait_commands(rig)
        since = 0.0
        for _ in range(RESTARTS_BEFORE_FALLBACK):
            pid = receiver_pid(rig, since)
            since = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            rig.wait_status('trajectory receiver', lambda s: int(kv(s)['deaths']) >= 1, since)
        s = rig.wait_status('trajectory receiver', lambda s: kv(s)['mode'] == 'in node (fallback)', since)
        assert level(s) == 1 and 'joint_trajectory is taken in the node' in s.message, s.message
        assert 'the node takes joint_trajectory itself from now on' in rig.node.output()
        wait_commands(rig)
        assert_trajectories_taken(rig, since)
    finally:
        rig.close()


@pytest.mark.parametrize('mode', ['process', 'node'])
def test_a_burst_of_trajectories_is_all_counted(ros_env, mode):
    """BURST trajectories published back to back (bad ones, as the robustness campaign sends):
    each one is counted, rejected with its reason (validation's, or superseded by newer ones
    while qos.depth waited); none is lost on the way. Before, DDS's KEEP_LAST replaced those not
    yet taken: the receiver counted 10 of 201, the node 47. A good one sent last is accepted."""
    rig = Rig(ros_env, ['-p', f'inputs.trajectory_receiver:={mode}'])
    try:
        rig.driver()
        wait_commands(rig)
        since = time.monotonic()
        for i in range(BURST):
            # time_from_start going back: refused by validation, named
            rig.peer.publish_trajectory(NAMES, [0.5, 0.5 - 0.01 * (i + 1)], [np.zeros(6), np.full(6, 0.1)])
        rig.peer.publish_trajectory(NAMES, [0.5, 1.0], [np.zeros(6), np.full(6, 0.1)])

        def counted():
            s = latest(rig.peer, 'input validation', since)
            return s is not None and int(kv(s)['trajectories_accepted']) + int(kv(s)['trajectories_rejected']) > BURST
        rig.peer.wait_for(counted, 60, 0.05)
        s = latest(rig.peer, 'input validation', since)
        assert (kv(s)['trajectories_accepted'], kv(s)['trajectories_rejected']) == ('1', str(BURST)), kv(s)
        assert kv(s)['joint_trajectory_undecoded'] == '0', kv(s)
        reasons = {s.message for _, s in rig.peer.statuses(since) if s.name == 'torque_node: input validation'}
        assert all(re.search(r'time_from_start|superseded while it waited to be prepared \(10 newer ones came: '
                             r'qos.depth\)', r) for r in reasons - {'inputs valid'}), reasons
        assert rig.node.alive()
    finally:
        rig.close()


BURST = 200
"""Trajectories of the burst: 20 times qos.depth."""


@pytest.mark.parametrize('mode', ['process', 'node'])
def test_a_burst_of_refused_trajectories_is_reported_together_not_an_array_and_a_line_each(ros_env, mode):
    """Each refused trajectory published its own /diagnostics array at once and, refused at
    install (validation), its own log line: a flood of them took the loop's thread. Now a
    refusal is out at once unless an array went out within REFUSAL_REPORT_MIN_S, the others
    together at its end (the last one's counts too), and the log says at most one a second."""
    from rv12l_dynamics.ros.torque_node import LOG_THROTTLE_S, REFUSAL_REPORT_MIN_S

    rig = Rig(ros_env, ['-p', f'inputs.trajectory_receiver:={mode}'])
    try:
        rig.driver()
        wait_commands(rig)
        since = time.monotonic()
        lines_before = rig.node.output().count('trajectory rejected')
        for i in range(BURST):
            rig.peer.publish_trajectory(NAMES, [0.5, 0.5 - 0.01 * (i + 1)], [np.zeros(6), np.full(6, 0.1)])

        def counted():
            s = latest(rig.peer, 'input validation', since)
            return s is not None and int(kv(s)['trajectories_rejected']) == BURST
        assert rig.peer.wait_for(counted, 60, 0.05), latest(rig.peer, 'input validation', since)
        elapsed_s = time.monotonic() - since
        with rig.peer.lock:
            arrays = [arr for t, arr in rig.peer.diagnostics if t >= since]
        # The arrays of refusals (not the periodic set, which has the OK statuses too), by the
        # node's stamp: never two within REFUSAL_REPORT_MIN_S (a little less for the clock read).
        refusals = [arr.header.stamp.sec + arr.header.stamp.nanosec * 1e-9 for arr in arrays
                    if all(level(st) != 0 for st in arr.status)
                    and any(st.name == 'torque_node: input validation' for st in arr.status)]
        assert len(refusals) >= 2, len(refusals)
        assert min(np.diff(refusals)) > 0.8 * REFUSAL_REPORT_MIN_S, np.diff(refusals)
        lines = rig.node.output().count('trajectory rejected') - lines_before
        assert 1 <= lines <= elapsed_s / LOG_THROTTLE_S + 2, (lines, elapsed_s)
        assert rig.node.alive()
    finally:
        rig.close()


def test_the_receiver_is_this_trees_whatever_the_working_directory(ros_env, tmp_path):
    """The node started from a folder holding another rv12l_dynamics (a source checkout beside
    an install, an old tree): its receiver is the node's own. With `python -m` the working
    directory came first on sys.path: that folder's receiver ran (here one that exits 3; an
    old tree's died on an argument it did not know) and the node fell back."""
    from ros_peer import NodeProcess, node_command

    other = tmp_path / 'rv12l_dynamics' / 'ros'
    other.mkdir(parents=True)
    for init in (tmp_path / 'rv12l_dynamics' / '__init__.py', other / '__init__.py'):
        init.write_text('')
    (other / 'trajectory_receiver.py').write_text('raise SystemExit(3)\n')
    rig = Rig(ros_env)  # a peer and a driver; its node is replaced
    rig.node.stop()
    rig.node = NodeProcess(ros_env, ['-p', 'control_rate_hz:=500.0', *PROCESS],
                           command=['sh', '-c', f'cd {tmp_path} && exec "$0" "$@"', *node_command()])
    try:
        rig.driver()
        wait_commands(rig)
        assert_trajectories_taken(rig, 0.0)
        s = latest(rig.peer, 'trajectory receiver')
        assert kv(s)['deaths'] == '0' and kv(s)['mode'] == 'process', s
        assert 'receiver process ended' not in rig.node.output(), rig.node.output()[-3000:]
    finally:
        rig.close()


@pytest.mark.parametrize('executor', ['events', 'single_threaded'])
def test_the_receivers_trajectory_wakes_the_node(ros_env, monkeypatch, executor):
    """In the node's own process (real rclpy, its receiver process, real DDS): with the node's
    poll of the receiver put off for an hour, a trajectory the receiver reads is taken all the
    same: the thread that reads the receiver's pipe wakes the executor's thread, under either
    executor the node spins. (With the poll alone, nothing would be taken for an hour.)"""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from rv12l_dynamics.ros import torque_node as tn
    from rv12l_dynamics.ros.trajectory_receiver import trajectory_qos

    monkeypatch.setattr(tn, 'RECEIVER_POLL_PERIOD_S', 3600.0)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')  # (this process and the receiver's)
    q0 = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(ros_env['ROS_DOMAIN_ID']))
    node = peer = executor_ = None
    try:
        node = tn.TorqueNode(context=ctx, parameter_overrides=[Parameter('inputs.trajectory_receiver', value='process')])
        assert node._receiver is not None
        executor_ = EventsExecutor(context=ctx) if executor == 'events' else SingleThreadedExecutor(context=ctx)
        executor_.add_node(node)
        peer = rclpy.create_node('peer', context=ctx)
        pub = peer.create_publisher(JointTrajectory, 'joint_trajectory', trajectory_qos())

        def spin_until(done, timeout_s) -> bool:
            deadline = time.monotonic() + timeout_s
            while not done() and time.monotonic() < deadline:
                now = node.now_s()
                node.pipeline.joint_state(NAMES, q0, np.zeros(6), now, now)
                executor_.spin_once(timeout_sec=0.01)
            return done()

        assert spin_until(lambda: pub.get_subscription_count() >= 1, 30.0), 'the receiver did not subscribe'
        msg = JointTrajectory(joint_names=list(NAMES))
        for t_s, dq in ((0.5, 0.0), (1.0, 0.05)):
            msg.points.append(JointTrajectoryPoint(positions=(q0 + dq).tolist(), velocities=[0.0] * 6))
            msg.points[-1].time_from_start.sec, msg.points[-1].time_from_start.nanosec = int(t_s), int(t_s % 1 * 1e9)
        pub.publish(msg)
        assert spin_until(lambda: node.pipeline.trajectories_accepted >= 1, 30.0), (
            f'not taken: rejected {node.pipeline.trajectories_rejected}, waiting {len(node._trajectories_waiting)}, '
            f'received {len(node._receiver.received)}')
    finally:
        if executor_ is not None:
            executor_.shutdown()
        if node is not None:
            node.destroy_node()
        if peer is not None:
            peer.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_restarted_receiver_runs_as_the_node_was_started_not_as_its_loop(ros_env):
    """Started from the loop's thread, a restarted receiver inherited thread_priority's SCHED_FIFO
    and cpu_affinity's core (the first one, started before them, had neither): decoding a big
    trajectory it would take a core from the loop at the loop's priority."""
    from test_torque_node import _schedules

    def cpus_of(pid):  # the CPUs each of its threads may use
        return {frozenset(os.sched_getaffinity(int(tid))) for tid in os.listdir(f'/proc/{pid}/task')}

    mine = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    core = max(os.sched_getaffinity(0))
    rig = Rig(ros_env, [*PROCESS, '-p', 'thread_priority:=10', '-p', f'cpu_affinity:={core}'])
    try:
        rig.driver()
        wait_commands(rig)
        first = receiver_pid(rig)
        since = time.monotonic()
        os.kill(first, signal.SIGKILL)
        s = rig.wait_status('trajectory receiver', lambda s: kv(s)['deaths'] == '1' and 'pid' in kv(s), since)
        second = int(kv(s)['pid'])
        assert second != first
        assert rig.peer.wait_for(lambda: rig.node.output().count('taking /joint_trajectory') == 2, 30), \
            rig.node.output()[-3000:]  # (its threads made)
        schedules = _schedules(second)
        assert set().union(*schedules.values()) == {mine}, schedules
        assert cpus_of(second) == {frozenset(os.sched_getaffinity(0))}, cpus_of(second)
        if os.geteuid() == 0:  # allowed here: the node's loop is under SCHED_FIFO 10 on its core
            assert (1, 10) in set().union(*_schedules(rig.node.proc.pid).values())
            assert cpus_of(rig.node.proc.pid) == {frozenset({core})}
    finally:
        rig.close()
