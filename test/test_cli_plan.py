"""`rv12l plan`, `rv12l ik` and `rv12l point --pose` run as commands: the paper's examples 3.3.1 and 3.3.2."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from rv12l_dynamics.paper import SEAM_Q0_JUMP_DEG, SEAM_Q0_SMOOTH_DEG

RV12L = [sys.executable, '-m', 'rv12l_dynamics.cli']
SEAM = ['--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '0.3', '-0.7', '1.9', '20', '-30', '50',
        '--duration', '5', '--dt', '0.01']
PAPER_Q1_DEG = tuple(f'{v:g}' for v in SEAM_Q0_JUMP_DEG)
PAPER_Q2_DEG = tuple(f'{v:g}' for v in SEAM_Q0_SMOOTH_DEG)
POSE_331 = ('0.3', '-0.6', '1.8', '20', '40', '60')
TWIST_331 = ('0.34', '-0.46', '0.13', '34', '76', '25')
ACCEL_331 = ('0.12', '-0.15', '0.067', '23', '34', '18')
WRENCH_331 = ('134', '-234', '546', '2446', '2456', '1757')


def rv12l(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RV12L, *args], capture_output=True, text=True, timeout=120)


def ok_json(*args: str):
    out = rv12l(*args, '--json')
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope='module')
def robot():
    from rv12l_dynamics.robot.model import RobotModel

    return RobotModel.default()


def test_paper_first_vector_jumps_at_joint_1_limit():
    d = ok_json('plan', *SEAM, '--initial', *PAPER_Q1_DEG)
    assert d['n_samples'] == 501 and d['solver'] == 'opw' and d['branch'] == 'back/up/flip'
    assert not d['ok']
    (jump,) = d['jumps']
    assert jump['cause'] == 'joint_limit' and 'joint_1' in jump['detail']
    assert jump['time_s'] == pytest.approx(2.35)
    assert jump['jump_deg'][0] == pytest.approx(179.4, abs=0.3)
    # The shared detector sees the same instant: a branch flip and torque steps, as errors.
    errors = [e for e in d['detections'] if e['severity'] == 'ERROR']
    assert {e['kind'] for e in errors} == {'branch_flip', 'torque_step'}
    assert all(e['time_s'] == pytest.approx(2.35) for e in errors)
    assert d['detector_errors'] == len(errors)
    assert len(d['peak_torque_rate_nm_s']) == 6 and max(d['peak_torque_rate_nm_s']) > 1e4


def test_paper_second_vector_is_smooth_and_its_bag_reads_back(tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / 'seam'
    d = ok_json('plan', *SEAM, '--initial', *PAPER_Q2_DEG, '-o', str(bag))
    assert d['ok'] and d['jumps'] == [] and d['detections'] == [] and d['branch'] == 'front/down/noflip'
    assert np.allclose(np.degrees(d['q0']), [float(v) for v in PAPER_Q2_DEG], atol=0.02)
    assert d['bag'] == str(bag)
    assert max(d['peak_torque_rate_nm_s']) < 100.0
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == '/joint_trajectory']
    assert len(msgs) == 1
    msg = msgs[0]
    assert list(msg.joint_names) == [f'joint_{i}' for i in range(1, 7)]
    assert len(msg.points) == 501
    last = msg.points[-1].time_from_start
    assert last.sec + last.nanosec * 1e-9 == pytest.approx(5.0)
    assert np.allclose(msg.points[0].positions, d['q0'])
    assert [p.name for p in tmp_path.iterdir()] == ['seam']


def test_human_summary():
    out = rv12l('plan', *SEAM, '--initial', *PAPER_Q1_DEG)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert '501 samples' in text and 'back/up/flip' in text
    assert 't = 2.35 s  joint_limit' in text and 'joint_1 +179.4' in text
    assert 'branch_flip' in text and 'torque_step' in text
    assert 'peak |dtau/dt|' in text and 'verdict: JUMPS' in text
    sigma = next(line for line in text.splitlines() if line.startswith('closest to a singularity'))
    assert 'no single unit' in sigma and 'm/rad' in sigma, sigma


def test_advise_recommends_a_smooth_branch(tmp_path):
    bag = tmp_path / 'best'
    d = ok_json('plan', *SEAM, '--advise', '-o', str(bag))
    assert len(d['branches']) == 16
    rec = d['branches'][d['recommended']]
    assert rec['ok'] and rec['jumps'] == [] and rec['detector_errors'] == 0
    assert d['ranking'][0] == d['recommended']
    for b in d['branches']:
        assert {'q0', 'jumps', 'ok', 'detections', 'limit_hits', 'min_sigma', 'peak_speed_rad_s',
                'peak_torque_nm', 'peak_torque_rate_nm_s'} <= set(b)
        if b['branch'].startswith('back/'):
            assert not b['ok'] and b['jumps'] and b['detector_errors'] > 0
    # Both of the paper's vectors are among the starts: the smooth one ok, the other not.
    q0 = np.degrees([b['q0'] for b in d['branches']])
    for paper, ok in ((PAPER_Q1_DEG, False), (PAPER_Q2_DEG, True)):
        k = int(np.argmin(np.max(np.abs(q0 - np.array(paper, dtype=float)), axis=1)))
        assert np.max(np.abs(q0[k] - np.array(paper, dtype=float))) < 0.02
        assert d['branches'][k]['ok'] is ok
    assert d['bag'] == str(bag) and (bag / 'metadata.yaml').is_file()


def test_advise_table():
    out = rv12l('plan', *SEAM, '--advise')
    assert out.returncode == 0, out.stderr
    assert 'RECOMMENDED' in out.stdout and 'recommendation: #' in out.stdout
    assert 'peak |dtau/dt|' in out.stdout and 'detector:' in out.stdout
    assert 'min sigma: smallest singular value of the tool Jacobian, 0 at a singularity; no single unit' in out.stdout


def test_existing_bag_refused_then_replaced_with_force(tmp_path):
    bag = tmp_path / 'seam'
    short = ['--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '0.5', '0.3', '1.7', '30', '50', '60',
             '--duration', '0.5', '--dt', '0.05', '--initial', *PAPER_Q2_DEG]
    assert rv12l('plan', *short, '-o', str(bag)).returncode == 0
    again = rv12l('plan', *short, '-o', str(bag))
    assert again.returncode == 2 and 'already exists' in again.stderr and 'Traceback' not in again.stderr
    forced = rv12l('plan', *short, '-o', str(bag), '--force')
    assert forced.returncode == 0, forced.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ['seam']
    other = tmp_path / 'notabag'
    other.mkdir()
    (other / 'precious.txt').write_text('x')
    refused = rv12l('plan', *short, '-o', str(other), '--force')
    assert refused.returncode == 2 and 'not a ROS 2 bag' in refused.stderr
    assert (other / 'precious.txt').exists()


def test_no_bag_left_when_the_path_fails(tmp_path):
    bag = tmp_path / 'seam'
    out = rv12l('plan', '--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '3', '0', '1', '0', '0', '0',
                '--duration', '5', '-o', str(bag))
    assert out.returncode == 2 and 'out of reach' in out.stderr and 'Traceback' not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_ik_lists_every_solution():
    d = ok_json('ik', '0.5', '0.4', '1.7', '30', '50', '60')
    assert d['solver'] == 'opw' and len(d['solutions']) == 16
    assert len({s['label'] for s in d['solutions']}) == 8
    q = np.array([s['q_deg'] for s in d['solutions']])
    assert np.min(np.max(np.abs(q - np.array(PAPER_Q2_DEG, dtype=float)), axis=1)) < 0.02


def test_point_331_matches_the_library(robot):
    """--pose/--twist/--accel/--wrench: tau equals InverseDynamics.torque at the IK q and
    the J^-1 rates, computed here through the library (FK check, twist by J qd)."""
    from rv12l_dynamics.robot.dynamics import InverseDynamics
    from rv12l_dynamics.robot.ik import IKSolver
    from rv12l_dynamics.robot.kinematics import Kinematics
    from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg

    rows = ok_json('point', '--pose', *POSE_331, '--twist', *TWIST_331, '--accel', *ACCEL_331,
                   '--wrench', *WRENCH_331)
    assert isinstance(rows, list) and len(rows) == 8
    assert len({r['branch'] for r in rows}) == 8 and {r['solver'] for r in rows} == {'opw'}
    pose = pose_from_xyz_aot_deg([0.3, -0.6, 1.8], [20, 40, 60])
    v = np.array([0.34, -0.46, 0.13, *np.radians([34, 76, 25])])
    a = np.array([0.12, -0.15, 0.067, *np.radians([23, 34, 18])])
    wrench = np.array([float(w) for w in WRENCH_331])
    kin, dyn = Kinematics(robot), InverseDynamics(robot)
    solutions = IKSolver(robot, force_numeric=True).solve(pose)
    for r in rows:
        q = np.array(r['q'])
        assert np.allclose(kin.fk(q), pose, atol=1e-9)
        assert min(np.max(np.abs(s.q - q)) for s in solutions) < 1e-6  # the numeric IK finds it too
        jac = kin.jacobian(q)
        qd = np.linalg.lstsq(jac, v, rcond=None)[0]
        qdd = np.linalg.lstsq(jac, a - kin.jdot_qd(q, qd), rcond=None)[0]
        assert np.allclose(r['qd'], qd, atol=1e-9) and np.allclose(r['qdd'], qdd, atol=1e-9)
        tau = dyn.torque(q, qd, qdd, wrench, 'base')
        assert np.allclose(r['tau'], tau, atol=1e-6)
        assert np.allclose(np.sum(list(r['terms'].values()), axis=0), tau, atol=1e-6)


def test_point_one_branch_is_one_object_and_the_q_route_is_unchanged():
    one = ok_json('point', '--pose', *POSE_331, '--twist', *TWIST_331, '--branch', 'front/down/noflip')
    assert isinstance(one, dict) and one['branch'] == 'front/down/noflip'
    assert {'q', 'qd', 'qdd', 'tau', 'terms', 'closeness'} <= set(one)
    q_deg = [f'{math.degrees(x):.12f}' for x in one['q']]
    same = ok_json('point', '--q', *q_deg, '--qd', *[f'{math.degrees(x):.12f}' for x in one['qd']],
                   '--qdd', *[f'{math.degrees(x):.12f}' for x in one['qdd']])
    assert {'q', 'qd', 'qdd', 'tau', 'terms'} <= set(same) and 'branch' not in same
    assert np.allclose(same['tau'], one['tau'], atol=1e-6)


def test_point_quaternion_equals_aot(robot):
    from rv12l_dynamics.robot.rotations import aot_deg_to_matrix, matrix_to_quat

    quat = matrix_to_quat(aot_deg_to_matrix([20, 40, 60]))
    by_quat = ok_json('point', '--quat', '0.3', '-0.6', '1.8', *[repr(float(x)) for x in quat],
                      '--branch', 'front/up/flip')
    by_aot = ok_json('point', '--pose', *POSE_331, '--branch', 'front/up/flip')
    assert np.allclose(by_quat['q'], by_aot['q'], atol=1e-9)


def test_plan_takes_the_node_s_jump_thresholds_from_its_params_file(tmp_path):
    """What plan calls a jump is what a node run with the same params file would flag: with
    jumps.position_jump_factor 0.2 the smooth seam's steps are beyond the node's thresholds."""
    params = tmp_path / 'node.yaml'
    params.write_text('/**/torque_node:\n  ros__parameters:\n    jumps:\n      position_jump_factor: 0.2\n')
    assert ok_json('plan', *SEAM, '--initial', *PAPER_Q2_DEG)['ok']
    d = ok_json('plan', *SEAM, '--initial', *PAPER_Q2_DEG, '--params-file', str(params))
    assert not d['ok'] and d['jumps']
    assert {(j['kind'], j['severity'], j['cause']) for j in d['jumps']} == {('position_jump', 'ERROR', 'speed')}
    bad = rv12l('plan', *SEAM, '--params-file', str(tmp_path / 'missing.yaml'))
    assert bad.returncode != 0 and 'missing.yaml' in bad.stderr and 'Traceback' not in bad.stderr


def test_plan_warns_of_a_misspelt_parameter_in_its_params_file(tmp_path):
    """Review: `control_rte_hz` in the params file was ignored by plan without a word, where
    replay and the node warn of it (a misspelt name leaves its default in force)."""
    params = tmp_path / 'node.yaml'
    params.write_text('/**/torque_node:\n  ros__parameters:\n    control_rte_hz: 500.0\n'
                      '    jumps:\n      position_jump_factor: 1.5\n')
    run = rv12l('plan', *SEAM, '--initial', *PAPER_Q2_DEG, '--params-file', str(params), '--json')
    assert run.returncode == 0, run.stderr
    assert 'not declared by torque_node' in run.stderr and 'control_rte_hz' in run.stderr
    assert json.loads(run.stdout)['ok']


@pytest.mark.parametrize('branch', ['front/down/noflip', 'front/down/flip'])
def test_branch_starts_on_its_solution_with_the_fewest_whole_turns(branch):
    """Review: `--branch front/down/noflip` started at joint_6 = -327.07 deg (the advisor's #6)
    where `rv12l point` and a user mean 32.93 deg (#7): two solutions of one label, a whole turn
    apart; the one with the fewest turns added is taken, as point takes it."""
    d = ok_json('plan', *SEAM, '--branch', branch)
    assert d['branch'] == branch and d['turns'] == [0] * 6, d['turns']
    assert all(-180.0 <= v <= 180.0 for v in d['q0_deg']), d['q0_deg']
