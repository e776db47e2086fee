"""Standard inertial parameters, friction, the joint-torque regressor and the base parameters.

A link's standard parameters are Pinocchio's dynamic parameters (pin.Inertia.toDynamicParameters):
(m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz), kg, kg m, kg m^2, the inertia
about the joint frame's origin, in the joint frame (the frame Pinocchio attaches the link to).
The regressor's columns are the 10 parameters of each joint's link in joint order, then the
friction parameters: Coulomb (N m) and viscous (N m s/rad) per joint.

Base parameters (method): QR decomposition with column pivoting (scipy.linalg.qr) of the
regressor stacked over random samples of (q, qd, qdd) within the joint limits; the columns
whose diagonal entry of R is above a relative tolerance are the independent ones, the others
are linear combinations of them (beta = pi_b + K pi_d, K = R11^-1 R12, the regrouping).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rv12l_dynamics.robot.friction import coulomb_sign

N_INERTIAL = 10
"""Standard inertial parameters per link."""

PARAMETER_NAMES = ('m', 'mcx', 'mcy', 'mcz', 'Ixx', 'Ixy', 'Iyy', 'Ixz', 'Iyz', 'Izz')


def link_parameters(model: pin.Model) -> np.ndarray:
    """The standard parameters of every moving link, shape (nq * 10,)."""
    return np.concatenate([model.inertias[j].toDynamicParameters() for j in range(1, model.njoints)])


def parameter_labels(joint_names) -> list[str]:
    """'joint_1.m', ... then 'joint_1.fc', 'joint_1.fv' per joint: the regressor's columns."""
    return ([f'{j}.{p}' for j in joint_names for p in PARAMETER_NAMES]
            + [f'{j}.{p}' for p in ('fc', 'fv') for j in joint_names])


def pseudo_inertia_basis() -> np.ndarray:
    """(10, 4, 4): the pseudo-inertia matrix is linear in the standard parameters,
    J(pi) = sum_k pi_k B_k (pin.PseudoInertia.FromDynamicParameters of the unit vectors)."""
    return np.stack([pin.PseudoInertia.FromDynamicParameters(np.eye(N_INERTIAL)[k]).toMatrix()
                     for k in range(N_INERTIAL)])


def placement_transform(placement: pin.SE3) -> np.ndarray:
    """(10, 10) T with T @ pi = the parameters of a body of parameters pi (in its own frame)
    expressed in a frame where it sits at `placement` (pin.Inertia.se3Action is linear in pi)."""
    rng = np.random.default_rng(0)
    src = np.stack([pin.Inertia.Random().toDynamicParameters() for _ in range(N_INERTIAL)], axis=1)
    while np.linalg.cond(src) > 1e6:  # pragma: no cover - ten random inertias are independent
        src = rng.normal(size=(N_INERTIAL, N_INERTIAL))
    dst = np.stack([placement.act(pin.Inertia.FromDynamicParameters(src[:, k])).toDynamicParameters()
                    for k in range(N_INERTIAL)], axis=1)
    return dst @ np.linalg.inv(src)


class Regressor:
    """The joint-torque regressor of a model (Pinocchio's computeJointTorqueRegressor), with
    friction columns: tau = Y(q, qd, qdd) @ [pi_links, fc, fv]. Holds its own pin.Data."""

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        self.nq = model.nq
        self.n_params = self.nq * (N_INERTIAL + 2)

    def rows(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """(N, nq, n_params) for samples of shape (N, nq) (rad, rad/s, rad/s^2)."""
        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
        n, nq = q.shape
        out = np.zeros((n, nq, self.n_params))
        ni = nq * N_INERTIAL
        for i in range(n):
            out[i, :, :ni] = pin.computeJointTorqueRegressor(self.model, self.data, q[i], qd[i], qdd[i])
        idx = np.arange(nq)
        out[:, idx, ni + idx] = coulomb_sign(qd)
        out[:, idx, ni + nq + idx] = qd
        return out

    def stacked(self, q, qd, qdd) -> np.ndarray:
        """(N * nq, n_params): rows() sample after sample."""
        r = self.rows(q, qd, qdd)
        return r.reshape(-1, self.n_params)


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of the standard parameters (see the module docstring).

    Attributes:
        independent: Column indices (into the full parameter vector) of the base parameters.
        dependent: The other columns (of the columns that affect the torque at all).
        regroup: K, shape (len(independent), len(dependent)): beta = pi[independent] + K pi[dependent].
        unused: Columns that never affect the torque (all-zero in the random samples).
    """

    independent: np.ndarray
    dependent: np.ndarray
    regroup: np.ndarray
    unused: np.ndarray

    @property
    def count(self) -> int:
        return len(self.independent)

    def beta(self, pi: np.ndarray) -> np.ndarray:
        """The base parameters of a full parameter vector."""
        pi = np.asarray(pi, dtype=float)
        return pi[self.independent] + self.regroup @ pi[self.dependent]


def random_samples(lower: np.ndarray, upper: np.ndarray, velocity: np.ndarray, n: int, seed: int = 0,
                   moving: np.ndarray | None = None, q_rest: np.ndarray | None = None):
    """n random (q, qd, qdd) within the position and speed limits; joints not `moving` (a bool
    mask) held at q_rest with zero velocity and acceleration."""
    rng = np.random.default_rng(seed)
    nq = len(lower)
    q = rng.uniform(lower, upper, size=(n, nq))
    qd = rng.uniform(-velocity, velocity, size=(n, nq))
    qdd = rng.uniform(-5.0, 5.0, size=(n, nq))
    if moving is not None:
        still = ~np.asarray(moving, dtype=bool)
        q[:, still] = (np.zeros(nq) if q_rest is None else q_rest)[still]
        qd[:, still] = 0.0
        qdd[:, still] = 0.0
    return q, qd, qdd


def base_parameters(regressor: Regressor, lower, upper, velocity, n_samples: int = 200, seed: int = 0,
                    moving: np.ndarray | None = None, q_rest: np.ndarray | None = None,
                    rtol: float = 1e-8) -> BaseParameters:
    """The base parameters by pivoted QR of the regressor over random samples (module docstring).
    With `moving`, the samples move only those joints (the motion an excitation of a subset makes)."""
    from scipy.linalg import qr, solve_triangular

    w = regressor.stacked(*random_samples(np.asarray(lower), np.asarray(upper), np.asarray(velocity),
                                          n_samples, seed, moving, q_rest))
    col_norm = np.linalg.norm(w, axis=0)
    used = np.flatnonzero(col_norm > rtol * col_norm.max())
    unused = np.setdiff1d(np.arange(w.shape[1]), used)
    _, r, piv = qr(w[:, used], mode='economic', pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > rtol * diag[0]))
    indep = used[piv[:rank]]
    dep = used[piv[rank:]]
    k = solve_triangular(r[:rank, :rank], r[:rank, rank:]) if len(dep) else np.zeros((rank, 0))
    order = np.argsort(indep)
    return BaseParameters(indep[order], dep, k[order], unused)
