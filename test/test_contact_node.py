"""The node's torque-residual supervision over real DDS (issue 17): joint_states whose efforts
carry a force on the tool raise `torque_node: contact` and ~/contact, with the wrench."""

from __future__ import annotations

import datetime
import threading
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from rv12l_dynamics.engine.residual import DEFAULT_THRESHOLD_FRACTION
from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel

from test_torque_node import NAMES, Q_HOME, Cell, cell, latest_status, level, values  # noqa: F401 (cell: fixture)

FORCE_N = np.array([0.0, 0.0, -1000.0, 0.0, 0.0, 0.0])
"""A torch pressed down on a fixture: 1000 N on the tool, base axes."""


def test_efforts_with_a_force_on_the_tool_raise_contact_with_the_wrench(ros_env):
    # qos.depth 1000 (the peer's too): every joint state reaches the observer, however late, so
    # the latency in stamp time does not depend on scheduling (with 10, a node stalled beside
    # CPU-bound work dropped the first 0.15 s of pushed states and raised it 164 ms in).
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0',
                          '-p', 'qos.depth:=1000'])
    try:
        seen: list[bool] = []
        lock = threading.Lock()

        def on_contact(msg: Bool) -> None:
            with lock:
                seen.append(bool(msg.data))
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        cell.peer.node.create_subscription(Bool, '/torque_node/contact', on_contact, latched)
        robot = RobotModel.default()
        dyn = InverseDynamics(robot)
        zero = np.zeros(6)
        hold = dyn.torque(Q_HOME, zero, zero)
        pushed = dyn.torque(Q_HOME, zero, zero, FORCE_N, WrenchFrame.BASE)

        # Stamps 2 ms apart, each published once the node's clock has reached it: the observer
        # works in stamp time, so what it sees does not depend on how the publisher was scheduled.
        stamp = [cell.peer.now_s()]

        def stream(effort, seconds):
            first = stamp[0] + 0.002
            for _ in range(int(seconds / 0.002)):
                stamp[0] += 0.002
                while cell.peer.now_s() < stamp[0]:
                    time.sleep(0.0005)
                cell.peer.publish_joint_state(NAMES, Q_HOME, zero, stamp_s=stamp[0], effort=effort)
            return first

        cell.wait_efforts()
        stamp[0] = cell.peer.now_s()
        start = time.monotonic()
        stream(hold, 1.5)  # the robot holds still, its drives holding gravity: no contact
        # (the periodic set, 1 Hz, that has them: waited for, the stream held still meanwhile;
        # 1.5 s of streaming did not always bring one on a loaded machine)
        assert cell.peer.wait_for(lambda: (s := latest_status(cell.peer, 'contact', start)) is not None
                                  and int(values(s)['samples']) > 0, 15), cell.node.output()
        quiet = latest_status(cell.peer, 'contact', start)
        assert quiet is not None and level(quiet) == 0, cell.node.output()
        assert values(quiet)['contact.count'] == '0' and int(values(quiet)['samples']) > 0
        assert cell.peer.wait_for(lambda: seen[-1:] == [False], 15.0)
        contact_from = time.monotonic()
        first_pushed_s = stream(pushed, 1.0)
        assert cell.peer.wait_for(lambda: any(level(s) == 2 for _, s in cell.peer.statuses(contact_from)
                                              if s.name == 'torque_node: contact'), 15.0), cell.node.output()
        assert not any(level(s) == 2 for _, s in cell.peer.statuses(start)
                       if s.name == 'torque_node: contact' and _ < contact_from), 'an alarm before the contact'
        assert cell.peer.wait_for(lambda: True in seen, 15.0)

        def force_of(status):
            return np.array([float(x) for x in values(status)['last.force_base_n'].split()])

        # The status sent at the alarm holds the residual then, still rising (its lag 1/K); the
        # periodic ones hold the contact's peak: the applied force.
        def settled():
            s = latest_status(cell.peer, 'contact', contact_from)
            return s is not None and level(s) == 2 and abs(force_of(s)[2] - FORCE_N[2]) < 50.0
        assert cell.peer.wait_for(settled, 15.0), values(latest_status(cell.peer, 'contact', contact_from))
        status = latest_status(cell.peer, 'contact', contact_from)
        kv = values(status)
        assert kv['contact.count'] == '1'
        np.testing.assert_allclose(force_of(status), FORCE_N[:3], atol=0.05 * 1000.0)
        assert kv['last.joints'], kv
        # joint_5's residual settles at 6.4 times its threshold (joint_2's at 2.2): raised within
        # 20 ms (stamp time) of the first state that carried the force.
        # (the status gives times since its start and as UTC, never as 1.7e9 s stamps)
        detected_s = datetime.datetime.fromisoformat(kv['last.detected_utc'].replace('Z', '+00:00')).timestamp()
        latency_s = detected_s - first_pushed_s
        assert 0.0 < latency_s <= 0.020 + 1e-6, (latency_s, kv)
        assert 0.0 < float(kv['last.detected_since_start_s']) < 1e6, kv
        stream(hold, 0.5)  # released: ~/contact goes back to False
        assert cell.peer.wait_for(lambda: seen[-1:] == [False], 15.0)
        assert 'contact at t0+' in cell.node.output()  # the ERROR is in the log too
    finally:
        cell.close()


@pytest.mark.parametrize('late_s', [0.0, 1.5])
def test_a_process_force_measured_on_tool_wrench_is_no_contact(ros_env, late_s):
    """Review (issue 17): the residual did not take off the measured tool_wrench, so a welding
    force the node compensates, and the drives push against, was an ERROR `contact`. The force
    ramps up over 2 s and the thresholds are 2.5 times the default, so that a wrench delivered
    even 0.5 s after the joint_states that carry it (two topics, a loaded machine) moves the
    residual by less than its threshold; the full force unsubtracted is 2.6 times it (joint_5).

    late_s: both topics come that long after their stamps (a driver's and a sensor's latency,
    or a publisher catching up after a stall: beside CPU burners this test's states came 2.3 s
    after their stamps), longer than wrench_timeout_s. The state stamped t carries the force of
    the wrench stamped t however late both come (failed before: the wrench judged stale by the
    node clock at the state's arrival, 'contact ... residual +67.1 N m on joint_5')."""
    robot = RobotModel.default()
    thresholds = ','.join(f'{2.5 * DEFAULT_THRESHOLD_FRACTION * e:.6f}' for e in robot.limits.effort_nm)
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0',
                          '-p', 'wrench_timeout_s:=1.0', '-p', f'contact.threshold_nm:=[{thresholds}]'])
    try:
        dyn = InverseDynamics(robot)
        zero = np.zeros(6)
        cell.wait_efforts()
        stamp = cell.peer.now_s()  # after wait_efforts' states: the stream's stamps in order after theirs
        start = time.monotonic()
        steps = int(3.0 / 0.002)
        for k in range(steps):
            stamp += 0.002
            while cell.peer.now_s() < stamp + late_s:
                time.sleep(0.0005)
            force = FORCE_N * min(1.0, max(0.0, (k - 250) / 1000))  # 0.5 s still, 2 s ramp, 0.5 s full
            effort = dyn.torque(Q_HOME, zero, zero, force, WrenchFrame.BASE)
            cell.peer.publish_wrench(robot.base_link, force[:3], force[3:], stamp_s=stamp)
            cell.peer.publish_joint_state(NAMES, Q_HOME, zero, stamp_s=stamp, effort=effort)
        done = time.monotonic()

        def reported():
            s = latest_status(cell.peer, 'contact', done)
            return s is not None and int(values(s)['samples.with_process_wrench']) > 0
        assert cell.peer.wait_for(reported, 15.0), cell.node.output()
        status = latest_status(cell.peer, 'contact', done)
        assert level(status) == 0 and values(status)['contact.count'] == '0', (status.message, values(status))
        assert not any(level(s) == 2 for _, s in cell.peer.statuses(start) if s.name == 'torque_node: contact')
    finally:
        cell.close()


def test_joint_states_without_efforts_say_the_residual_is_not_supervised(cell):
    cell.wait_efforts()
    start = time.monotonic()
    # States until a periodic set (1 Hz) since then has come (a fixed 1.5 s did not always
    # bring one on a loaded machine).
    assert cell.peer.wait_for(lambda: (cell.publish_state(), latest_status(cell.peer, 'contact', start))[1]
                              is not None, 15, 0.005), cell.node.output()
    status = latest_status(cell.peer, 'contact', start)
    assert status is not None and level(status) == 0 and 'not supervised' in status.message


def test_a_threshold_fraction_that_would_not_apply_is_refused(ros_env):
    from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    cell = Cell(ros_env, ['-p', 'contact.threshold_nm:=[50.0,100.0,40.0,8.0,8.0,4.0]'])
    try:
        cell.wait_efforts()
        from rcl_interfaces.srv import GetParameters

        getter = cell.peer.node.create_client(GetParameters, '/torque_node/get_parameters')
        assert getter.wait_for_service(timeout_sec=10.0)
        got = cell.peer.call(lambda: getter.call_async(GetParameters.Request(names=['contact.threshold_nm'])))
        # (the node answering is the one this test started, not another in the domain)
        assert list(got.values[0].double_array_value) == [50.0, 100.0, 40.0, 8.0, 8.0, 4.0]
        client = cell.peer.node.create_client(SetParameters, '/torque_node/set_parameters')
        assert client.wait_for_service(timeout_sec=10.0)
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.01)
        result = cell.peer.call(lambda: client.call_async(SetParameters.Request(
            parameters=[ParameterMsg(name='contact.threshold_fraction', value=value)]))).results[0]
        assert not result.successful and 'contact.threshold_nm gives the thresholds' in result.reason, cell.node.output()
    finally:
        cell.close()
