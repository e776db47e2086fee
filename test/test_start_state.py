"""Over DDS: a trajectory whose approach is too fast says whether it is the trajectory's fault
or that of joint_states that lag (the node knows their age)."""

from __future__ import annotations

import time

import numpy as np

from test_torque_node import NAMES, Q_HOME, Cell, latest_status, level, values

GAP_RAD = 1.2
"""joint_2's gap from the last joint_states to the trajectory's point 0: 0.5 s at its 2.4 rad/s."""


def _refusal(ros_env, stalled_s: float) -> str:
    """The node's refusal of a trajectory that starts where the arm is, GAP_RAD on joint_2 from
    where the last joint_states put it; they stopped stalled_s (s) before it was sent (0: they
    go on coming)."""
    cell = Cell(ros_env, ['-p', 'control_rate_hz:=500.0', '-p', 'joint_state_timeout_s:=5.0'])
    try:
        cell.wait_efforts()
        q_now = Q_HOME + np.array([0.0, GAP_RAD, 0.0, 0.0, 0.0, 0.0])
        if stalled_s:
            time.sleep(stalled_s)  # the driver stalls: the arm may have moved meanwhile
        since = time.monotonic()
        cell.peer.publish_trajectory(NAMES, [0.05, 1.0], [q_now, q_now])

        def refused():
            if not stalled_s:
                cell.publish_state()
            s = latest_status(cell.peer, 'input validation', since)
            return s is not None and values(s)['trajectories_rejected'] == '1'
        assert cell.peer.wait_for(refused, 10, 0.005), cell.node.output()
        status = latest_status(cell.peer, 'input validation', since)
        assert level(status) == 2 and 'on the way from the start state to point 0' in status.message
        return status.message
    finally:
        cell.close()


def test_an_approach_from_stalled_joint_states_blames_them_not_the_trajectory(ros_env):
    """Review: it was worded as the trajectory's fault while the measured state lagged."""
    message = _refusal(ros_env, stalled_s=1.0)
    assert 'the measured state lags, not the trajectory' in message and 'fix the joint_states' in message, message


def test_an_approach_from_fresh_joint_states_is_the_trajectorys(ros_env):
    message = _refusal(ros_env, stalled_s=0.0)
    assert 'the measured state lags' not in message, message
    assert f"the trajectory's point 0 is joint_2 {GAP_RAD:.3f} rad from where the arm is" in message, message
