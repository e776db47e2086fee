"""`rv12l point --json` against the paper's other formulations (numpy Newton-Euler, Lagrange)."""

from __future__ import annotations

import json
import re
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from rv12l_dynamics.reference import lagrange
from rv12l_dynamics.reference import newton_euler
from rv12l_dynamics.reference.chain import load_chain
from rv12l_dynamics.robot.model import default_urdf_path
from rv12l_dynamics.robot.payload import DEFAULT_TORCH

UR5E = Path(__file__).resolve().parent / 'data' / 'ur5e_like.urdf'
Q_DEG = [12.0, -35.0, 48.0, -20.0, 75.0, 160.0]
QD_DEG = [20.0, -15.0, 30.0, 45.0, -60.0, 90.0]
QDD_DEG = [-50.0, 40.0, 25.0, -80.0, 100.0, -30.0]
WRENCH = [40.0, -25.0, 120.0, 3.0, -6.0, 1.5]


def point_json(*extra: str) -> dict:
    args = ['point', '--q', *map(str, Q_DEG), '--qd', *map(str, QD_DEG), '--qdd', *map(str, QDD_DEG),
            '--wrench', *map(str, WRENCH), '--json', *extra]
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', *args], capture_output=True, text=True,
                         check=True, timeout=60)
    return json.loads(out.stdout)


@pytest.mark.parametrize('urdf, extra, payload', [
    (default_urdf_path(), [], DEFAULT_TORCH),
    (default_urdf_path(), ['--no-payload'], None),
    (UR5E, ['--urdf', str(UR5E)], DEFAULT_TORCH),
    (UR5E, ['--urdf', str(UR5E), '--wrench-frame', 'tool', '--no-payload'], None),
])
def test_point_json_matches_newton_euler_and_lagrange(urdf, extra, payload):
    d = point_json(*extra)
    frame = 'tool' if 'tool' in extra else 'base'
    chain = load_chain(urdf, payload=payload)
    q, qd, qdd = (np.radians(v) for v in (Q_DEG, QD_DEG, QDD_DEG))
    np.testing.assert_allclose(d['q'], q, rtol=1e-15)
    tau_ne = newton_euler.torque(chain, q, qd, qdd, WRENCH, frame)
    lag = lagrange.inverse_dynamics(chain, q, qd, qdd, WRENCH, frame)
    scale = np.max(np.abs(tau_ne))
    # Double round-off over a 6-link recursion: 1e-9 of the torque scale is ample (measured ~1e-15).
    np.testing.assert_allclose(d['tau'], tau_ne, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(d['tau'], lag.tau, rtol=0, atol=1e-9 * scale)
    terms = d['terms']
    np.testing.assert_allclose(terms['gravity'], lag.gravity, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(terms['inertial'], lag.inertial, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(terms['coriolis_centrifugal'], lag.velocity, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(terms['external'], lag.external, rtol=0, atol=1e-9 * scale)
    assert d['wrench_frame'] == frame


def test_a_q_outside_the_limits_is_said_on_stderr():
    """900 deg for joint_2 (a typo, or radians read as degrees): computed, and said."""
    run = [sys.executable, '-m', 'rv12l_dynamics.cli', 'point', '--json']
    bad = subprocess.run([*run, '--q', '0', '900', '0', '0', '0', '0'], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 0 and json.loads(bad.stdout)['tau']
    assert 'joint_2 = 900 deg is outside its limits' in bad.stderr
    for q in (Q_DEG, [179.5, -70, -150, 0, 0, -360], [0, 145, 0, 0, 0, 360]):  # the limits themselves
        good = subprocess.run([*run, '--q', *map(str, q)], capture_output=True, text=True, timeout=60)
        assert good.returncode == 0 and 'outside its limits' not in good.stderr, (q, good.stderr)


def rv12l(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', *args], capture_output=True, text=True,
                          check=True, timeout=60)


def test_point_prints_the_tool_pose_of_its_joint_values():
    """Forward kinematics beside the torques: the pose --q puts the torch at, which `rv12l ik`
    solves back to the same joint values."""
    from rv12l_dynamics.robot.kinematics import Kinematics
    from rv12l_dynamics.robot.model import RobotModel

    rec = point_json()
    pose = rec['tool_pose']
    expected = Kinematics(RobotModel.default()).fk(np.radians(Q_DEG))
    np.testing.assert_allclose(pose['position_m'], expected[:3, 3], atol=1e-12)
    aot_deg = np.degrees(pose['aot_rad'])
    text = rv12l('point', '--q', *map(str, Q_DEG)).stdout
    assert 'tool pose (tool0 in base_link) p = (' in text, text
    solved = json.loads(rv12l('ik', *map(str, pose['position_m']), *map(str, aot_deg), '--json').stdout)
    assert solved['note'] is None
    best = min(np.abs(np.asarray(s['q_rad']) - np.radians(Q_DEG)).max() for s in solved['solutions'])
    assert best < 1e-6, best


def test_ik_takes_the_pose_as_point_does():
    """`rv12l ik --pose X Y Z A O T` and `--quat` (as `rv12l point` takes a pose) give the
    solutions of the six positional numbers; the reexpressed note comes with --pose too."""
    typed = ['1', '0.2', '0.8', '0', '150', '0']
    ref = json.loads(rv12l('ik', *typed, '--json').stdout)
    by_pose = json.loads(rv12l('ik', '--pose', *typed, '--json').stdout)
    assert by_pose == ref
    assert ref['note'] is not None
    from rv12l_dynamics.robot.rotations import matrix_to_quat

    quat = matrix_to_quat(np.asarray(ref['pose'])[:3, :3]).tolist()
    by_quat = json.loads(rv12l('ik', '--quat', *typed[:3], *map(repr, quat), '--json').stdout)
    assert [s['label'] for s in by_quat['solutions']] == [s['label'] for s in ref['solutions']]
    np.testing.assert_allclose([s['q_rad'] for s in by_quat['solutions']], [s['q_rad'] for s in ref['solutions']],
                               atol=1e-9)
    assert by_quat['note'] is None


def test_ik_says_when_it_reexpresses_the_typed_angles():
    out = rv12l('ik', '1', '0.2', '0.8', '0', '150', '0').stdout
    assert 'note: A O T (0, 150, 0) deg is the same orientation as (180, 30, 180) deg' in out, out
    assert 'note:' not in rv12l('ik', '1', '0.2', '0.8', '10', '20', '30').stdout


@pytest.mark.parametrize('command', ['point', 'ik', 'plan', 'replay', 'report'])
def test_help_gives_each_default_once_and_no_none(command):
    text = ' '.join(rv12l(command, '--help').stdout.split())
    assert '(default: None)' not in text and '(default: False)' not in text, text
    assert not re.search(r'\(default:[^)]*\) \(default:', text), text


def test_point_tables_give_their_units():
    """The eq. 2 columns are N m, and sigma_min is said to have no single unit (review)."""
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', 'point', '--q', *map(str, Q_DEG)],
                         capture_output=True, text=True, check=True, timeout=60).stdout
    header = next(line for line in out.splitlines() if line.startswith('joint '))
    assert all(f'{term} N m' in header for term in ('inertial', 'cor+cent', 'gravity', 'external')), header
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', 'point', '--pose', '0.3', '-0.6', '1.8', '20',
                          '40', '60'], capture_output=True, text=True, check=True, timeout=60).stdout
    assert '(sigma_min: smallest singular value of the tool Jacobian, 0 at a singularity; no single unit' in out, out


def test_the_branch_table_prints_no_negative_zero_torque():
    """A torque of -1e-13 N m (joint_1 at this pose, front/down) was printed '-0.0'."""
    out = rv12l('point', '--pose', '0.3', '-0.6', '1.8', '20', '40', '60')
    assert out.returncode == 0, out.stderr
    rows = [line for line in out.stdout.splitlines() if line.startswith(('front/', 'back/'))]
    assert len(rows) == 8 and not [r for r in rows if ' -0.0 ' in f' {r} '], rows
