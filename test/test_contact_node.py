"""The node's torque-residual supervision over real DDS (issue 17): joint_states whose efforts
carry a force on the tool raise `torque_node: contact` and ~/contact, with the wrench."""

from __future__ import annotations

import threading
import time

import numpy as np
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.model import RobotModel

from test_torque_node import NAMES, Q_HOME, Cell, cell, latest_status, level, values  # noqa: F401 (cell: fixture)

FORCE_N = np.array([0.0, 0.0, -1000.0, 0.0, 0.0, 0.0])
"""A torch pressed down on a fixture: 1000 N on the tool, base axes."""


def test_efforts_with_a_force_on_the_tool_raise_contact_with_the_wrench(ros_env):
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=2.0'])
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

        def stream(effort, seconds):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                cell.peer.publish_joint_state(NAMES, Q_HOME, zero, effort=effort)
                time.sleep(0.002)

        cell.wait_efforts()
        start = time.monotonic()
        stream(hold, 1.5)  # the robot holds still, its drives holding gravity: no contact
        quiet = latest_status(cell.peer, 'contact', start)
        assert quiet is not None and level(quiet) == 0, cell.node.output()
        assert values(quiet)['contact.count'] == '0' and int(values(quiet)['samples']) > 0
        assert cell.peer.wait_for(lambda: seen[-1:] == [False], 5.0)
        contact_from = time.monotonic()
        stream(pushed, 1.0)
        assert cell.peer.wait_for(lambda: any(level(s) == 2 for _, s in cell.peer.statuses(contact_from)
                                              if s.name == 'torque_node: contact'), 5.0), cell.node.output()
        assert not any(level(s) == 2 for _, s in cell.peer.statuses(start)
                       if s.name == 'torque_node: contact' and _ < contact_from), 'an alarm before the contact'
        assert cell.peer.wait_for(lambda: True in seen, 5.0)
        status = latest_status(cell.peer, 'contact', contact_from)
        kv = values(status)
        assert level(status) == 2 and kv['contact.count'] == '1'
        force = np.array([float(x) for x in kv['last.force_base_n'].split()])
        np.testing.assert_allclose(force, FORCE_N[:3], atol=0.05 * 1000.0)
        assert 'joint_2' in kv['last.joints']
        stream(hold, 0.5)  # released: ~/contact goes back to False
        assert cell.peer.wait_for(lambda: seen[-1:] == [False], 5.0)
        assert 'contact at t=' in cell.node.output()  # the ERROR is in the log too
    finally:
        cell.close()


def test_joint_states_without_efforts_say_the_residual_is_not_supervised(cell):
    cell.wait_efforts()
    start = time.monotonic()
    cell.stream(1.5)
    status = latest_status(cell.peer, 'contact', start)
    assert status is not None and level(status) == 0 and 'not supervised' in status.message
