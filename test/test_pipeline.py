"""TorquePipeline without ROS: the node's split cycle (command, publish, check) is cycle()."""

from __future__ import annotations

import numpy as np

from rv12l_dynamics import paper
from rv12l_dynamics.pipeline import TorquePipeline
from rv12l_dynamics.planning import plan_seam
from rv12l_dynamics.trajectory import JointTrajectoryData


def test_command_then_check_is_cycle_on_a_seam_that_jumps(robot):
    """The node puts the effort command out between command() and check(); the torques and
    the events must be those of cycle(), cycle for cycle."""
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     q_start_deg=paper.SEAM_Q0_JUMP_DEG, with_torques=False)
    traj = JointTrajectoryData(robot.joint_names, 10.0, seam.t_s - seam.t_s[0], seam.q, seam.qd, seam.qdd)
    whole, split = TorquePipeline(robot), TorquePipeline(robot)
    for p in (whole, split):
        p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), 9.9, 9.9)
        assert p.trajectory(traj, 9.9) is None
    kinds = []
    for k, now_s in enumerate(np.arange(10.0, 10.0 + seam.t_s[-1] - seam.t_s[0], 0.002)):
        if k % 5 == 0:  # fresh joint_states every 10 ms
            for p in (whole, split):
                p.joint_state(robot.joint_names, seam.q[0], np.zeros(6), now_s, now_s)
        a = whole.cycle(now_s)
        b = split.command(now_s)
        assert b.publish and b.unchecked and not b.events
        seen = split.detector._count
        np.testing.assert_array_equal(a.tau_nm, b.tau_nm)
        events = split.check(b, now_s)
        assert split.detector._count == seen + 1 and not b.unchecked
        assert split.check(b, now_s) is b.events and split.detector._count == seen + 1  # once only
        assert [(e.kind, e.joint, e.cause) for e in events] == [(e.kind, e.joint, e.cause) for e in a.events]
        kinds += [e.kind.value for e in events]
    assert 'branch_flip' in kinds or 'position_jump' in kinds or 'velocity' in kinds, kinds


def test_gravity_hold_is_not_checked(robot):
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, np.zeros(6), np.zeros(6), 1.0, 1.0)
    r = p.command(5.0)  # joint_states 4 s old: stale
    assert r.source == 'gravity_hold' and r.publish and not r.unchecked
    assert p.check(r, 5.0) == [] and p.detector._count == 0


def test_a_trajectory_before_the_first_joint_state_starts_from_that_state(robot, dyn):
    """It waits for the state (not sampled from zeros), then runs from it: the first cycles
    command the torques of the measured pose, moving towards the goal."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    goal = q0 + 0.2
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([2.0]), goal[None, :], None, None)
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 1.0) is None and p.trajectories_accepted == 0
    assert not p.cycle(1.002).publish  # no state: nothing commanded
    p.joint_state(robot.joint_names, q0, np.zeros(6), 1.004, 1.004)
    assert p.trajectories_accepted == 1 and p.pending_trajectory is None
    r = p.cycle(1.006)
    assert r.source == 'trajectory'
    np.testing.assert_allclose(r.q_rad, q0, atol=1e-3)  # 6 ms into a 2 s move from q0
    np.testing.assert_allclose(r.tau_nm, dyn.torque(r.q_rad, r.qd_rad_s, r.qdd_rad_s2), atol=1e-9)
    assert abs(r.tau_nm[1] - dyn.gravity(q0)[1]) < 5.0  # the pose's gravity, not that of q = 0
    late = p.cycle(3.5)  # after the end: the goal is held
    np.testing.assert_allclose(late.q_rad if late.source == 'trajectory' else goal, goal, atol=1e-9)


def test_a_bad_trajectory_before_the_first_joint_state_is_refused_at_once(robot):
    traj = JointTrajectoryData(('a', 'b'), 0.0, np.array([1.0]), np.zeros((1, 2)), None, None)
    p = TorquePipeline(robot)
    reason = p.trajectory(traj, 1.0)
    assert reason and 'rejected' in reason and p.pending_trajectory is None and p.trajectories_rejected == 1


def test_the_freshness_reason_follows_the_cause(robot):
    """Stale first for want of any state, then by stamps that lag, then by a stall: the
    freshness fault says which, each time the cause changes."""
    p = TorquePipeline(robot)
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    p.cycle(1.0)
    assert p.faults['freshness'].reason == 'no joint_states received yet'
    for k in range(10):  # they come every 2 ms, stamped 0.15 s behind
        now = 1.002 + 0.002 * k
        p.joint_state(robot.joint_names, q, np.zeros(6), now - 0.15, now)
        r = p.cycle(now + 0.001)
    assert r.source == 'gravity_hold' and p.stale_cause == 'stamps'
    assert 'stale by their stamps' in p.faults['freshness'].reason
    assert 'stale by their stamps' in [s for s in p.statuses('n', now) if 'freshness' in s.name][0].message
    p.joint_state(robot.joint_names, q, np.zeros(6), 1.03, 1.03)  # a good one: fresh again
    assert p.cycle(1.031).source == 'measured' and 'freshness' not in p.faults and p.stale_cause is None
    p.cycle(1.5)  # then nothing for 0.47 s
    assert p.stale_cause == 'arrival' and 'the last one came 0.470 s ago' in p.faults['freshness'].reason


def test_joint_states_that_stop_are_not_blamed_on_the_clocks(robot):
    """Stamped 0.3 ms before they come, then none: the stamp age crosses the timeout a moment
    before the arrival age; the cause is still that they stopped."""
    p = TorquePipeline(robot)
    q = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    for k in range(250):
        now = 1.0 + 0.002 * k
        p.joint_state(robot.joint_names, q, np.zeros(6), now - 0.0003, now)
        p.cycle(now + 0.001)
    last = 1.0 + 0.002 * 249
    for k in range(1, 200):  # cycles every 1 ms after the last message
        p.cycle(last + 0.001 * k)
        if p.stale:
            assert p.stale_cause == 'arrival', (k, p.faults['freshness'].reason)
    assert 'the last one came' in p.faults['freshness'].reason


def test_a_trajectory_refused_when_the_first_state_comes_is_reported(robot):
    """validate() cannot see the start state: a spline from an absurd measured velocity
    overflows only then. The refusal is counted and left for the caller to report."""
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([0.5, 1.0]),
                               np.zeros((2, 6)) + 0.1, np.zeros((2, 6)), None)
    p = TorquePipeline(robot)
    assert p.trajectory(traj, 1.0) is None
    p.joint_state(robot.joint_names, np.zeros(6), np.full(6, 1.7e308), 1.001, 1.001)
    assert p.refused_on_activation and 'rejected' in p.refused_on_activation
    assert p.trajectories_rejected == 1 and p.trajectories_accepted == 0 and 'joint_trajectory' in p.faults


def test_a_trajectory_prepared_apart_changes_nothing_until_installed(robot):
    """The node prepares a trajectory in another thread: prepare_trajectory() leaves the
    pipeline as it was (the cycles go on with the old trajectory), install_trajectory() makes
    it active, and the result is what trajectory() gives at the request time."""
    q0 = np.array([0.5, 1.0, 0.3, 0.2, 0.6, 0.1])
    old = JointTrajectoryData(robot.joint_names, 0.0, np.array([5.0]), (q0 + 0.3)[None, :], None, None)
    new = JointTrajectoryData(robot.joint_names, 0.0, np.array([1.0, 2.0]), np.vstack([q0 - 0.2, q0 - 0.1]), None, None)
    apart, direct = TorquePipeline(robot), TorquePipeline(robot)
    for p in (apart, direct):
        p.joint_state(robot.joint_names, q0, np.zeros(6), 1.0, 1.0)
        assert p.trajectory(old, 1.0) is None
        p.cycle(1.5)
    request = apart.trajectory_request(1.5)
    prepared = apart.prepare_trajectory(request, new)
    assert prepared.reason is None and apart.trajectories_accepted == 1
    before = direct.cycle(1.502)
    np.testing.assert_array_equal(apart.cycle(1.502).tau_nm, before.tau_nm)  # still the old one
    assert apart.install_trajectory(prepared, 1.504) is None and apart.trajectories_accepted == 2
    assert direct.trajectory(new, 1.5) is None
    for t in (1.506, 2.0, 3.0, 4.0):
        np.testing.assert_array_equal(apart.cycle(t).tau_nm, direct.cycle(t).tau_nm)


def test_a_prepared_trajectory_whose_base_was_dropped_is_refused_with_the_reason(robot):
    q0 = np.zeros(6)
    traj = JointTrajectoryData(robot.joint_names, 0.0, np.array([1.0]), (q0 + 0.1)[None, :], None, None)
    p = TorquePipeline(robot)
    p.joint_state(robot.joint_names, q0, np.zeros(6), 10.0, 10.0)
    assert p.trajectory(traj, 10.0) is None
    prepared = p.prepare_trajectory(p.trajectory_request(10.1), traj)
    p.cycle(5.0)  # the clock jumped back: the trajectory in force is dropped
    reason = p.install_trajectory(prepared, 5.002)
    assert reason and 'changed while this one was prepared' in reason and p.trajectories_rejected == 1


def test_undecodable_inputs_are_counted_per_topic(robot):
    p = TorquePipeline(robot)
    for topic in ('joint_states', 'joint_trajectory', 'tool_wrench', 'tool_wrench'):
        assert p.input_rejected(topic, 'cannot decode (truncated)', 1.0).endswith('rejected: cannot decode (truncated)')
    assert p.undecoded == {'joint_states': 1, 'joint_trajectory': 1, 'tool_wrench': 2}
    assert p.trajectories_rejected == 1 and p.rejected['joint_states'] == 1
    status = next(s for s in p.statuses('n', 1.0) if s.name == 'n: input validation')
    assert ('tool_wrench_undecoded', '2') in status.values and 'cannot decode (truncated)' in status.message
