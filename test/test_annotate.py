"""The trajectory annotated for joint_trajectory_controller (engine.annotate), as pure logic."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rv12l_dynamics import paper
from rv12l_dynamics.engine.annotate import annotate, dense_times_ns
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler, validate
from rv12l_dynamics.planning.planner import plan_joint, plan_seam
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.payload import Payload

START_S = 1_765_432_100.0
"""An epoch-like start (s): the node's times are of this size."""


def _seam(robot):
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     with_torques=False, detect=False)
    traj = JointTrajectoryData(robot.joint_names, START_S, seam.t_s, seam.q, seam.qd, seam.qdd)
    return validate(traj, robot.joint_names, START_S)


def _joint_move(robot, dt_s=0.1):
    move = plan_joint(robot, np.radians([10, 30, 20, -15, 40, 5]), np.radians([60, -10, 45, 40, -20, 90]), 2.0, dt_s)
    # Cubic (no accelerations given) and starting 0.25 s after the stamp: the general case.
    traj = JointTrajectoryData(robot.joint_names, START_S, move.t_s + 0.25, move.q, move.qd)
    return validate(traj, robot.joint_names, START_S)


def test_the_annotated_efforts_are_the_rnea_of_its_points_with_the_payload(robot):
    """Each point's effort is Pinocchio's RNEA of that point's q, qd, qdd for the robot with its
    torch (computed here with pin.rnea on the model, not through the node's helpers)."""
    heavy = robot.with_payload(Payload(mass_kg=25.0, com_m=(0.02, 0.0, 0.15), inertia_kgm2=(0.2, 0.2, 0.1)))
    for checked in (_seam(heavy), _joint_move(heavy)):
        ann = annotate(InverseDynamics(heavy), checked, 100.0, received_stamp_s=0.0)
        model = heavy.pin_model
        data = model.createData()
        expected = np.array([pin.rnea(model, data, q, qd, qdd) for q, qd, qdd in
                             zip(ann.positions, ann.velocities, ann.accelerations)])
        np.testing.assert_allclose(ann.effort, expected, rtol=1e-12, atol=1e-9)
        # (the torch is in it: without it the efforts differ by far more than the tolerance)
        bare = annotate(InverseDynamics(robot.with_payload(Payload(mass_kg=0.0))), checked, 100.0,
                        received_stamp_s=0.0)
        assert np.max(np.abs(bare.effort - ann.effort)) > 10.0
        assert ann.clamped_points == 0 and ann.start_time_s == 0.0


def test_the_points_are_the_nodes_samples_at_the_rate_with_every_received_point(robot, dyn):
    checked = _joint_move(robot)
    ann = annotate(dyn, checked, 100.0, received_stamp_s=START_S)
    t_s = ann.time_from_start_ns * 1e-9
    steps = np.diff(ann.time_from_start_ns)
    assert steps.min() > 0 and steps.max() <= 10_000_000 + 1  # 100 Hz, ns rounding
    assert len(t_s) == 201  # 2 s at 100 Hz, the received 10 Hz points among them
    given = np.searchsorted(ann.time_from_start_ns, np.round(checked.time_from_start_s * 1e9).astype(np.int64))
    np.testing.assert_array_equal(ann.time_from_start_ns[given], np.round(checked.time_from_start_s * 1e9))
    np.testing.assert_allclose(ann.positions[given], checked.positions, atol=1e-12)
    np.testing.assert_allclose(ann.velocities[given[:-1]], checked.velocities[:-1], atol=1e-12)
    # What the node's cycle samples there (started from point 0's state, as the trajectory
    # passes through it): q, qd and qdd, velocities and accelerations kept.
    sampler = TrajectorySampler(robot.joint_names)
    sampler.set(checked, START_S, (checked.positions[0], checked.velocities[0], None))
    q, qd, qdd = sampler.sample_many(START_S + t_s)
    np.testing.assert_allclose(ann.positions, q, atol=1e-9)
    np.testing.assert_allclose(ann.velocities, qd, atol=1e-6)
    np.testing.assert_allclose(ann.accelerations, qdd, atol=1e-4)
    assert np.any(np.abs(ann.accelerations) > 0.1)
    # JTC holds the last point: at rest there.
    assert not ann.velocities[-1].any() and not ann.accelerations[-1].any()


def test_a_long_trajectory_is_annotated_at_a_lower_rate_within_the_cap(robot, dyn):
    checked = _joint_move(robot, dt_s=0.01)
    ann = annotate(dyn, checked, 1000.0, received_stamp_s=0.0, max_points=1000)
    # 201 received points over 2 s: 799 more fit, at 399.5 Hz (less those too near a received one)
    assert 700 < len(ann.time_from_start_ns) <= 1000 and ann.rate_hz == 399.5
    assert np.diff(ann.time_from_start_ns).min() >= 1e9 / 399.5 / 2 - 1
    only_given = annotate(dyn, checked, 1000.0, received_stamp_s=0.0, max_points=len(checked.time_from_start_s))
    assert only_given.rate_hz == 0.0 and len(only_given.time_from_start_ns) == len(checked.time_from_start_s)
    times, rate = dense_times_ns(np.array([0.0]), 100.0)
    assert times.tolist() == [0] and rate == 0.0


def test_efforts_are_clamped_as_the_node_clamps_and_ordered_as_its_joints(robot, dyn):
    checked = _seam(robot)
    free = annotate(dyn, checked, 100.0, received_stamp_s=0.0)
    limits = np.abs(free.effort).max(axis=0) * 0.8
    ann = annotate(dyn, checked, 100.0, received_stamp_s=0.0, effort_limits_nm=limits)
    assert ann.clamped_points > 0
    np.testing.assert_array_equal(ann.effort, np.clip(free.effort, -limits, limits))
    order = ['joint_6', 'joint_1', 'joint_5', 'joint_2', 'joint_4', 'joint_3']
    shuffled = annotate(dyn, checked, 100.0, received_stamp_s=0.0, joints=order)
    idx = [robot.joint_names.index(j) for j in order]
    assert shuffled.joint_names == tuple(order)
    np.testing.assert_array_equal(shuffled.effort, free.effort[:, idx])
    np.testing.assert_array_equal(shuffled.positions, free.positions[:, idx])


def test_a_long_annotation_pauses_between_chunks_and_can_give_up(robot, dyn):
    """between_chunks runs every CHUNK_POINTS points (the node prepares waiting trajectories
    there); True from it gives the annotation up; the chunks change no number."""
    from rv12l_dynamics.engine.annotate import CHUNK_POINTS

    checked = _joint_move(robot, dt_s=0.01)
    calls = []
    whole = annotate(dyn, checked, 1000.0, received_stamp_s=0.0, between_chunks=lambda: calls.append(1) and False)
    n = len(whole.time_from_start_ns)
    assert n > CHUNK_POINTS and len(calls) == -(-n // CHUNK_POINTS)
    assert annotate(dyn, checked, 1000.0, received_stamp_s=0.0, between_chunks=lambda: True) is None
    one = annotate(dyn, checked, 1000.0, received_stamp_s=0.0)
    np.testing.assert_array_equal(one.effort, whole.effort)
    sampler = TrajectorySampler(robot.joint_names)
    sampler.set(checked, START_S + checked.time_from_start_s[0], (checked.positions[0], checked.velocities[0], None))
    q, _, _ = sampler.sample_many(START_S + whole.time_from_start_ns * 1e-9)
    np.testing.assert_allclose(whole.positions, q, atol=1e-9)


def test_dense_times_merge_the_given_and_added_times_as_a_sorted_union():
    # (Merged at insertion points, not sorted again: strictly increasing, every given time once,
    # even two that round to the same ns, the added ones inside and half a step off the given.)
    rng = np.random.default_rng(7)
    for n, rate_hz, cap in ((20, 100.0, 50), (200, 100.0, 10_000), (5000, 1000.0, 8000), (300, 1e4, 3000)):
        tfs = np.cumsum(rng.uniform(1e-4, 0.05, n))
        tfs[n // 2] = tfs[n // 2 - 1] + 2e-10  # rounds to the previous point's ns
        times, rate = dense_times_ns(tfs, rate_hz, cap)
        given = np.round(tfs * 1e9).astype(np.int64)
        assert rate > 0 and np.all(np.diff(times) > 0) and len(times) <= cap
        assert np.isin(given, times).all()
        added = np.setdiff1d(times, given)
        assert len(added) > 0 and added.min() > given[0] and added.max() < given[-1]
        after = np.searchsorted(given, added)
        assert np.minimum(given[after] - added, added - given[after - 1]).min() >= 1e9 / rate / 2
