"""Seam planning: joint and Cartesian motions, jump recording, the paper's example 3.3.2."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.robot.ik import UnreachableError
from rv12l_dynamics.robot.kinematics import Kinematics
from rv12l_dynamics.planning.planner import (PlanningError, StartConfigurationError, plan_cartesian, plan_joint,
                                     plan_seam, write_bag)
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg
from rv12l_dynamics.paper import SEAM_END as END, SEAM_Q0_JUMP_DEG as PAPER_Q1_DEG, SEAM_Q0_SMOOTH_DEG as PAPER_Q2_DEG, SEAM_START as START  # noqa: E501



@pytest.fixture(scope='module')
def seam_smooth(robot):
    return plan_seam(robot, *START, *END, 5.0, 0.01, q_start_deg=PAPER_Q2_DEG)


@pytest.fixture(scope='module')
def seam_jump(robot):
    return plan_seam(robot, *START, *END, 5.0, 0.01, q_start_deg=PAPER_Q1_DEG)


def test_paper_second_vector_is_smooth(seam_smooth):
    tr = seam_smooth
    assert tr.solver == 'opw'
    assert tr.q.shape == (501, 6) and tr.t_s[-1] == 5.0
    assert tr.events == []
    assert set(tr.branches) == {'front/down/noflip'}
    assert np.max(np.abs(np.diff(tr.q, axis=0))) < math.radians(1.0)


def test_paper_first_vector_jumps_at_joint_1_limit(seam_jump):
    """In this model the (-130.02, ...) start runs joint 1 into its -179.5 deg limit at
    t = 2.35 s; the path has to switch from the back to the front shoulder branch."""
    tr = seam_jump
    assert tr.branches[0] == 'back/up/flip'
    assert len(tr.jumps) == 1
    ev = tr.jumps[0]
    assert ev.cause == 'joint_limit' and 'joint_1' in ev.detail
    assert 'would need -179.7 deg, 0.22 deg past its limit' in ev.detail, ev.detail
    assert ev.time_s == pytest.approx(2.35)
    assert ev.branch_before == 'back/up/flip' and ev.branch_after == 'front/down/flip'
    assert math.degrees(ev.jump_rad[0]) == pytest.approx(179.4, abs=0.3)
    assert np.all(np.abs(np.degrees(ev.jump_rad[[1, 3, 4, 5]])) > 15)
    # Never smoothed away: the jump is in q itself.
    assert np.allclose(tr.q[ev.index] - tr.q[ev.index - 1], ev.jump_rad)
    # Before the jump it is on the back branch and joint 1 is close to its lower limit.
    assert math.degrees(tr.q[ev.index - 1, 0]) < -179.0


def _fd_check(tr, skip=()):
    dt = np.diff(tr.t_s)
    bad = set()
    for k in skip:
        bad.update({k - 1, k, k + 1})
    mid = np.array([k for k in range(1, len(tr.t_s) - 1) if k not in bad])
    qd_fd = (tr.q[mid + 1] - tr.q[mid - 1]) / (dt[mid] + dt[mid - 1])[:, None]
    qdd_fd = (tr.q[mid + 1] - 2 * tr.q[mid] + tr.q[mid - 1]) / (dt[mid] ** 2)[:, None]
    assert np.max(np.abs(qd_fd - tr.qd[mid])) < 2e-3
    assert np.max(np.abs(qdd_fd - tr.qdd[mid])) < 2e-2


def test_cartesian_rates_match_finite_differences(seam_smooth, seam_jump):
    _fd_check(seam_smooth)
    _fd_check(seam_jump, skip=[e.index for e in seam_jump.events])


def test_cartesian_path_is_straight_and_slerped(robot, seam_smooth):
    kin = Kinematics(robot)
    p0, p1 = np.array(START[0]), np.array(END[0])
    r0 = pose_from_xyz_aot_deg(*START)[:3, :3]
    r1 = pose_from_xyz_aot_deg(*END)[:3, :3]
    w = pin.log3(r0.T @ r1)
    for k in (0, 100, 250, 400, 500):
        p, r = kin.fk_pr(seam_smooth.q[k])
        s = float(np.dot(p - p0, p1 - p0) / np.dot(p1 - p0, p1 - p0))
        assert np.allclose(p, p0 + s * (p1 - p0), atol=1e-9)
        assert np.allclose(pin.log3(r0.T @ r), s * w, atol=1e-7)
    assert np.allclose(seam_smooth.qd[[0, -1]], 0, atol=1e-12)


def test_torques_along_the_seam(seam_smooth):
    assert seam_smooth.tau.shape == (501, 6) and np.all(np.isfinite(seam_smooth.tau))


def test_joint_motion(robot):
    q0, q1 = np.zeros(6) + 0.1, np.array([0.5, 0.3, -0.2, 1.0, 0.4, -1.0])
    tr = plan_joint(robot, q0, q1, 2.0, 0.01, via=[np.array([0.3, 0.2, 0.1, 0.5, 0.2, 0.0])])
    assert np.allclose(tr.q[0], q0) and np.allclose(tr.q[-1], q1)
    assert np.allclose(tr.q[100], [0.3, 0.2, 0.1, 0.5, 0.2, 0.0])
    _fd_check(tr, skip=[100])  # the jerk is discontinuous at a via knot


def test_via_poses(robot):
    via = [pose_from_xyz_aot_deg((0.6, 0.0, 1.6), (25, 20, 55))]
    tr = plan_cartesian(robot, pose_from_xyz_aot_deg(*START), pose_from_xyz_aot_deg(*END), 4.0, 0.01,
                        q_start=np.radians(PAPER_Q2_DEG), via=via)
    kin = Kinematics(robot)
    assert np.allclose(kin.fk(tr.q[200]), via[0], atol=1e-9)
    assert np.allclose(tr.qd[200], 0, atol=1e-9)
    _fd_check(tr, skip=[e.index for e in tr.events])


@pytest.mark.parametrize(('duration', 'dt'), [(0.0, 0.01), (-1.0, 0.01), (5.0, 0.0), (5.0, -0.1),
                                               (1.0, 2.0), (float('nan'), 0.1)])
def test_bad_times(robot, duration, dt):
    with pytest.raises(PlanningError) as info:
        plan_seam(robot, *START, *END, duration, dt)
    assert isinstance(info.value, Rv12lError)


def test_start_not_a_solution(robot):
    with pytest.raises(StartConfigurationError, match='not a solution of the start pose'):
        plan_seam(robot, *START, *END, 5.0, 0.01, q_start_deg=(0, 10, 20, 30, 40, 50))


def test_unreachable_end(robot):
    with pytest.raises(UnreachableError, match='leaves the workspace'):
        plan_seam(robot, *START, (2.5, 0, 1.0), (0, 0, 0), 2.0, 0.02, q_start_deg=PAPER_Q2_DEG,
                  with_torques=False)


def test_unreachable_start(robot):
    with pytest.raises(UnreachableError):
        plan_seam(robot, (3, 0, 1), (0, 0, 0), *END, 2.0, 0.02)


def test_bag_round_trip(tmp_path, seam_smooth):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out = write_bag(seam_smooth, tmp_path / 'seam')
    assert out.is_dir() and not list(tmp_path.glob('.seam.partial-*'))
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        msgs = [(c, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    # The topic as replay and torque_node expect it under the default namespace (it was
    # 'joint_trajectory', which replay refused: issue 14.1), and the robot's ideal tracking.
    (conn, _, msg), = [m for m in msgs if m[0].topic == '/joint_trajectory']
    assert conn.msgtype == 'trajectory_msgs/msg/JointTrajectory'
    states = [(t, m) for c, t, m in msgs if c.topic == '/joint_states']
    assert {c.topic for c, _, _ in msgs} == {'/joint_trajectory', '/joint_states'}
    period_ns = np.diff([t for t, _ in states])
    assert np.all(np.abs(period_ns - 2_000_000) <= 1)  # 500 Hz (PLAN_STATE_RATE_HZ)
    assert (states[-1][0] - states[0][0]) * 1e-9 > 5.0 + 0.2  # the seam, after its 0.2 s start delay
    assert list(msg.joint_names) == list(seam_smooth.joint_names)
    assert len(msg.points) == 501
    last = msg.points[-1]
    assert (last.time_from_start.sec, last.time_from_start.nanosec) == (5, 0)
    assert np.allclose(msg.points[250].positions, seam_smooth.q[250])
    assert np.allclose(msg.points[250].velocities, seam_smooth.qd[250])
    assert np.allclose(msg.points[250].accelerations, seam_smooth.qdd[250])


def test_bag_failure_leaves_nothing(tmp_path, seam_smooth, monkeypatch):
    from rv12l_dynamics.bags.outputs import WriteFailed

    def boom(*a, **k):
        raise OSError('disk full')

    from rv12l_dynamics.bags.writer import BagWriter

    # (the one bag writer's write of the rows, whichever way it writes them: fast or Writer.write)
    monkeypatch.setattr(BagWriter, 'write_rows', boom)
    with pytest.raises(WriteFailed, match='disk full'):
        write_bag(seam_smooth, tmp_path / 'seam')
    assert list(tmp_path.iterdir()) == []


def test_bag_refuses_existing_path(tmp_path, seam_smooth):
    from rv12l_dynamics.bags.outputs import OutputError

    (tmp_path / 'seam').mkdir()
    with pytest.raises(OutputError, match='already exists'):
        write_bag(seam_smooth, tmp_path / 'seam')


def test_plan_seam_runs_the_shared_detector(seam_smooth, seam_jump):
    assert seam_smooth.detections == []
    kinds = {e.kind.value for e in seam_jump.detections}
    assert {'branch_flip', 'torque_step'} <= kinds
    d = seam_jump.as_dict(samples=False)
    assert {'kind', 'joint', 'time_s', 'severity'} <= set(d['detections'][0])


def _node_steps(robot, traj) -> list[tuple[int, str]]:
    """The steps the node flags in a plan sent to it as a trajectory (its points the plan's
    samples): (point, kind) of its preview's step events, as the node classifies them on receipt."""
    from rv12l_dynamics.engine.pipeline import PipelineConfig, TorquePipeline
    from rv12l_dynamics.engine.trajectory import JointTrajectoryData

    p = TorquePipeline(robot, PipelineConfig(trajectory_velocity_margin=1e3))  # a fast plan is still previewed
    p.joint_state(robot.joint_names, traj.q[0], np.zeros(6), 10.0, 10.0)
    data = JointTrajectoryData(robot.joint_names, 0.0, traj.t_s - traj.t_s[0], traj.q, traj.qd, traj.qdd)
    prepared = p.prepare_trajectory(p.trajectory_request(10.0), data)
    assert prepared.reason is None, prepared.reason
    return [(e.point, e.kind.value) for e in prepared.preview.events if e.point is not None]


@pytest.mark.parametrize('q0_deg, duration_s', [(PAPER_Q2_DEG, 5.0), (PAPER_Q1_DEG, 5.0), (PAPER_Q2_DEG, 1.0)],
                         ids=['clean', 'branch-flip', 'too-fast'])
def test_the_planner_flags_a_step_where_the_node_does(robot, q0_deg, duration_s):
    """One definition of a jump: the planner's jumps are the steps the node's detector flags
    when the plan comes to it as a trajectory, at the same samples and of the same kind. The
    1 s seam moves joints beyond 1.5 x their speed limit between samples: the planner's own
    Taylor rule (0.035 rad from the prediction) called it smooth; the node flags 23 steps."""
    tr = plan_seam(robot, *START, *END, duration_s, 0.01, q_start_deg=q0_deg, with_torques=False, detect=False)
    node = _node_steps(robot, tr)
    assert [(j.index, j.kind) for j in tr.jumps] == node
    assert bool(node) == (duration_s == 1.0 or q0_deg is PAPER_Q1_DEG)


def test_a_step_coarser_than_the_jump_detector_can_judge_is_refused(robot):
    """--duration 1.3 --dt 0.5 reported 3 jumps "near a singularity": beyond 0.0667 s the
    detector's absolute position_jump_rad (0.1 s at the speed limit) caps the step, and a joint
    at 20 % of its speed limit read as a jump. Refused in one line; up to that step, judged."""
    from rv12l_dynamics.engine.jumps import JumpDetector, JumpThresholds

    assert JumpDetector(robot).coarsest_step_s == pytest.approx(0.1 / 1.5)
    with pytest.raises(PlanningError, match=r'^time step dt 0.5 s is coarser than the jump detector can judge '
                                            r'\(0.06667 s: .*take dt at most 0.06667 s$'):
        plan_seam(robot, *START, *END, 1.3, 0.5, q_start_deg=PAPER_Q2_DEG)
    assert plan_seam(robot, *START, *END, 5.0, 0.06, q_start_deg=PAPER_Q2_DEG, with_torques=False).jumps == []
    # Thresholds that judge coarser steps (a params file's jumps.*) let them through.
    wide = JumpThresholds.for_robot(robot).replace(position_jump_rad=20.0)
    assert JumpDetector(robot, wide).coarsest_step_s > 0.5
    plan_seam(robot, *START, *END, 5.0, 0.5, q_start_deg=PAPER_Q2_DEG, with_torques=False, thresholds=wide)


def test_a_planned_air_move_s_detector_events_are_what_the_replay_of_its_bag_finds(robot, dyn, tmp_path):
    """Review: `rv12l program config/program_ten_seams.yaml` warned of 5 WARNs (a branch_flip at
    1.87 s in the air move from home to seam_01 among them); the replay of its bag found 3. This
    is that air move alone (home_deg to seam_01's chosen start, 4.26 s): joint_3 passes through
    the stretched arm and the elbow label changes, continuously. The planner's detector, fed the
    planner's labels, and the node replaying the bag report the same events."""
    from rv12l_dynamics.bags.replay import replay_bag

    q_home = np.radians([0.0, 60.0, 60.0, 0.0, 60.0, 0.0])
    q_seam = np.radians([47.22, 41.67, -96.18, -2.94, 88.54, -172.23])
    traj = plan_joint(robot, q_home, q_seam, 4.26, 0.01)
    assert traj.branches[0] != traj.branches[-1]  # front/down -> front/up: the case at hand
    traj.tau = dyn.torque_batch(traj.q, traj.qd, traj.qdd)
    planned = traj.detect(robot)
    summary = replay_bag(write_bag(traj, tmp_path / 'air_move'))
    replayed = summary.events
    assert [(e.kind, e.joint, e.severity) for e in planned] == \
        [(e.kind, e.joint, e.severity) for e in replayed], summary.format()
    assert planned, 'the pass through the elbow singularity is reported (as a singularity)'
    # Same time within two planner samples: the node samples the trajectory's spline at its
    # own rate, the planner has its points every 10 ms.
    for p, r in zip(planned, replayed):
        assert abs(p.t_s - r.t_from_start_s) <= 0.02, (p, r)
