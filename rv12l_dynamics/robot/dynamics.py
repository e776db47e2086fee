"""Inverse dynamics: feedforward joint torques with Pinocchio's RNEA, and the eq. 2 breakdown."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.robot.model import RobotModel


class WrenchFrame(str, Enum):
    """The axes a tool wrench is expressed in. The moment is always about the tool origin.

    TOOL: force and moment components along the tool frame's axes.
    BASE: components along the base frame's axes (Pinocchio's LOCAL_WORLD_ALIGNED).
    """

    TOOL = 'tool'
    BASE = 'base'


@dataclass(frozen=True)
class TorqueTerms:
    """The paper's eq. 2 split of the joint torque, N m per joint, in model joint order.

    `tau = inertial + coriolis_centrifugal + gravity + external`, where
    inertial = A(q) qdd, coriolis_centrifugal = 2 B(q)[qd qd] + C(q)[qd^2],
    gravity = D(q), external = -J(q)^T w_tool.
    """

    tau: np.ndarray
    inertial: np.ndarray
    coriolis_centrifugal: np.ndarray
    gravity: np.ndarray
    external: np.ndarray

    def as_dict(self) -> dict[str, list[float]]:
        return {
            'inertial': self.inertial.tolist(),
            'coriolis_centrifugal': self.coriolis_centrifugal.tolist(),
            'gravity': self.gravity.tolist(),
            'external': self.external.tolist(),
        }


RNEA_SLICE_SAMPLES = 512
"""Samples per Pinocchio call in torque_batch(): about 1 ms with the GIL held (2 us a sample)."""


class InverseDynamics:
    """Joint torques of a RobotModel, tau(q, qd, qdd, w_tool).

    Sign convention: `w_tool = (F, N)` is the force (N) and moment (N m, about the tool
    origin) that the environment exerts on the torch, the paper's F and N. A wrench pushing
    on the tool is resisted by the drives, so it enters as `-J^T w`.

    Holds its own Pinocchio data: make one instance per thread or loop, and reuse it.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.pin_model
        self.data = self.model.createData()
        self._tool = robot.tool_frame_id
        self._tool_joint = self.model.frames[self._tool].parentJoint
        self._tool_placement = self.model.frames[self._tool].placement
        self._base = robot.base_frame_id
        self._zero = np.zeros(robot.nq)
        # Below the diagonal of the joint-space inertia, for mass_matrix's symmetrising.
        self._lower = np.tril_indices(robot.nq, -1)
        # Whether pin.rnea hands back a view of data.tau (refilled by the next call) rather than
        # an array of its own, as Pinocchio 3's binding does (returned by value): seen on two
        # calls, so that the per-cycle torque is copied only if it must be (~0.3 us a cycle).
        first = pin.rnea(self.model, self.data, self._zero, self._zero, self._zero)
        self._rnea_aliases = bool(np.shares_memory(first, pin.rnea(self.model, self.data, self._zero,
                                                                   self._zero, self._zero)))

    def _check(self, q, qd, qdd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self.robot
        return r.joint_vector('q (rad)', q), r.joint_vector('qd (rad/s)', qd), r.joint_vector('qdd (rad/s^2)', qdd)

    def _tool_force(self, q: np.ndarray, wrench: np.ndarray, frame: WrenchFrame) -> pin.Force:
        """The wrench as a force on the tool's parent joint, in that joint's local frame."""
        force, moment = wrench[:3], wrench[3:]
        if WrenchFrame(frame) is WrenchFrame.BASE:
            pin.framesForwardKinematics(self.model, self.data, q)
            rot_base_tool = self.data.oMf[self._base].rotation.T @ self.data.oMf[self._tool].rotation
            force, moment = rot_base_tool.T @ force, rot_base_tool.T @ moment
        return self._tool_placement.act(pin.Force(force, moment))

    def _wrench(self, wrench) -> np.ndarray | None:
        if wrench is None:
            return None
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise InputError(f'tool wrench must be 6 finite numbers (Fx Fy Fz in N, Nx Ny Nz in N m), got {wrench!r}')
        return w if np.any(w) else None

    def torque(self, q, qd, qdd, wrench=None, frame: WrenchFrame | str = WrenchFrame.TOOL) -> np.ndarray:
        """Feedforward joint torques (N m) by RNEA (the paper's eqs. 3-6).

        Args:
            q: joint positions (rad), qd: velocities (rad/s), qdd: accelerations (rad/s^2).
            wrench: (Fx, Fy, Fz, Nx, Ny, Nz), N and N m, exerted on the tool; None for none.
            frame: the axes the wrench is given in (WrenchFrame).
        """
        q, qd, qdd = self._check(q, qd, qdd)
        return self._rnea(q, qd, qdd, self._wrench(wrench), frame)

    def torque_unchecked(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, wrench: np.ndarray | None = None,
                         frame: WrenchFrame | str = WrenchFrame.TOOL) -> np.ndarray:
        """torque() of float64 arrays of shape (nq,) and a wrench (6,) or None, without
        checking them (their check costs five RNEAs): for the control cycle, whose arrays are
        its own and whose result is checked for finiteness. Non-finite input gives a
        non-finite torque, never an exception."""
        return self._rnea(q, qd, qdd, wrench if wrench is not None and wrench.any() else None, frame)

    def _rnea(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, w: np.ndarray | None,
              frame: WrenchFrame | str) -> np.ndarray:
        """torque() on checked arrays and a checked wrench (None for none)."""
        tau = pin.rnea(self.model, self.data, q, qd, qdd)
        if self._rnea_aliases:
            tau = tau.copy()
        # The wrench's share is the breakdown's external term, added: the terms sum to the
        # torque exactly, and a block of samples takes the batched RNEA (terms_batch).
        return tau if w is None else tau + self._external(q, w, frame)

    def _external(self, q: np.ndarray, w: np.ndarray, frame: WrenchFrame | str) -> np.ndarray:
        """-J^T w (N m) of a checked q and a non-zero wrench."""
        return -self._jacobian(q, frame).T @ w

    def terms(self, q, qd, qdd, wrench=None, frame: WrenchFrame | str = WrenchFrame.TOOL,
              tau: np.ndarray | None = None) -> TorqueTerms:
        """The torque and its eq. 2 breakdown (N m); the four terms sum to the RNEA torque.

        tau: torque(q, qd, qdd, wrench, frame) if already computed (it is not computed again).
        """
        # Once per call: the inputs are checked here and the parts below take them as they are
        # (this runs in every control cycle).
        q, qd, qdd = self._check(q, qd, qdd)
        w = self._wrench(wrench)
        model, data = self.model, self.data
        if tau is None:
            tau = self._rnea(q, qd, qdd, w, frame)
        gravity = pin.rnea(model, data, q, self._zero, self._zero).copy()  # as terms_batch's rneaInParallel
        velocity = pin.rnea(model, data, q, qd, self._zero) - gravity
        inertial = self._symmetric(pin.crba(model, data, q)) @ qdd
        external = np.zeros(self.robot.nq) if w is None else self._external(q, w, frame)
        return TorqueTerms(tau=tau, inertial=inertial, coriolis_centrifugal=velocity,
                           gravity=gravity, external=external)

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia A(q) of eq. 2 (kg m^2), symmetric."""
        return self._symmetric(pin.crba(self.model, self.data, self.robot.joint_vector('q (rad)', q)))

    def _symmetric(self, m: np.ndarray) -> np.ndarray:
        """CRBA fills the upper triangle: a C-ordered symmetric copy (np.triu(m) + np.triu(m, 1).T)."""
        out = np.array(m, order='C')
        out[self._lower] = out.T[self._lower]
        return out

    def gravity(self, q) -> np.ndarray:
        """Gravity torques D(q) of eq. 2 (N m)."""
        return pin.computeGeneralizedGravity(self.model, self.data, self.robot.joint_vector('q (rad)', q)).copy()

    def coriolis_matrix(self, q, qd) -> np.ndarray:
        """C(q, qd) with C qd the Coriolis plus centrifugal torques, and Mdot - 2C skew."""
        q = self.robot.joint_vector('q (rad)', q)
        qd = self.robot.joint_vector('qd (rad/s)', qd)
        return pin.computeCoriolisMatrix(self.model, self.data, q, qd).copy()

    def tool_jacobian(self, q, frame: WrenchFrame | str = WrenchFrame.TOOL) -> np.ndarray:
        """Geometric Jacobian of the tool origin, rows (v, w), in tool or base-aligned axes."""
        return self._jacobian(self.robot.joint_vector('q (rad)', q), frame)

    def _jacobian(self, q: np.ndarray, frame: WrenchFrame | str) -> np.ndarray:
        """tool_jacobian() of a checked q."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        if WrenchFrame(frame) is WrenchFrame.TOOL:
            return pin.getFrameJacobian(self.model, self.data, self._tool, pin.LOCAL).copy()
        jac = pin.getFrameJacobian(self.model, self.data, self._tool, pin.LOCAL_WORLD_ALIGNED)
        rot_base_world = self.data.oMf[self._base].rotation.T
        return np.vstack([rot_base_world @ jac[:3], rot_base_world @ jac[3:]])

    def external_torque(self, q, wrench=None, frame: WrenchFrame | str = WrenchFrame.TOOL) -> np.ndarray:
        """Joint torques (N m) that hold the tool wrench: -J^T w."""
        w = self._wrench(wrench)
        if w is None:
            return np.zeros(self.robot.nq)
        return -self.tool_jacobian(q, frame).T @ w

    def torque_batch(self, q: Sequence, qd: Sequence, qdd: Sequence, wrench=None,
                     frame: WrenchFrame | str = WrenchFrame.TOOL) -> np.ndarray:
        """Torques (N m) for N samples at once: arrays of shape (N, nq), wrench (N, 6) or (6,).

        Each row is torque() of that sample, bit for bit: without a wrench the same RNEA
        through Pinocchio's rneaInParallel (one thread: an OpenMP team would hang the
        children replay_folder forks, libgomp not being fork-safe).
        """
        q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
        if q.ndim != 2 or q.shape[1] != self.robot.nq or qd.shape != q.shape or qdd.shape != q.shape:
            raise InputError(f'q, qd, qdd must all have shape (N, {self.robot.nq}), got '
                             f'{q.shape}, {qd.shape}, {qdd.shape}')
        if wrench is None and len(q) > 1 and self._pool() is not None:
            out = np.empty_like(q)
            # In slices: Pinocchio holds the GIL through a call, and 16 384 samples (a preview's
            # block) held it 16 ms of CPU, a stall of the control loop while a trajectory is
            # prepared in another thread; between two slices the GIL can change hands.
            for lo in range(0, len(q), RNEA_SLICE_SAMPLES):
                hi = min(len(q), lo + RNEA_SLICE_SAMPLES)
                part = np.zeros((self.robot.nq, hi - lo), order='F')
                pin.rneaInParallel(1, self._model_pool, np.asfortranarray(q[lo:hi].T), np.asfortranarray(qd[lo:hi].T),
                                   np.asfortranarray(qdd[lo:hi].T), part)
                out[lo:hi] = part.T
            return out
        if wrench is not None:
            wrench = np.broadcast_to(np.asarray(wrench, dtype=float), (len(q), 6))
        finite = np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1) & np.isfinite(qdd).all(axis=1)
        if not finite.all():
            i = int(np.argmin(finite))
            try:
                self._check(q[i], qd[i], qdd[i])
            except InputError as err:
                raise InputError(f'sample {i}: {err}') from None
        # Checked once for all: per sample only the RNEA (the per-call checks cost ten times it).
        out = np.empty_like(q)
        for i in range(len(q)):
            out[i] = self._rnea(q[i], qd[i], qdd[i], None if wrench is None else self._wrench(wrench[i]), frame)
        return out

    def _pool(self):
        """Pinocchio's ModelPool for the batched RNEA (made on first use), or None without one."""
        if not hasattr(self, '_model_pool'):
            try:
                self._model_pool = pin.ModelPool(self.model, 1)
            except Exception:  # noqa: BLE001 - a build without it: the plain loop
                self._model_pool = None
        return self._model_pool

    def terms_batch(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                    tau: np.ndarray | None = None, wrench: np.ndarray | None = None,
                    frame: WrenchFrame | str = WrenchFrame.TOOL) -> dict[str, np.ndarray]:
        """terms() for N samples: (N, nq) arrays 'tau', 'inertial', 'coriolis_centrifugal',
        'gravity', 'external' (N m), each row terms()' bit for bit (the same Pinocchio calls
        per sample). wrench: (N, 6) (N, N m) in `frame`, rows of zeros for none, or None.
        tau: torque_batch(q, qd, qdd, wrench, frame) if known."""
        q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
        rows, n = q.shape
        model, data = self.model, self.data
        external = np.zeros((rows, n))
        with_w = np.flatnonzero(wrench.any(axis=1)) if wrench is not None else ()
        for i in with_w:
            external[i] = self._external(q[i], wrench[i], frame)
        zero = np.zeros_like(q)
        # Rows whose qdd is +0.0 throughout (measured states): their velocity RNEA is the
        # torque's own call, and A(q) qdd is +0.0 (A's diagonal is positive), crba not needed.
        accel = (qdd.view(np.int64) != 0).any(axis=1)
        if tau is None:
            tau = self.torque_batch(q, qd, qdd)
            vel = tau.copy()
            if accel.any():
                vel[accel] = self.torque_batch(q[accel], qd[accel], zero[accel])
            tau[with_w] = tau[with_w] + external[with_w]  # _rnea's sum, row by row
        else:
            vel = self.torque_batch(q, qd, zero)
        grav = self.torque_batch(q, zero, zero)  # terms(): the RNEA at rest
        vel -= grav
        inertial = np.zeros((rows, n))
        if accel.any():
            qa = q[accel]
            mass = np.empty((len(qa), n, n))
            for qi, row in zip(qa, mass):
                row[...] = pin.crba(model, data, qi)
            lo = self._lower
            mass[:, lo[0], lo[1]] = mass.transpose(0, 2, 1)[:, lo[0], lo[1]]
            inertial[accel] = np.matmul(mass, qdd[accel][:, :, None])[:, :, 0]
        return {'tau': tau, 'inertial': inertial, 'coriolis_centrifugal': vel, 'gravity': grav,
                'external': external}
