"""The fastest timing of a seam (planning.retime, `rv12l plan --retime`): the paper's 3.3.2 seam.

Every check of a limit recomputes the quantity here from the returned samples (the package's
InverseDynamics and Kinematics), rather than trusting what retime reports or what toppra found.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from rv12l_dynamics.engine.jumps import JumpThresholds
from rv12l_dynamics.paper import SEAM_END, SEAM_Q0_JUMP_DEG, SEAM_Q0_SMOOTH_DEG, SEAM_START
from rv12l_dynamics.planning.retime import RetimeError, retime
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.kinematics import Kinematics
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.payload import Payload
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg

RV12L = [sys.executable, '-m', 'rv12l_dynamics.cli']
SEAM_POSES = ['--start', *map(str, [*SEAM_START[0], *SEAM_START[1]]), '--end', *map(str, [*SEAM_END[0], *SEAM_END[1]])]
SMOOTH_START = ['--initial', *(f'{v:g}' for v in SEAM_Q0_SMOOTH_DEG)]
WRENCH_N_NM = (0.0, 0.0, -150.0, 0.0, 0.0, 0.0)  # a torch pressed on the seam, base axes
SEAM_LENGTH_M = float(np.linalg.norm(np.subtract(SEAM_END[0], SEAM_START[0])))


@pytest.fixture(scope='module')
def robot():
    return RobotModel.default()


@pytest.fixture(scope='module')
def poses():
    return [pose_from_xyz_aot_deg(*SEAM_START), pose_from_xyz_aot_deg(*SEAM_END)]


@pytest.fixture(scope='module')
def fastest(robot, poses):
    return retime(robot, poses, 0.01, q_start=np.radians(SEAM_Q0_SMOOTH_DEG))


@pytest.fixture(scope='module')
def welded(robot, poses):
    return retime(robot, poses, 0.005, q_start=np.radians(SEAM_Q0_SMOOTH_DEG), wrench=WRENCH_N_NM,
                  wrench_frame='base', seam_speed_m_s=0.5)


def _recomputed_shares(robot, traj, wrench=None, frame='tool', alim=None):
    dyn = InverseDynamics(robot)
    tau = np.array([dyn.torque(q, qd, qdd, wrench, frame) for q, qd, qdd in zip(traj.q, traj.qd, traj.qdd)])
    lim = robot.limits
    shares = {'torque': np.abs(tau).max(axis=0) / lim.effort_nm,
              'speed': np.abs(traj.qd).max(axis=0) / lim.velocity_rad_s}
    if alim is not None:
        shares['accel'] = np.abs(traj.qdd).max(axis=0) / alim
    return shares


def _detector_accel_limits(robot):
    th = JumpThresholds.for_robot(robot).acceleration_rad_s2
    return np.array([th[n] for n in robot.joint_names])


def test_paper_seam_retimed_within_every_limit(robot, fastest):
    traj = fastest.trajectory
    # The paper gives the seam 5 s; the drives can do it in about a second.
    assert 0.5 < fastest.duration_s < 5.0
    shares = _recomputed_shares(robot, traj, alim=_detector_accel_limits(robot))
    for kind, share in shares.items():
        assert np.all(share <= 1.0 + 1e-6), (kind, share)
        assert np.allclose(share, getattr(fastest, f'{kind}_share'))
    # Time-optimal: some limit is reached (otherwise the seam could go faster).
    assert max(float(np.max(s)) for s in shares.values()) > 0.98
    # Rest to rest, and still the planner's path: a straight line at every sample.
    assert np.allclose(traj.qd[[0, -1]], 0.0, atol=1e-9)
    kin = Kinematics(robot)
    p0, p1 = np.array(SEAM_START[0]), np.array(SEAM_END[0])
    for q in traj.q[:: max(1, len(traj.q) // 10)]:
        p, _ = kin.fk_pr(q)
        s = float(np.dot(p - p0, p1 - p0) / np.dot(p1 - p0, p1 - p0))
        assert -1e-9 <= s <= 1 + 1e-9 and np.allclose(p, p0 + s * (p1 - p0), atol=1e-7)
    assert not traj.jumps


def test_welding_speed_cap_and_wrench(robot, welded, fastest):
    traj = welded.trajectory
    kin = Kinematics(robot)
    speed = np.array([np.linalg.norm(kin.jacobian(q)[:3] @ qd) for q, qd in zip(traj.q, traj.qd)])
    assert speed.max() <= 0.5 + 1e-6 and speed.max() > 0.49
    # Most of the seam at the welding speed: a little longer than its length at that speed.
    assert SEAM_LENGTH_M / 0.5 < welded.duration_s < SEAM_LENGTH_M / 0.5 + 0.5
    assert welded.duration_s > fastest.duration_s
    shares = _recomputed_shares(robot, traj, WRENCH_N_NM, 'base', _detector_accel_limits(robot))
    for kind, share in shares.items():
        assert np.all(share <= 1.0 + 1e-6), (kind, share)
    # The wrench is in the torques that were checked.
    dyn = InverseDynamics(robot)
    k = len(traj.q) // 2
    assert not np.allclose(traj.tau[k], dyn.torque(traj.q[k], traj.qd[k], traj.qdd[k]))


def test_via_pose_is_a_stop(robot, poses):
    via = pose_from_xyz_aot_deg((0.4, -0.1, 1.8), (25.0, 10.0, 55.0))
    r = retime(robot, [poses[0], via, poses[1]], 0.01, q_start=np.radians(SEAM_Q0_SMOOTH_DEG),
               accel_limit_rad_s2=np.radians(300.0))
    assert len(r.segment_durations_s) == 2 and math.isclose(r.segment_durations_s.sum(), r.duration_s)
    traj = r.trajectory
    k = int(np.argmin(np.abs(traj.t_s - r.segment_durations_s[0])))
    assert np.allclose(traj.qd[k], 0.0, atol=0.05)
    shares = _recomputed_shares(robot, traj, alim=np.full(6, np.radians(300.0)))
    assert all(np.all(s <= 1.0 + 1e-6) for s in shares.values())


def test_a_cap_the_drives_cannot_hold(robot, poses):
    with pytest.raises(RetimeError, match=r'--seam-speed 3 m/s cannot be held: .* speed limit of joint_3'):
        retime(robot, poses, 0.01, q_start=np.radians(SEAM_Q0_SMOOTH_DEG), seam_speed_m_s=3.0)


def test_a_path_that_jumps_is_refused(robot, poses):
    with pytest.raises(RetimeError, match='the path jumps at .*choose another start'):
        retime(robot, poses, 0.01, q_start=np.radians(SEAM_Q0_JUMP_DEG))


def test_a_drive_too_weak_to_hold_the_path_at_rest(robot, poses):
    heavy = robot.with_payload(Payload(mass_kg=400.0, com_m=(0.0, 0.0, 0.1)))
    with pytest.raises(RetimeError, match='at rest .* no timing holds it'):
        retime(heavy, poses, 0.01, q_start=np.radians(SEAM_Q0_SMOOTH_DEG))


def _cli(*args):
    return subprocess.run([*RV12L, 'plan', *SEAM_POSES, *args], capture_output=True, text=True, timeout=300)


def _bag_trajectory_duration_s(bag) -> float:
    """time_from_start (s) of the last point of the bag's one /joint_trajectory message."""
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/joint_trajectory']
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert len(msgs) == 1
    last = msgs[0].points[-1].time_from_start
    return last.sec + last.nanosec * 1e-9


def test_cli_retime_writes_the_bag_and_reports_shares(tmp_path, welded):
    bag = tmp_path / 'fast'
    out = _cli(*SMOOTH_START, '--retime', '--seam-speed', '0.5', '--dt', '0.005', '--wrench', *map(str, WRENCH_N_NM),
               '-o', str(bag), '--json')
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert math.isclose(d['duration_s'], welded.duration_s, rel_tol=1e-9)
    assert max(d['retimed']['torque_share']) <= 1.0 + 1e-6 and max(d['retimed']['speed_share']) <= 1.0 + 1e-6
    assert math.isclose(_bag_trajectory_duration_s(bag), welded.duration_s, abs_tol=1e-6)
    text = _cli(*SMOOTH_START, '--retime').stdout
    assert 'retimed seam:' in text and 'peak |torque| / limit' in text and 'peak speed / limit' in text


@pytest.mark.parametrize(('args', 'message'), [
    (('--retime', '--seam-speed', '3', *SMOOTH_START), '--seam-speed 3 m/s cannot be held'),
    (('--retime', '--seam-speed', '-1'), '--seam-speed must be a positive number'),
    (('--retime', '--duration', '5'), 'give --duration or --retime, not both'),
    (('--seam-speed', '0.5', '--duration', '5'), '--seam-speed needs --retime'),
    ((), '--duration is required'),
    (('--retime', '--advise'), '--advise --retime needs --duration'),
])
def test_cli_bad_input_gets_one_line(args, message):
    out = _cli(*args)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and 'Traceback' not in out.stderr


def test_cli_unreachable_pose_gets_one_line():
    out = subprocess.run([*RV12L, 'plan', '--start', '5', '0.4', '1.7', '30', '50', '60', '--end',
                          *SEAM_POSES[8:], '--retime'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and 'out of reach' in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_cli_advise_retime_times_every_smooth_start(tmp_path, welded):
    bag = tmp_path / 'recommended'
    out = _cli('--duration', '5', '--advise', '--retime', '--seam-speed', '0.5', '--dt', '0.005',
               '--wrench', *map(str, WRENCH_N_NM), '-o', str(bag), '--json')
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    for b in d['branches']:
        timing = b['retimed']
        if b['jumps']:
            assert timing['reason'] and 'jumps' in timing['reason'] and timing['torque_margin'] is None
        else:
            assert timing['reason'] is None and 0.0 <= timing['torque_margin'] < 1.0
            assert max(timing['torque_share']) <= 1.0 + 1e-6 and timing['peak_tool_speed_m_s'] <= 0.5 + 1e-6
    paper = next(b for b in d['branches']
                 if np.max(np.abs(np.array(b['q0_deg']) - SEAM_Q0_SMOOTH_DEG)) < 0.01)
    assert math.isclose(paper['retimed']['duration_s'], welded.duration_s, rel_tol=1e-9)
    # The bag holds the recommended start, retimed.
    recommended = d['branches'][d['recommended']]['retimed']
    assert math.isclose(_bag_trajectory_duration_s(bag), recommended['duration_s'], abs_tol=1e-6)


def test_smoothed_timing_leaves_the_jump_detector_quiet(robot, poses, fastest):
    from rv12l_dynamics.engine.jumps import JumpKind

    torque_kinds = {JumpKind.TORQUE_STEP, JumpKind.TORQUE_RATE, JumpKind.ACCELERATION}
    assert not [e for e in fastest.trajectory.detect(robot) if e.kind in torque_kinds]
    # toppra's bang-bang timing itself steps the torques where the acceleration switches.
    bang = retime(robot, poses, 0.01, q_start=np.radians(SEAM_Q0_SMOOTH_DEG), smooth_s=0.0)
    assert [e for e in bang.trajectory.detect(robot) if e.kind is JumpKind.TORQUE_STEP]
    assert bang.duration_s < fastest.duration_s <= bang.duration_s + fastest.smooth_s + 0.05


def test_the_geometric_pass_has_no_timing_to_call_a_fast_stretch_a_jump(robot):
    """The geometric pass plans s over a nominal 1 s: near the shoulder singularity joint 1
    covers its stretch there faster than 1.5 x its speed limit per unit s, which the node's
    relative jump rule would flag at that fake timing. Only the absolute position jump counts
    there; the retimed seam slows down and is checked with the full rule (no jump)."""
    poses = [pose_from_xyz_aot_deg((0.5, 0.25, 1.5), (0, 0, 0)), pose_from_xyz_aot_deg((-0.5, 0.25, 1.5), (0, 0, 0))]
    r = retime(robot, poses, 0.01)
    assert not r.trajectory.jumps and r.duration_s > 1.0


def test_a_step_retime_cannot_take_is_refused_in_one_line(robot, poses):
    """--retime --dt 1e-5 ran past 90 s on a 1.2 s seam (every sample solved again at each
    tightening); --dt 0.5 said "the retimed seam jumps ..., the path did not" (a step coarser
    than the jump detector judges). Both one line, before any timing."""
    from rv12l_dynamics.planning.retime import MIN_DT_S

    with pytest.raises(RetimeError, match=r"the retimed seam's step dt \(--dt\) must be at least 0.0005 s, got 1e-05"):
        retime(robot, poses, 1e-5, q_start=np.radians(SEAM_Q0_SMOOTH_DEG))
    fine = _cli(*SMOOTH_START, '--retime', '--dt', '1e-5')
    assert fine.returncode == 2 and fine.stderr.count('\n') == 1 and 'at least 0.0005 s' in fine.stderr, fine.stderr
    coarse = _cli(*SMOOTH_START, '--retime', '--dt', '0.5')
    assert coarse.returncode == 2 and coarse.stderr.count('\n') == 1, coarse.stderr
    assert 'coarser than the jump detector can judge' in coarse.stderr, coarse.stderr
    assert MIN_DT_S <= 1e-3  # the node's 1 kHz and 2 kHz cycles stay plannable
