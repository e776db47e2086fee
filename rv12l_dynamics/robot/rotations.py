"""Orientation conventions: the paper's A, O, T angles, quaternions (x, y, z, w) and slerp."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

_GIMBAL_EPS = 1e-9


def rot_x(angle_rad: float) -> np.ndarray:
    """Rotation about x by angle (rad)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Rotation about y by angle (rad)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Rotation about z by angle (rad)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def aot_to_matrix(a_rad: float, o_rad: float, t_rad: float) -> np.ndarray:
    """The paper's orientation angles (rad) as a rotation: R = Rz(A) Ry(O) Rx(T).

    This is the one Euler convention, of 144 tried, that reproduces the paper's joint
    vectors (shared/docs/rv12l-model.md): intrinsic Z-Y'-X'', yaw A, pitch O, roll T.
    """
    ca, sa = math.cos(a_rad), math.sin(a_rad)
    co, so = math.cos(o_rad), math.sin(o_rad)
    ct, st = math.cos(t_rad), math.sin(t_rad)
    return np.array([
        [ca * co, ca * so * st - sa * ct, ca * so * ct + sa * st],
        [sa * co, sa * so * st + ca * ct, sa * so * ct - ca * st],
        [-so, co * st, co * ct],
    ])


def matrix_to_aot(rot: np.ndarray) -> np.ndarray:
    """A, O, T (rad) of a rotation matrix, with O in [-pi/2, pi/2].

    At O = +/-90 deg only A - T (or A + T) is defined; T is then set to zero.
    """
    r = np.asarray(rot, dtype=float)
    cos_o = math.hypot(r[0, 0], r[1, 0])
    o = math.atan2(-r[2, 0], cos_o)
    if cos_o > _GIMBAL_EPS:
        return np.array([math.atan2(r[1, 0], r[0, 0]), o, math.atan2(r[2, 1], r[2, 2])])
    # Gimbal lock: Rz(A) Ry(+-90) Rx(T) depends on A -+ T only.
    return np.array([math.atan2(-r[0, 1], r[1, 1]), o, 0.0])


def aot_deg_to_matrix(aot_deg: Sequence[float]) -> np.ndarray:
    """Rotation of A, O, T given in degrees (the paper's units)."""
    a, o, t = (math.radians(float(x)) for x in _three('A, O, T (deg)', aot_deg))
    return aot_to_matrix(a, o, t)


def matrix_to_aot_deg(rot: np.ndarray) -> np.ndarray:
    """A, O, T in degrees of a rotation matrix."""
    return np.degrees(matrix_to_aot(rot))


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), ROS order, of a rotation matrix; w >= 0."""
    r = np.asarray(rot, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    # Shepperd's method: divide by the largest of the four candidates for accuracy.
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = np.array([(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s, (r[1, 0] - r[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0.0 else q


def quat_to_matrix(quat: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion (x, y, z, w); normalised first."""
    q = np.asarray(quat, dtype=float)
    n = np.linalg.norm(q) if q.shape == (4,) else 0.0
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f'quaternion must be 4 finite numbers (x, y, z, w), not all zero, got {quat!r}')
    x, y, z, w = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def aot_to_quat(a_rad: float, o_rad: float, t_rad: float) -> np.ndarray:
    """Quaternion (x, y, z, w) of the paper's A, O, T (rad)."""
    return matrix_to_quat(aot_to_matrix(a_rad, o_rad, t_rad))


def quat_to_aot(quat: Sequence[float]) -> np.ndarray:
    """A, O, T (rad) of a quaternion (x, y, z, w)."""
    return matrix_to_aot(quat_to_matrix(quat))


def slerp(q0: Sequence[float], q1: Sequence[float], s: float) -> np.ndarray:
    """Spherical interpolation of quaternions (x, y, z, w), s in [0, 1], the short way round."""
    a = np.asarray(q0, dtype=float) / np.linalg.norm(q0)
    b = np.asarray(q1, dtype=float) / np.linalg.norm(q1)
    d = float(a @ b)
    if d < 0.0:
        b, d = -b, -d
    if d > 1.0 - 1e-12:
        out = a + s * (b - a)
        return out / np.linalg.norm(out)
    theta = math.acos(min(d, 1.0))
    sin_t = math.sin(theta)
    return (math.sin((1.0 - s) * theta) * a + math.sin(s * theta) * b) / sin_t


def log_so3(rot: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, rad) of a rotation matrix, angle in [0, pi]."""
    r = np.asarray(rot, dtype=float)
    cos_t = max(-1.0, min(1.0, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)))
    theta = math.acos(cos_t)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-9:
        return 0.5 * w
    if math.pi - theta < 1e-6:
        # Near pi the skew part vanishes: take the axis from the symmetric part.
        sym = 0.5 * (r + np.eye(3))
        k = int(np.argmax(np.diag(sym)))
        axis = sym[:, k] / math.sqrt(max(sym[k, k], 1e-300))
        if axis @ w < 0.0:
            axis = -axis
        return theta * axis / np.linalg.norm(axis)
    return theta / (2.0 * math.sin(theta)) * w


def exp_so3(rotvec: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a rotation vector (rad), Rodrigues' formula."""
    w = np.asarray(rotvec, dtype=float)
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-9:
        return np.eye(3) + k + 0.5 * k @ k
    return np.eye(3) + math.sin(theta) / theta * k + (1.0 - math.cos(theta)) / theta**2 * (k @ k)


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
