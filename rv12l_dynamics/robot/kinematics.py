"""Forward kinematics, Jacobians and the paper's hand-to-joint rates (section 3.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError, Rv12lError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.robot.model import RobotModel

DEFAULT_MIN_SINGULAR_VALUE = 1e-3
"""Smallest singular value of the tool Jacobian (m/rad or 1) below which the arm counts
as singular. The Jacobian mixes m/rad and rad/rad rows; 1e-3 means a 1 mm/s (or 1 mrad/s)
hand speed needs at least 1 rad/s at some joint."""


class SingularityError(Rv12lError):
    """The Jacobian is too close to singular to map hand rates to joint rates.

    Attributes:
        sigma_min: smallest singular value of J.
        condition_number: sigma_max / sigma_min (inf when sigma_min is 0).
        manipulability: sqrt(det(J J^T)).
        threshold: the sigma_min limit that was undercut.
    """

    def __init__(self, sigma_min: float, condition_number: float, manipulability: float,
                 threshold: float) -> None:
        self.sigma_min = float(sigma_min)
        self.condition_number = float(condition_number)
        self.manipulability = float(manipulability)
        self.threshold = float(threshold)
        super().__init__(
            f'the arm is at or near a singularity: smallest singular value of the tool Jacobian '
            f'{sigma_min:.3g} < {threshold:.3g} (condition number {condition_number:.3g}, '
            f'manipulability {manipulability:.3g}); joint rates would blow up')


@dataclass(frozen=True)
class Closeness:
    """How close a configuration is to a singularity (all from the singular values of J)."""

    sigma_min: float
    condition_number: float
    manipulability: float

    def as_dict(self) -> dict[str, float]:
        return {'sigma_min': self.sigma_min, 'condition_number': self.condition_number,
                'manipulability': self.manipulability}


def closeness_of(jac: np.ndarray) -> Closeness:
    """Singularity measures of a Jacobian."""
    sv = np.linalg.svd(jac, compute_uv=False)
    smin = float(sv[-1])
    return Closeness(sigma_min=smin,
                     condition_number=float(sv[0] / smin) if smin > 0.0 else float('inf'),
                     manipulability=float(np.prod(sv)))


class Kinematics:
    """Kinematics of a RobotModel relative to its base frame, with its own pin.Data.

    Poses are of a frame relative to the robot's BASE frame (not Pinocchio's world);
    twists are (v, w): linear velocity of the frame origin (m/s) then angular velocity
    (rad/s), both along the base axes. Make one instance per thread and reuse it.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.model = robot.pin_model
        self.data = self.model.createData()
        self.nq = robot.nq
        self.tool_frame_id = robot.tool_frame_id
        self._base = robot.base_frame_id
        self._zero = np.zeros(self.nq)
        # The base sits above every moving joint, so its placement is a constant.
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        self._base_r = self.data.oMf[self._base].rotation.copy()
        self._base_p = self.data.oMf[self._base].translation.copy()

    def _q(self, q) -> np.ndarray:
        return self.robot.joint_vector('q (rad)', q)

    def _frame(self, frame: str | int | None) -> int:
        if frame is None:
            return self.tool_frame_id
        if isinstance(frame, (int, np.integer)):
            return int(frame)
        return self.robot.frame_id(frame)

    def _base_rot(self) -> np.ndarray:
        return self._base_r

    def fk(self, q, frame: str | int | None = None) -> np.ndarray:
        """4x4 pose of `frame` (default tool0) relative to the base frame at q (rad)."""
        p, r = self.fk_pr(q, frame)
        out = np.eye(4)
        out[:3, :3] = r
        out[:3, 3] = p
        return out

    def fk_pr(self, q, frame: str | int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(position m, rotation 3x3) of `frame` relative to the base frame at q (rad)."""
        fid = self._frame(frame)
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        pose = self.data.oMf[fid]
        rb = self._base_r
        return rb.T @ (pose.translation - self._base_p), rb.T @ pose.rotation

    def jacobian(self, q, frame: str | int | None = None) -> np.ndarray:
        """Geometric Jacobian (6 x n) at the frame origin: rows v (m/rad) then w (rad/rad),
        along the base axes."""
        fid = self._frame(frame)
        jac = pin.computeFrameJacobian(self.model, self.data, self._q(q), fid, pin.LOCAL_WORLD_ALIGNED)
        rbt = self._base_rot().T
        out = np.empty((6, self.nq))
        out[:3] = rbt @ jac[:3]
        out[3:] = rbt @ jac[3:]
        return out

    def jdot_qd(self, q, qd, frame: str | int | None = None) -> np.ndarray:
        """Jdot(q, qd) qd (6,): the frame origin's classical acceleration with qdd = 0,
        (m/s^2, rad/s^2) along the base axes."""
        fid = self._frame(frame)
        q = self._q(q)
        qd = self.robot.joint_vector('qd (rad/s)', qd)
        pin.forwardKinematics(self.model, self.data, q, qd, self._zero)
        pin.updateFramePlacements(self.model, self.data)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, fid, pin.LOCAL_WORLD_ALIGNED)
        rbt = self._base_rot().T
        return np.concatenate([rbt @ acc.linear, rbt @ acc.angular])

    def twist(self, q, qd, frame: str | int | None = None) -> np.ndarray:
        """Frame twist (v m/s, w rad/s) along the base axes: J qd."""
        return self.jacobian(q, frame) @ self.robot.joint_vector('qd (rad/s)', qd)

    def closeness(self, q) -> Closeness:
        """Singularity measures of the tool Jacobian at q (rad)."""
        return closeness_of(self.jacobian(q))

    def manipulability(self, q) -> float:
        """Yoshikawa's manipulability sqrt(det(J J^T)) of the tool Jacobian at q (rad)."""
        return self.closeness(q).manipulability

    def condition_number(self, q) -> float:
        """sigma_max / sigma_min of the tool Jacobian at q (rad); inf when singular."""
        return self.closeness(q).condition_number

    def joint_rates(self, q, twist, accel=None, min_singular_value: float = DEFAULT_MIN_SINGULAR_VALUE
                    ) -> tuple[np.ndarray, np.ndarray]:
        """Joint velocities and accelerations of a hand motion (the paper's section 3.1).

        qd = J^-1 v and qdd = J^-1 (a - Jdot qd), with v = (v m/s, w rad/s) and
        a = (a m/s^2, wdot rad/s^2) of the tool origin along the base axes.

        Raises:
            SingularityError: sigma_min(J) < min_singular_value (the answer would blow up).
            InputError: a twist or acceleration not 6 finite numbers, or a non-square chain.
        """
        v = _six('hand twist (m/s, rad/s)', twist)
        a = np.zeros(6) if accel is None else _six('hand acceleration (m/s^2, rad/s^2)', accel)
        jac = self.jacobian(q)
        if jac.shape != (6, 6):
            raise InputError(f'hand-to-joint rates need a 6-joint chain, this one has {self.nq}')
        sv = np.linalg.svd(jac, compute_uv=False)
        if sv[-1] < min_singular_value:
            c = closeness_of(jac)
            raise SingularityError(c.sigma_min, c.condition_number, c.manipulability, min_singular_value)
        qd = np.linalg.solve(jac, v)
        qdd = np.linalg.solve(jac, a - self.jdot_qd(q, qd))
        return qd, qdd


def _six(name: str, values: Sequence[float]) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise InputError(f'{name} must be 6 finite numbers, got {values!r}')
    return arr
