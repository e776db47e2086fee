"""The paper's orientation conventions on top of Pinocchio's rotations.

The paper gives an orientation as three angles A, O, T with R = Rz(A) Ry(O) Rx(T): the one
Euler convention, of 144 tried, that reproduces the paper's joint vectors
(shared/docs/rv12l-model.md), intrinsic Z-Y'-X'', yaw A, pitch O, roll T. That is
Pinocchio's roll-pitch-yaw with roll T, pitch O, yaw A: `pin.rpy.rpyToMatrix(T, O, A)`.
Quaternions are (x, y, z, w), the ROS order (Pinocchio's `Quaternion.coeffs()` order).

What Pinocchio has is used directly, not wrapped: `pin.rpy.rotate(axis, angle)` for one-axis
rotations, `pin.exp3` / `pin.log3` for the rotation vector, `pin.Quaternion.slerp`.
This module keeps what it lacks: the A, O, T order and its degrees, its gimbal-lock
choice, the ROS quaternion sign, input checks that name the argument, and 4x4 poses.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

_GIMBAL_EPS = 1e-9


def aot_to_matrix(a_rad: float, o_rad: float, t_rad: float) -> np.ndarray:
    """The paper's orientation angles (rad) as a rotation: R = Rz(A) Ry(O) Rx(T)."""
    return pin.rpy.rpyToMatrix(float(t_rad), float(o_rad), float(a_rad))


def matrix_to_aot(rot: np.ndarray) -> np.ndarray:
    """A, O, T (rad) of a rotation matrix, with O in [-pi/2, pi/2], A and T in [-pi, pi].

    At O = +/-90 deg only A - T (or A + T) is defined; T is then set to zero, so that a
    pose prints the same whatever split of A and T produced it.
    """
    r = np.asarray(rot, dtype=float)
    t, o, a = pin.rpy.matrixToRpy(r)
    if math.hypot(r[0, 0], r[1, 0]) > _GIMBAL_EPS:  # |cos O|, from the matrix itself
        return np.array([a, o, t])
    # Rz(A) Ry(+-90 deg) Rx(T) depends on A -+ T only.
    a = a - t if o > 0.0 else a + t
    return np.array([math.atan2(math.sin(a), math.cos(a)), o, 0.0])


def aot_deg_to_matrix(aot_deg: Sequence[float]) -> np.ndarray:
    """Rotation of A, O, T given in degrees (the paper's units)."""
    a, o, t = (math.radians(float(x)) for x in _three('A, O, T (deg)', aot_deg))
    return aot_to_matrix(a, o, t)


def matrix_to_aot_deg(rot: np.ndarray) -> np.ndarray:
    """A, O, T in degrees of a rotation matrix."""
    return np.degrees(matrix_to_aot(rot))


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), ROS order, of a rotation matrix; w >= 0."""
    q = pin.Quaternion(np.asarray(rot, dtype=float)).normalized().coeffs()
    return -q if q[3] < 0.0 else q


def quat_to_matrix(quat: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); normalised first."""
    q = np.asarray(quat, dtype=float)
    n = np.linalg.norm(q) if q.shape == (4,) else 0.0
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f'quaternion must be 4 finite numbers (x, y, z, w), not all zero, got {quat!r}')
    return pin.Quaternion(q / n).toRotationMatrix()


def aot_to_quat(a_rad: float, o_rad: float, t_rad: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of the paper's A, O, T (rad)."""
    return matrix_to_quat(aot_to_matrix(a_rad, o_rad, t_rad))


def quat_to_aot(quat: Sequence[float]) -> np.ndarray:
    """A, O, T (rad) of a quaternion (x, y, z, w)."""
    return matrix_to_aot(quat_to_matrix(quat))


def pose_matrix(position_m: Sequence[float], rot: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform of a position (m) and a rotation matrix."""
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = _three('position (m)', position_m)
    return t


def pose_from_xyz_aot_deg(xyz_m: Sequence[float], aot_deg: Sequence[float]) -> np.ndarray:
    """4x4 pose of the paper's inputs: position (m) and A, O, T (deg)."""
    return pose_matrix(xyz_m, aot_deg_to_matrix(aot_deg))


def _three(name: str, values: Sequence[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f'{name} must be 3 finite numbers, got {values!r}')
    return arr
