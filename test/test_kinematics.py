"""Forward kinematics, Jacobian, Jdot qd and the section 3.1 hand-to-joint rates."""

from __future__ import annotations


import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.errors import InputError, Rv12lError
from rv12l_dynamics.robot.kinematics import Kinematics, SingularityError
from rv12l_dynamics.robot.model import RobotModel
from rv12l_dynamics.robot.rotations import matrix_to_aot_deg
from rv12l_dynamics.paper import SEAM_Q0_JUMP_DEG as PAPER_Q1_DEG, SEAM_Q0_SMOOTH_DEG as PAPER_Q2_DEG



@pytest.fixture(scope='module')
def kin():
    return Kinematics(RobotModel.default())


@pytest.mark.parametrize('q_deg', [PAPER_Q1_DEG, PAPER_Q2_DEG])
def test_paper_vectors_reach_the_start_pose(kin, q_deg):
    p, r = kin.fk_pr(np.radians(q_deg))
    assert np.allclose(p, [0.5, 0.4, 1.7], atol=3e-4)
    assert np.allclose(matrix_to_aot_deg(r), [30, 50, 60], atol=0.03)


def test_zero_pose_is_upright(kin):
    t = kin.fk(np.zeros(6))
    assert np.allclose(t[:3, 3], [0, 0, 0.783 + 0.703 + 0.608 + 0.133])
    assert np.allclose(kin.fk(np.zeros(6), 'link_2')[:3, 3], [0, 0, 0.783])


def _random_q(seed):
    return np.random.default_rng(seed).uniform(-2.0, 2.0, 6)


@pytest.mark.parametrize('seed', range(5))
def test_jacobian_matches_finite_differences(kin, seed):
    q, h = _random_q(seed), 1e-6
    jac = kin.jacobian(q)
    p0, r0 = kin.fk_pr(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        p1, r1 = kin.fk_pr(q + dq)
        assert np.allclose(jac[:3, i], (p1 - p0) / h, atol=1e-5)
        # Angular velocity along base axes: R1 R0^T ~ exp(w h).
        assert np.allclose(jac[3:, i], pin.log3(r1 @ r0.T) / h, atol=1e-5)


@pytest.mark.parametrize('seed', range(5))
def test_jdot_qd_matches_finite_differences(kin, seed):
    q = _random_q(seed)
    qd = np.random.default_rng(seed + 100).uniform(-1.0, 1.0, 6)
    h = 1e-6
    num = (kin.jacobian(q + h * qd) @ qd - kin.jacobian(q - h * qd) @ qd) / (2 * h)
    assert np.allclose(kin.jdot_qd(q, qd), num, atol=1e-6)


def test_joint_rates_invert_the_jacobian(kin):
    q = np.radians(PAPER_Q2_DEG)
    qd_true = np.array([0.2, -0.1, 0.3, 0.4, -0.2, 0.5])
    qdd_true = np.array([0.5, 0.1, -0.2, 0.3, 0.2, -0.4])
    twist = kin.jacobian(q) @ qd_true
    accel = kin.jacobian(q) @ qdd_true + kin.jdot_qd(q, qd_true)
    qd, qdd = kin.joint_rates(q, twist, accel)
    assert np.allclose(qd, qd_true) and np.allclose(qdd, qdd_true)


def test_singularity_is_a_typed_error(kin):
    q = np.zeros(6)  # arm stretched up: elbow and wrist singular
    with pytest.raises(SingularityError) as info:
        kin.joint_rates(q, np.ones(6))
    assert isinstance(info.value, Rv12lError)
    assert info.value.sigma_min < 1e-9
    assert info.value.condition_number > 1e9
    assert kin.manipulability(q) < 1e-9


def test_measures_away_from_singularity(kin):
    q = np.radians(PAPER_Q2_DEG)
    c = kin.closeness(q)
    assert c.sigma_min > 0.05 and 1 < c.condition_number < 1e3 and c.manipulability > 0
    assert kin.condition_number(q) == pytest.approx(c.condition_number)


def test_bad_twist(kin):
    with pytest.raises(InputError):
        kin.joint_rates(np.radians(PAPER_Q2_DEG), [1, 2, 3])
