"""Orientation conventions: A, O, T, quaternions, and the Pinocchio rotations the package uses.

The references here are written out by hand (elementary rotations, the quaternion matrix,
Rodrigues, the slerp formula) so that Pinocchio's functions are checked against the
conventions, not against themselves.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rv12l_dynamics.errors import InputError
from rv12l_dynamics.robot import rotations as rt


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quat_matrix(x, y, z, w):
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _rodrigues(w):
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]) / theta
    return np.eye(3) + math.sin(theta) * k + (1.0 - math.cos(theta)) * (k @ k)


def _random_aot(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform([-math.pi, -math.pi / 2 + 0.01, -math.pi], [math.pi, math.pi / 2 - 0.01, math.pi])


def test_aot_is_rz_ry_rx():
    a, o, t = 0.3, -0.7, 1.1
    assert np.allclose(rt.aot_to_matrix(a, o, t), _rz(a) @ _ry(o) @ _rx(t), atol=1e-15)


def test_pin_rotate_is_the_elementary_rotation():
    for axis, ref in (('x', _rx), ('y', _ry), ('z', _rz)):
        assert np.allclose(pin.rpy.rotate(axis, 0.7), ref(0.7), atol=1e-15)


@pytest.mark.parametrize('seed', range(20))
def test_matrix_aot_quat_round_trips(seed):
    aot = _random_aot(seed)
    r = rt.aot_to_matrix(*aot)
    assert np.allclose(rt.matrix_to_aot(r), aot, atol=1e-12)
    qt = rt.matrix_to_quat(r)
    assert np.isclose(np.linalg.norm(qt), 1.0) and qt[3] >= 0.0
    assert np.allclose(_quat_matrix(*qt), r, atol=1e-14)
    assert np.allclose(rt.quat_to_matrix(qt), r, atol=1e-14)
    # Either sign of a quaternion is the same rotation; an unnormalised one is scaled first.
    assert np.allclose(rt.quat_to_matrix(-3.0 * qt), r, atol=1e-14)
    assert np.allclose(rt.quat_to_aot(rt.aot_to_quat(*aot)), aot, atol=1e-12)


@pytest.mark.parametrize('seed', range(20))
def test_exp3_log3_are_rodrigues(seed):
    rng = np.random.default_rng(100 + seed)
    axis = rng.standard_normal(3)
    w = axis / np.linalg.norm(axis) * rng.uniform(1e-3, math.pi - 1e-3)
    assert np.allclose(pin.exp3(w), _rodrigues(w), atol=1e-14)
    assert np.allclose(pin.log3(_rodrigues(w)), w, atol=1e-12)


@pytest.mark.parametrize('o', [math.pi / 2, -math.pi / 2])
def test_gimbal_lock_round_trips_with_t_zero(o):
    r = rt.aot_to_matrix(0.4, o, 0.1)
    aot = rt.matrix_to_aot(r)
    assert aot[2] == 0.0
    assert np.allclose(rt.aot_to_matrix(*aot), r, atol=1e-15)
    assert np.isclose(aot[0], 0.3 if o > 0 else 0.5)


@pytest.mark.parametrize('gap', [1e-3, 1e-6, 1e-8])
def test_near_gimbal_lock_round_trips(gap):
    r = rt.aot_to_matrix(0.4, math.pi / 2 - gap, 0.1)
    assert np.allclose(rt.aot_to_matrix(*rt.matrix_to_aot(r)), r, atol=1e-14)


def test_quaternion_is_ros_order():
    # 90 deg about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    assert np.allclose(rt.matrix_to_quat(_rz(math.pi / 2)), [0, 0, math.sqrt(0.5), math.sqrt(0.5)])
    # w >= 0 even for a rotation by more than pi about an axis.
    assert rt.matrix_to_quat(_rx(3.0))[3] >= 0.0


def test_pin_slerp_is_the_short_way_round():
    q0 = pin.Quaternion(rt.matrix_to_quat(np.eye(3)))
    q1 = pin.Quaternion(rt.matrix_to_quat(_rx(1.0)))
    assert np.allclose(q0.slerp(0.0, q1).coeffs(), q0.coeffs())
    assert np.allclose(q0.slerp(1.0, q1).coeffs(), q1.coeffs())
    assert np.allclose(q0.slerp(0.5, q1).toRotationMatrix(), _rx(0.5))
    # The short way round even when the second quaternion has the other sign.
    q1_neg = pin.Quaternion(-q1.coeffs())
    assert np.allclose(q0.slerp(0.5, q1_neg).toRotationMatrix(), _rx(0.5))


def test_log3_near_pi():
    r = _ry(math.pi - 1e-8)
    assert np.allclose(pin.exp3(pin.log3(r)), r, atol=1e-7)
    assert np.allclose(pin.log3(r), [0.0, math.pi - 1e-8, 0.0], atol=1e-7)


def test_bad_input():
    with pytest.raises(InputError):
        rt.quat_to_matrix([0, 0, 0, 0])
    with pytest.raises(InputError):
        rt.quat_to_matrix([0, 0, 1])
    with pytest.raises(InputError):
        rt.aot_deg_to_matrix([1, 2])
