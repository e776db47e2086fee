"""Recursive Newton-Euler inverse dynamics (the paper's eqs. 3-6) in numpy, for a batch of samples."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from rv12l_dynamics.reference.chain import Chain


@dataclass(frozen=True)
class NewtonEulerResult:
    """Joint torques and the loads passed across each joint, for N samples.

    Attributes:
        tau: (N, n) joint torques, N m (N for prismatic joints).
        joint_forces: (N, n, 3) force f_{i-1,i} link i-1 exerts on link i, N, in joint i's axes.
        joint_moments: (N, n, 3) moment M_{i-1,i} link i-1 exerts on link i about joint i's
            origin, N m, in joint i's axes: the paper's 3-vectors N1..N6 of example 3.3.1.
        rotations: (N, n, 3, 3) orientation of each joint frame in the base frame.
    """

    tau: np.ndarray
    joint_forces: np.ndarray
    joint_moments: np.ndarray
    rotations: np.ndarray

    @property
    def joint_moments_base(self) -> np.ndarray:
        """joint_moments (N m) in base axes, (N, n, 3)."""
        return np.einsum('snij,snj->sni', self.rotations, self.joint_moments)

    @property
    def joint_forces_base(self) -> np.ndarray:
        """joint_forces (N) in base axes, (N, n, 3)."""
        return np.einsum('snij,snj->sni', self.rotations, self.joint_forces)


def axis_rotation(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """Rotations (N, 3, 3) by angles (N,) rad about one unit axis (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s = np.sin(angle_rad)[:, None, None]
    c = np.cos(angle_rad)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _apply(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum('sij,sj->si', rot, v)


def _apply_t(rot: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum('sji,sj->si', rot, v)


def inverse_dynamics(chain: Chain, q, qd, qdd, wrench=None, frame: str = 'tool') -> NewtonEulerResult:
    """Joint torques by recursive Newton-Euler for N samples at once.

    Args:
        chain: the robot (rv12l_dynamics.reference.chain.load_chain).
        q, qd, qdd: (N, n) or (n,) positions rad, velocities rad/s, accelerations rad/s^2.
        wrench: (N, 6) or (6,) force N and moment N m about the tool origin that the
            ENVIRONMENT exerts on the tool (the paper's F, N); None for none.
        frame: 'tool' or 'base' (or a dynamics.WrenchFrame): the axes the wrench is given in.
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
    n, samples = chain.n, q.shape[0]
    if q.shape != (samples, n) or qd.shape != q.shape or qdd.shape != q.shape:
        raise InputError(f'q, qd, qdd must have shape (N, {n}), got {q.shape}, {qd.shape}, {qdd.shape}')
    frame = getattr(frame, 'value', frame)
    if frame not in ('tool', 'base'):
        raise InputError(f"wrench frame must be 'tool' or 'base', got {frame!r}")

    # Forward pass, base -> hand (eqs. 5, 6). Every vector of link i is in joint i's axes.
    # The URDF joint frame sits at the proximal joint, so the origin offset p_i is fixed in
    # link i-1 and eq. 6 propagates with link i-1's w and wdot (the paper's frames sit at
    # the distal end, hence its w_{i+1}); the dots lost in the text are restored (wdot x r).
    zero = np.zeros((samples, 3))
    w, wd, a = zero, zero, zero
    grav = np.broadcast_to(chain.gravity_m_s2, (samples, 3))
    rot_base = np.broadcast_to(np.eye(3), (samples, 3, 3))
    rel_rot, rel_pos, omega, alpha, acc_com, g_local, rot_all = [], [], [], [], [], [], []
    for i, joint in enumerate(chain.joints):
        r0, p0, z = joint.origin[:3, :3], joint.origin[:3, 3], joint.axis
        if joint.kind == 'revolute':
            rot = r0 @ axis_rotation(z, q[:, i])
            pos = np.broadcast_to(p0, (samples, 3))
        else:
            rot = np.broadcast_to(r0, (samples, 3, 3))
            pos = p0 + np.outer(q[:, i], r0 @ z)
        # eq. 6: acceleration of joint i's origin, a point of link i-1.
        a = _apply_t(rot, a + np.cross(wd, pos) + np.cross(w, np.cross(w, pos)))
        w_parent = _apply_t(rot, w)
        if joint.kind == 'revolute':
            w = w_parent + np.outer(qd[:, i], z)
            wd = _apply_t(rot, wd) + np.outer(qdd[:, i], z) + np.cross(w_parent, np.outer(qd[:, i], z))
        else:
            w, wd = w_parent, _apply_t(rot, wd)
            a = a + 2.0 * np.cross(w, np.outer(qd[:, i], z)) + np.outer(qdd[:, i], z)
        c = joint.com_m
        acc_com.append(a + np.cross(wd, c) + np.cross(w, np.cross(w, c)))  # eq. 6 to the COM
        g_local.append(_apply_t(rot, grav if i == 0 else g_local[-1]))
        rot_base = rot_base @ rot
        rel_rot.append(rot), rel_pos.append(pos), omega.append(w), alpha.append(wd), rot_all.append(rot_base)

    # The tool is the "link n+1": the load the hand passes to it is minus the environment's.
    rot_tool, pos_tool = chain.tool_placement[:3, :3], chain.tool_placement[:3, 3]
    if wrench is None:
        f_next, m_next = zero, zero
    else:
        wr = np.broadcast_to(np.asarray(wrench, dtype=float), (samples, 6))
        if not np.all(np.isfinite(wr)):
            raise InputError('tool wrench must be finite (Fx Fy Fz in N, Nx Ny Nz in N m)')
        force, moment = wr[:, :3], wr[:, 3:]
        if frame == 'base':  # to the hand's (link n) axes
            force, moment = _apply_t(rot_base, force), _apply_t(rot_base, moment)
        else:
            force, moment = force @ rot_tool.T, moment @ rot_tool.T
        f_next, m_next = -force, -moment
    p_next = np.broadcast_to(pos_tool, (samples, 3))

    # Backward pass, hand -> base (eqs. 3, 4).
    tau = np.empty((samples, n))
    forces = np.empty((samples, n, 3))
    moments = np.empty((samples, n, 3))
    for i in range(n - 1, -1, -1):
        joint = chain.joints[i]
        c, m, inertia = joint.com_m, joint.mass_kg, joint.inertia_kgm2
        # eq. 4: f_{i-1,i} = f_{i,i+1} + m_i a_ci - m_i g
        f = f_next + m * (acc_com[i] - g_local[i])
        r_prev_c = np.broadcast_to(c, (samples, 3))  # joint i's origin -> COM i
        r_next_c = c - p_next  # joint i+1's origin (or the tool's) -> COM i
        iw = omega[i] @ inertia.T
        # eq. 3: M_{i-1,i} = M_{i,i+1} - r_{i,ci} x f_{i,i+1} + r_{i-1,ci} x f_{i-1,i}
        #                    + I_i wdot + w x (I_i w)
        mom = (m_next - np.cross(r_next_c, f_next) + np.cross(r_prev_c, f)
               + alpha[i] @ inertia.T + np.cross(omega[i], iw))
        forces[:, i], moments[:, i] = f, mom
        # Without friction the drive carries the load component along the joint axis.
        tau[:, i] = (mom if joint.kind == 'revolute' else f) @ joint.axis
        f_next, m_next, p_next = _apply(rel_rot[i], f), _apply(rel_rot[i], mom), rel_pos[i]
    return NewtonEulerResult(tau=tau, joint_forces=forces, joint_moments=moments,
                             rotations=np.stack(rot_all, axis=1))


def torque(chain: Chain, q, qd, qdd, wrench=None, frame: str = 'tool') -> np.ndarray:
    """Joint torques (N m), shape (N, n), or (n,) for one sample given as 1-D arrays."""
    tau = inverse_dynamics(chain, q, qd, qdd, wrench, frame).tau
    return tau[0] if np.ndim(q) == 1 else tau
