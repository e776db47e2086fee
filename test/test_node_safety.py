"""torque_node against a peer that tries to make it unsafe or silent (issue 13, items 2, 4, 5, 9).

The node runs as its own process; the peer sets its parameters over the parameter services
(rclpy's AsyncParameterClient), publishes wrenches, /clock and effort commands of its own,
and watches the effort commands and /diagnostics, all over DDS in a domain of the test's own.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from ros_peer import NodeProcess, Peer
from test_faults import Q_A, QD_A, Rig, SimClock, call, kv, latest, level, parameter_client


@pytest.fixture
def rig(ros_env):
    r = Rig(ros_env)
    yield r
    r.close()


def set_one(rig, name, value):
    client = parameter_client(rig.peer)
    return call(rig.peer, lambda: client.set_parameters([Parameter(name, value=value)])).results[0]


def wait_efforts_after(rig, t0, n=20):
    assert rig.peer.wait_for(lambda: len(rig.efforts_since(t0)) >= n, 60), rig.node.output()[-2000:]


def test_clamp_and_limits_cannot_be_loosened_at_run_time(ros_env, robot):
    """The node started with joint_2's effort limit at 1000 N m (the URDF's is 1200); a peer
    switches the clamp off, lowers that limit, raises it again, and pushes with a 1e5 N wrench.

    Behaviour: clamp_efforts:=false and stale_behavior:=stop are refused as fixed at start-up;
    the lower limit (900) is taken; 1100 N m is refused as loosening the start-up 1000; while
    the wrench acts, every command stays within the limits in force.
    """
    rig = Rig(ros_env, ['-p', 'effort_limits_nm.joint_2:=1000.0'])
    try:
        _clamp_and_limits(rig, robot)
    finally:
        rig.close()


def _clamp_and_limits(rig, robot):
    rig.driver()
    wait_efforts_after(rig, 0.0)
    res = set_one(rig, 'clamp_efforts', False)
    assert not res.successful and 'read-only' in res.reason, res
    res = set_one(rig, 'stale_behavior', 'stop')
    assert not res.successful and 'read-only' in res.reason, res
    res = set_one(rig, 'effort_limits_nm.joint_2', 900.0)
    assert res.successful, res.reason
    res = set_one(rig, 'effort_limits_nm.joint_2', 1100.0)
    assert not res.successful and 'would loosen the start-up value 1000' in res.reason, res

    stop = threading.Event()

    def push():
        while not stop.is_set():
            rig.peer.publish_wrench('tool0', [1e5, 0.0, -1e5], [0.0, 1e4, 0.0])
            time.sleep(0.02)
    pusher = threading.Thread(target=push, daemon=True)
    pusher.start()
    try:
        limits = robot.limits.effort_nm.copy()
        limits[1] = 900.0
        t0 = time.monotonic()
        # The clamp shows the wrench has reached the node; from then on, every command counts.
        rig.wait_status('effort limits', lambda s: 'clamped' in s.message and 'not clamped' not in s.message, t0)
        t1 = time.monotonic()
        wait_efforts_after(rig, t1, 200)
    finally:
        stop.set()
        pusher.join(2)
    commands = np.array([d for _, d in rig.efforts_since(t0)])
    assert np.all(np.abs(commands) <= limits + 1e-9), np.abs(commands).max(axis=0)
    assert np.any(np.isclose(np.abs(commands[:, 1]), 900.0)), 'the wrench never reached joint_2\'s limit'
    assert rig.node.alive()


def test_use_sim_time_cannot_be_switched_on_at_run_time(rig):
    """use_sim_time:=true set at run time with no /clock (the node went silent before).

    Behaviour: refused, with the reason that it is fixed at start-up; the commands go on.
    """
    rig.driver()
    wait_efforts_after(rig, 0.0)
    res = set_one(rig, 'use_sim_time', True)
    assert not res.successful and 'use_sim_time is fixed at start-up' in res.reason, res
    client = parameter_client(rig.peer)
    value = call(rig.peer, lambda: client.get_parameters(['use_sim_time'])).values[0]
    assert value.bool_value is False
    t0 = time.monotonic()
    time.sleep(0.5)
    wait_efforts_after(rig, t0)
    assert rig.node.alive()


def test_a_stopped_clock_is_reported_on_the_wall_clock(ros_env):
    """use_sim_time:=true at start-up and no /clock; then /clock comes.

    Behaviour: the node says on /diagnostics (ERROR 'torque_node: clock', and the rest of the
    status set) and in its log that the ROS clock does not advance; once /clock runs, the
    clock status is OK again and the log says the cycles resume.
    """
    node = NodeProcess(ros_env, ['-p', 'use_sim_time:=true'])
    peer = Peer(int(ros_env['ROS_DOMAIN_ID']))
    clock = None
    try:
        def stopped():
            s = latest(peer, 'clock')
            return s is not None and level(s) == 2
        assert peer.wait_for(stopped, 20), (peer.statuses()[-3:], node.output()[-2000:])
        s = latest(peer, 'clock')
        assert 'no /clock has come' in s.message and kv(s)['use_sim_time'] == 'true', s
        assert latest(peer, 'input freshness') is not None  # the whole set, not the clock alone
        assert 'ROS clock stopped' in node.output()
        t0 = time.monotonic()
        clock = SimClock(peer)
        assert peer.wait_for(lambda: (s := latest(peer, 'clock', t0)) is not None and level(s) == 0, 20), (
            latest(peer, 'clock', t0), node.output()[-2000:])
        assert peer.wait_for(lambda: 'advancing again' in node.output(), 10)
        assert node.alive()
    finally:
        if clock is not None:
            clock.close()
        peer.close()
        node.stop()


def test_two_nodes_of_one_name_both_report_an_error(ros_env):
    """Two torque_nodes named torque_node in one domain (both command the same controller).

    Behaviour: each reports 'command publishers' at ERROR on /diagnostics (told apart here by
    their hardware_id) and logs the clash.
    """
    a = NodeProcess(ros_env, ['-p', 'diagnostics.hardware_id:=cell_a'])
    b = NodeProcess(ros_env, ['-p', 'diagnostics.hardware_id:=cell_b'])
    peer = Peer(int(ros_env['ROS_DOMAIN_ID']))
    try:
        def error_from(hw):
            return any(s.name == 'torque_node: command publishers' and level(s) == 2 and s.hardware_id == hw
                       for _, s in peer.statuses())
        assert peer.wait_for(lambda: error_from('cell_a') and error_from('cell_b'), 30), (
            peer.statuses()[-4:], a.output()[-1500:], b.output()[-1500:])
        for node in (a, b):
            assert peer.wait_for(lambda node=node: '2 nodes named /torque_node' in node.output(), 10), node.output()
        assert a.alive() and b.alive()
    finally:
        peer.close()
        a.stop()
        b.stop()


def test_another_effort_publisher_is_an_error_naming_it(rig):
    """The peer publishes effort commands of its own, then stops.

    Behaviour: 'command publishers' goes to ERROR naming /rogue_commander, logged; OK once it is
    gone. (The rogue has its own context and node, never spun: destroying a publisher of the
    peer's node while its executor thread waits once left the peer deaf under load.)
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    rig.driver()
    wait_efforts_after(rig, 0.0)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=rig.domain)
    rogue = Node('rogue_commander', context=ctx)
    try:
        rogue.create_publisher(Float64MultiArray, 'effort_controller/commands', 10)
        t0 = time.monotonic()
        # (DDS may show the publisher before its node's name: '(a node not yet identified)' first.)
        s = rig.wait_status('command publishers', lambda s: level(s) == 2 and '/rogue_commander' in s.message, t0, 20)
        assert 'another publisher on /effort_controller/commands: /rogue_commander' in s.message, s
        assert rig.peer.wait_for(lambda: 'another publisher' in rig.node.output(), 10)
    finally:
        t1 = time.monotonic()
        rogue.destroy_node()
        rclpy.try_shutdown(context=ctx)
    rig.wait_status('command publishers', lambda s: level(s) == 0, t1, 20)


def test_huge_and_tiny_parameter_values_are_refused(rig):
    """A 100 000-character hardware_id and a 1 ns diagnostics period (the storm's payload).

    Behaviour: both refused with the bound in the reason; the commands go on.
    """
    rig.driver()
    wait_efforts_after(rig, 0.0)
    res = set_one(rig, 'diagnostics.hardware_id', 'x' * 100_000)
    assert not res.successful and 'at most 256 characters' in res.reason, res
    res = set_one(rig, 'diagnostics.period_s', 1e-9)
    assert not res.successful and 'must be from 0.05' in res.reason, res
    t0 = time.monotonic()
    wait_efforts_after(rig, t0)
    s = rig.wait_status('loop timing', lambda s: True, t0)
    assert s.hardware_id == 'rv12l'


def test_a_payload_no_body_has_is_refused_at_run_time(rig):
    """payload.* may change at run time (a torch change); principal moments 10, 0.01, 0.01
    kg m^2 are no body's (the largest above the sum of the other two).

    Behaviour: refused with the reason (it was taken, and the node computed the torques of a
    torch that cannot exist); a real torch's moments are taken; the commands go on.
    """
    rig.driver()
    wait_efforts_after(rig, 0.0)
    res = set_one(rig, 'payload.inertia_kgm2', [10.0, 0.01, 0.01])
    assert not res.successful and 'triangle inequality' in res.reason, res
    res = set_one(rig, 'payload.inertia_kgm2', [0.07, 0.07, 0.035])
    assert res.successful, res
    t0 = time.monotonic()
    wait_efforts_after(rig, t0)
    assert rig.node.alive()
