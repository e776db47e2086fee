"""Orientation conventions: A, O, T, quaternions, slerp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot import rotations as rt


def test_aot_is_rz_ry_rx():
    a, o, t = 0.3, -0.7, 1.1
    assert np.allclose(rt.aot_to_matrix(a, o, t), rt.rot_z(a) @ rt.rot_y(o) @ rt.rot_x(t))


@pytest.mark.parametrize('seed', range(20))
def test_matrix_aot_quat_round_trips(seed):
    rng = np.random.default_rng(seed)
    aot = rng.uniform([-math.pi, -math.pi / 2 + 0.01, -math.pi], [math.pi, math.pi / 2 - 0.01, math.pi])
    r = rt.aot_to_matrix(*aot)
    assert np.allclose(rt.matrix_to_aot(r), aot)
    qt = rt.matrix_to_quat(r)
    assert np.isclose(np.linalg.norm(qt), 1.0) and qt[3] >= 0.0
    assert np.allclose(rt.quat_to_matrix(qt), r)
    assert np.allclose(rt.quat_to_aot(rt.aot_to_quat(*aot)), aot)
    assert np.allclose(rt.exp_so3(rt.log_so3(r)), r)


def test_gimbal_lock_still_round_trips():
    r = rt.aot_to_matrix(0.4, math.pi / 2, 0.1)
    assert np.allclose(rt.aot_to_matrix(*rt.matrix_to_aot(r)), r)


def test_quaternion_is_ros_order():
    # 90 deg about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    assert np.allclose(rt.matrix_to_quat(rt.rot_z(math.pi / 2)), [0, 0, math.sqrt(0.5), math.sqrt(0.5)])


def test_slerp_ends_and_midpoint():
    q0 = rt.matrix_to_quat(np.eye(3))
    q1 = rt.matrix_to_quat(rt.rot_x(1.0))
    assert np.allclose(rt.slerp(q0, q1, 0.0), q0)
    assert np.allclose(rt.slerp(q0, q1, 1.0), q1)
    assert np.allclose(rt.quat_to_matrix(rt.slerp(q0, q1, 0.5)), rt.rot_x(0.5))
    # The short way round even when the second quaternion has the other sign.
    assert np.allclose(rt.quat_to_matrix(rt.slerp(q0, -q1, 0.5)), rt.rot_x(0.5))


def test_log_near_pi():
    r = rt.rot_y(math.pi - 1e-8)
    assert np.allclose(rt.exp_so3(rt.log_so3(r)), r, atol=1e-7)


def test_bad_input():
    with pytest.raises(InputError):
        rt.quat_to_matrix([0, 0, 0, 0])
    with pytest.raises(InputError):
        rt.aot_deg_to_matrix([1, 2])
