"""Lagrange inverse dynamics in the Uicker/Kahn trace form (the paper's eqs. 1 and 2): reference code."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from rv12l_dynamics.reference.chain import Chain


@dataclass(frozen=True)
class LagrangeTerms:
    """The eq. 2 pieces for one sample, N m per joint (kg m^2 for A).

    tau = inertial + velocity + gravity + external, with inertial = A(q) qdd,
    velocity = 2 B(q)[qd qd] + C(q)[qd^2] = sum_jk H_ijk qd_j qd_k (coriolis + centrifugal),
    gravity = D(q) = G, external = -J^T w.
    """

    tau: np.ndarray
    A: np.ndarray
    inertial: np.ndarray
    velocity: np.ndarray
    coriolis: np.ndarray
    centrifugal: np.ndarray
    gravity: np.ndarray
    external: np.ndarray


def _generator(joint) -> np.ndarray:
    """Q with dA/dq = A Q for a joint transform A(q) = origin * motion(q) (4x4)."""
    z = joint.axis
    gen = np.zeros((4, 4))
    if joint.kind == 'revolute':
        gen[:3, :3] = [[0.0, -z[2], z[1]], [z[2], 0.0, -z[0]], [-z[1], z[0], 0.0]]
    else:
        gen[:3, 3] = z
    return gen


def _motion(joint, q: float) -> np.ndarray:
    """The joint's own 4x4 motion at q (rad or m): rotation about, or slide along, its axis."""
    z = joint.axis
    out = np.eye(4)
    if joint.kind == 'revolute':
        k = _generator(joint)[:3, :3]
        out[:3, :3] = np.eye(3) + np.sin(q) * k + (1.0 - np.cos(q)) * (k @ k)
    else:
        out[:3, 3] = z * q
    return out


def link_transforms(chain: Chain, q) -> list[np.ndarray]:
    """T_p(q), p = 1..n: 4x4 pose of joint p's frame in the base frame (m)."""
    q = _vector(chain, 'q (rad)', q)
    out, t = [], np.eye(4)
    for joint, qi in zip(chain.joints, q):
        t = t @ joint.origin @ _motion(joint, qi)
        out.append(t)
    return out


def _derivatives(chain: Chain, q) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """T_p, dT_p/dq_i [p, i] and d2T_p/dq_j dq_k [p, j, k], all 4x4.

    With T_p = A_1 ... A_p and dA_i/dq_i = A_i Q_i, differentiating factor i inserts Q_i
    after A_i: dT_p/dq_i = T_i Q_i T_i^-1 T_p = Delta_i T_p for i <= p, and zero for i > p.
    """
    t = link_transforms(chain, q)
    n = chain.n
    delta = [t[i] @ _generator(chain.joints[i]) @ np.linalg.inv(t[i]) for i in range(n)]
    d1 = np.zeros((n, n, 4, 4))
    d2 = np.zeros((n, n, n, 4, 4))
    for p in range(n):
        for i in range(p + 1):
            d1[p, i] = delta[i] @ t[p]
            for k in range(p + 1):
                # The factor nearer the base is differentiated "outside": Delta_j Delta_k, j <= k.
                lo, hi = min(i, k), max(i, k)
                d2[p, i, k] = delta[lo] @ delta[hi] @ t[p]
    return t, d1, d2


def mass_matrix(chain: Chain, q) -> np.ndarray:
    """A(q) of eq. 2: H_ij = sum_{p>=max(i,j)} Tr(dT_p/dq_i J_p (dT_p/dq_j)^T), kg m^2 (eq. 1)."""
    _, d1, _ = _derivatives(chain, q)
    return _h2(chain, d1)


def _h2(chain: Chain, d1: np.ndarray) -> np.ndarray:
    n = chain.n
    h = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            for p in range(max(i, j), n):
                h[i, j] += np.trace(d1[p, i] @ chain.joints[p].pseudo_inertia @ d1[p, j].T)
    return h


def velocity_coefficients(chain: Chain, q) -> np.ndarray:
    """H_ijk = sum_{p>=max(i,j,k)} Tr(dT_p/dq_i J_p (d2T_p/dq_j dq_k)^T), [i, j, k] (eq. 1)."""
    _, d1, d2 = _derivatives(chain, q)
    return _h3(chain, d1, d2)


def _h3(chain: Chain, d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    n = chain.n
    h = np.zeros((n, n, n))
    for i in range(n):
        for j in range(n):
            for k in range(n):
                for p in range(max(i, j, k), n):
                    h[i, j, k] += np.trace(d1[p, i] @ chain.joints[p].pseudo_inertia @ d2[p, j, k].T)
    return h


def gravity_torque(chain: Chain, q) -> np.ndarray:
    """D(q) of eq. 2: G_i = sum_{p>=i} -m_p [g^T 0] dT_p/dq_i [r_cp 1]^T, N m (eq. 1)."""
    _, d1, _ = _derivatives(chain, q)
    return _g(chain, d1)


def _g(chain: Chain, d1: np.ndarray) -> np.ndarray:
    n = chain.n
    g_row = np.append(chain.gravity_m_s2, 0.0)
    out = np.zeros(n)
    for i in range(n):
        for p in range(i, n):
            joint = chain.joints[p]
            out[i] -= joint.mass_kg * g_row @ d1[p, i] @ np.append(joint.com_m, 1.0)
    return out


def tool_jacobian(chain: Chain, q, frame: str = 'base') -> np.ndarray:
    """Geometric Jacobian (6, n) of the tool origin, rows (v, w), in base or tool axes.

    Built from the same T_p: column i is (z_i x (o_tool - o_i), z_i) for a revolute joint
    and (z_i, 0) for a prismatic one, z_i the joint axis in base axes.
    """
    frame = _frame(frame)
    t = link_transforms(chain, q)
    tool = t[-1] @ chain.tool_placement
    jac = np.zeros((6, chain.n))
    for i, joint in enumerate(chain.joints):
        z = t[i][:3, :3] @ joint.axis
        if joint.kind == 'revolute':
            jac[:3, i] = np.cross(z, tool[:3, 3] - t[i][:3, 3])
            jac[3:, i] = z
        else:
            jac[:3, i] = z
    if frame == 'tool':
        rot = tool[:3, :3]
        jac = np.vstack([rot.T @ jac[:3], rot.T @ jac[3:]])
    return jac


def inverse_dynamics(chain: Chain, q, qd, qdd, wrench=None, frame: str = 'tool') -> LagrangeTerms:
    """Joint torques by eq. 1 with the eq. 2 breakdown, one sample.

    Args:
        q, qd, qdd: (n,) positions rad, velocities rad/s, accelerations rad/s^2.
        wrench: (6,) force N, moment N m about the tool origin, exerted ON the tool by the
            environment; it is held by the drives, so it enters as -J^T w. None for none.
        frame: 'tool' or 'base': the axes of the wrench and of the Jacobian used with it.
    """
    q = _vector(chain, 'q (rad)', q)
    qd = _vector(chain, 'qd (rad/s)', qd)
    qdd = _vector(chain, 'qdd (rad/s^2)', qdd)
    _, d1, d2 = _derivatives(chain, q)
    a = _h2(chain, d1)
    h3 = _h3(chain, d1, d2)
    # eq. 2 splits sum_jk H_ijk qd_j qd_k into j != k (Coriolis, 2B) and j == k (centrifugal, C).
    centrifugal = np.einsum('ijj,j->i', h3, qd * qd)
    velocity = np.einsum('ijk,j,k->i', h3, qd, qd)
    if wrench is None:
        external = np.zeros(chain.n)
    else:
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise InputError(f'tool wrench must be 6 finite numbers, got {wrench!r}')
        external = -tool_jacobian(chain, q, frame).T @ w
    inertial, gravity = a @ qdd, _g(chain, d1)
    return LagrangeTerms(tau=inertial + velocity + gravity + external, A=a, inertial=inertial,
                         velocity=velocity, coriolis=velocity - centrifugal, centrifugal=centrifugal,
                         gravity=gravity, external=external)


def torque(chain: Chain, q, qd, qdd, wrench=None, frame: str = 'tool') -> np.ndarray:
    """Joint torques (N m) by eq. 1, one sample."""
    return inverse_dynamics(chain, q, qd, qdd, wrench, frame).tau


def _frame(frame) -> str:
    frame = getattr(frame, 'value', frame)
    if frame not in ('tool', 'base'):
        raise InputError(f"wrench frame must be 'tool' or 'base', got {frame!r}")
    return frame


def _vector(chain: Chain, name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (chain.n,) or not np.all(np.isfinite(arr)):
        raise InputError(f'{name} must be {chain.n} finite numbers, got shape {arr.shape}')
    return arr
