"""Inverse kinematics: every branch, closed form (OPW) where the URDF allows, else numeric."""

from __future__ import annotations

from dataclasses import dataclass, field
import itertools
import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import InputError, Rv12lError
from rv12l_dynamics.robot.kinematics import Kinematics

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.robot.model import RobotModel

TWO_PI = 2.0 * math.pi
_GEOM_TOL = 1e-6
"""Tolerance (m, or unit-vector components) for the URDF to count as OPW-shaped."""
_FK_TOL = 1e-9
"""Largest OPW-vs-Pinocchio forward kinematics mismatch (m, rad) accepted."""
_LIMIT_TOL = 1e-9
"""Slack (rad) on joint limits, so a solution exactly at a limit is kept."""

Branch = tuple[str, str, str]
"""(shoulder 'front'|'back', elbow 'up'|'down', wrist 'noflip'|'flip')."""

ALL_BRANCHES: tuple[Branch, ...] = tuple(itertools.product(('front', 'back'), ('up', 'down'), ('noflip', 'flip')))


class IKError(Rv12lError):
    """Inverse kinematics cannot answer."""


class UnreachableError(IKError, ValueError):
    """The pose is outside the workspace: no joint vector reaches it, limits aside."""


class OutOfLimitsError(IKError, ValueError):
    """The pose is reachable, but only by joint vectors outside the joint limits."""


def branch_label(branch: Branch) -> str:
    """Short label of a branch, e.g. 'front/up/noflip'."""
    return '/'.join(branch)


@dataclass(frozen=True)
class IKSolution:
    """One inverse-kinematics solution.

    Attributes:
        q: joint vector (rad), model joint order, within limits unless asked otherwise.
        branch: (shoulder, elbow, wrist) of the arm configuration.
        solver: 'opw' (closed form) or 'numeric' (damped least squares).
        turns: per joint, how many whole turns (2 pi) were added to the principal value
            (joint_4 and joint_6 of the RV12L range over more than one turn).
    """

    q: np.ndarray
    branch: Branch
    solver: str
    turns: tuple[int, ...] = ()

    @property
    def label(self) -> str:
        return branch_label(self.branch)

    def as_dict(self) -> dict:
        return {'q_rad': self.q.tolist(), 'q_deg': np.degrees(self.q).tolist(), 'branch': self.label,
                'solver': self.solver, 'turns': list(self.turns)}


@dataclass(frozen=True)
class OPWParameters:
    """Ortho-parallel basis + spherical wrist geometry (Brandstoetter et al. 2014), in m and rad.

    Joint i of the model: q_i = (theta_i + offsets[i]) * sign_corrections[i], where theta are
    the OPW angles (all positive about the base-aligned axes, arm upright at theta = 0).
    `tool_rotation` is the tool frame's constant rotation relative to the OPW flange frame.
    """

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    offsets: tuple[float, ...]
    sign_corrections: tuple[float, ...]
    tool_rotation: np.ndarray = field(repr=False)

    def as_dict(self) -> dict:
        return {'a1': self.a1, 'a2': self.a2, 'b': self.b, 'c1': self.c1, 'c2': self.c2, 'c3': self.c3,
                'c4': self.c4, 'offsets': list(self.offsets), 'sign_corrections': list(self.sign_corrections)}


def fewest_turns_first(solution: IKSolution) -> tuple[int, float]:
    """Which of one branch's solutions to prefer (a joint a whole turn apart): the fewest
    whole turns added to the principal values, then the smallest joint values (rad)."""
    return sum(abs(t) for t in solution.turns), float(np.sum(np.abs(solution.q)))


class NotOPWError(IKError):
    """The URDF's chain is not of the ortho-parallel basis + spherical wrist form."""


def derive_opw_parameters(robot: RobotModel) -> OPWParameters:
    """Read the OPW parameters off a robot's chain at q = 0 (joint axes and origins).

    Raises:
        NotOPWError: the chain is not 6 revolute joints of OPW shape, or the derived
            parameters do not reproduce Pinocchio's forward kinematics.
    """
    if robot.nq != 6:
        raise NotOPWError(f'OPW needs 6 joints, the chain has {robot.nq}')
    model = robot.pin_model
    for jid in range(1, model.njoints):
        if not model.joints[jid].shortname().startswith('JointModelR'):
            raise NotOPWError(f'joint {model.names[jid]!r} is not revolute')
    kin = Kinematics(robot)
    q0 = np.zeros(6)
    jac = kin.jacobian(q0)
    pin.framesForwardKinematics(model, kin.data, q0)
    rb, pb = kin._base_r, kin._base_p
    pts = [rb.T @ (kin.data.oMi[j].translation - pb) for j in range(1, 7)]
    axes = [jac[3:, i] / np.linalg.norm(jac[3:, i]) for i in range(6)]
    p_tool, r_tool = kin.fk_pr(q0)

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise NotOPWError(f'URDF chain is not OPW-shaped: {what}')

    ez, ey = np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])
    s1 = math.copysign(1.0, axes[0][2])
    need(np.linalg.norm(axes[0] - s1 * ez) < _GEOM_TOL, 'joint 1 axis is not the base z axis')
    need(math.hypot(pts[0][0], pts[0][1]) < _GEOM_TOL, 'joint 1 axis does not pass through the base origin')
    u2 = axes[1]
    need(abs(u2[2]) < _GEOM_TOL, 'joint 2 axis is not horizontal')
    # The arm plane at q = 0 may be turned about z: that angle becomes joint 1's offset.
    phi = math.atan2(-u2[0], u2[1])
    if abs(phi) > math.pi / 2 + 1e-12:
        phi -= math.copysign(math.pi, phi)
    rz = pin.rpy.rotate('z', -phi)
    pts = [rz @ p for p in pts]
    axes = [rz @ u for u in axes]
    p_tool = rz @ p_tool
    s2 = math.copysign(1.0, axes[1][1])
    a1, c1 = float(pts[1][0]), float(pts[1][2])
    s3 = math.copysign(1.0, axes[2][1])
    need(np.linalg.norm(axes[2] - s3 * ey) < _GEOM_TOL, 'joint 3 axis is not parallel to joint 2')
    dx, dz = pts[2][0] - a1, pts[2][2] - c1
    c2 = math.hypot(dx, dz)
    theta2 = math.atan2(dx, dz)
    u4 = axes[3]
    need(abs(u4[1]) < _GEOM_TOL, 'joint 4 axis is not perpendicular to joint 3')
    s5 = math.copysign(1.0, axes[4][1])
    need(np.linalg.norm(axes[4] - s5 * ey) < _GEOM_TOL, 'joint 5 axis is not parallel to joint 3 at q = 0')
    # Wrist centre: where the joint 4 and joint 5 axes meet.
    w = _closest_point(pts[3], u4, pts[4], axes[4])
    need(w is not None, 'joint 4 and joint 5 axes are parallel')
    pw, gap = w
    need(gap < _GEOM_TOL, f'joint 4 and joint 5 axes miss each other by {gap:.3g} m (no spherical wrist)')
    best = None
    for theta in (math.atan2(u4[0], u4[2]), math.atan2(-u4[0], -u4[2])):
        ex, ez3 = pw[0] - pts[2][0], pw[2] - pts[2][2]
        a2 = math.cos(theta) * ex - math.sin(theta) * ez3
        c3 = math.sin(theta) * ex + math.cos(theta) * ez3
        if best is None or c3 > best[2]:
            best = (theta, a2, c3)
    theta23, a2, c3 = best
    fwd = np.array([math.sin(theta23), 0.0, math.cos(theta23)])
    s4 = math.copysign(1.0, u4 @ fwd)
    s6 = math.copysign(1.0, axes[5] @ fwd)
    need(np.linalg.norm(axes[5] - s6 * fwd) < _GEOM_TOL, 'joint 6 axis is not along joint 4 at q = 0')
    need(np.linalg.norm(np.cross(pts[5] - pw, fwd)) < _GEOM_TOL, 'joint 6 axis misses the wrist centre')
    rel = p_tool - pw
    c4 = float(rel @ fwd)
    need(np.linalg.norm(rel - c4 * fwd) < _GEOM_TOL, 'the tool origin is not on the joint 6 axis')
    b = float(pw[1])
    flange0 = pin.rpy.rotate('z', phi) @ pin.rpy.rotate('y', theta23)
    params = OPWParameters(
        a1=a1, a2=float(a2), b=b, c1=c1, c2=c2, c3=float(c3), c4=c4,
        offsets=(-phi, -theta2, theta2 - theta23, 0.0, 0.0, 0.0),
        sign_corrections=(s1, s2, s3, s4, s5, s6),
        tool_rotation=flange0.T @ r_tool)
    _check_opw_fk(params, kin)
    return params


def _closest_point(p1, u1, p2, u2):
    """Midpoint of the closest points of two lines and their distance, None if parallel."""
    n = np.cross(u1, u2)
    nn = n @ n
    if nn < 1e-12:
        return None
    d = p2 - p1
    t1 = np.cross(d, u2) @ n / nn
    t2 = np.cross(d, u1) @ n / nn
    x1, x2 = p1 + t1 * u1, p2 + t2 * u2
    return 0.5 * (x1 + x2), float(np.linalg.norm(x1 - x2))


def opw_forward(p: OPWParameters, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Tool (position m, rotation) relative to the base of model joint vector q (rad)."""
    th = [q[i] * p.sign_corrections[i] - p.offsets[i] for i in range(6)]
    psi3 = math.atan2(p.a2, p.c3)
    k = math.hypot(p.a2, p.c3)
    cx1 = p.c2 * math.sin(th[1]) + k * math.sin(th[1] + th[2] + psi3) + p.a1
    cz1 = p.c2 * math.cos(th[1]) + k * math.cos(th[1] + th[2] + psi3) + p.c1
    r1 = pin.rpy.rotate('z', th[0])
    c = r1 @ np.array([cx1, p.b, cz1])
    rot = pin.rpy.rotate
    rf = r1 @ rot('y', th[1] + th[2]) @ rot('z', th[3]) @ rot('y', th[4]) @ rot('z', th[5])
    return c + p.c4 * rf[:, 2], rf @ p.tool_rotation


def _check_opw_fk(params: OPWParameters, kin: Kinematics) -> None:
    rng = np.random.default_rng(12345)
    for _ in range(25):
        q = rng.uniform(-math.pi, math.pi, 6)
        p_pin, r_pin = kin.fk_pr(q)
        p_opw, r_opw = opw_forward(params, q)
        err = max(float(np.linalg.norm(p_pin - p_opw)), float(np.linalg.norm(r_pin - r_opw)))
        if err > _FK_TOL:
            raise NotOPWError(f'derived OPW parameters miss the URDF forward kinematics by {err:.3g}')


def _acos(x: float) -> float:
    # Rounding at the workspace boundary can push |x| just past 1.
    if x > 1.0:
        return 0.0 if x < 1.0 + 1e-10 else math.nan
    if x < -1.0:
        return math.pi if x > -1.0 - 1e-10 else math.nan
    return math.acos(x)


def opw_inverse(p: OPWParameters, pos: np.ndarray, rot: np.ndarray) -> list[tuple[np.ndarray, Branch]]:
    """All (up to 8) closed-form solutions of a tool pose, principal joint values, unlimited.

    The ortho-parallel-basis solution: the wrist centre fixes joints 1-3 (two shoulder
    choices, two elbow choices each), then R_arm^T R_flange = Rz(t4) Ry(t5) Rz(t6) fixes the
    wrist (two choices of the sign of t5).
    """
    rf = rot @ p.tool_rotation.T
    c = pos - p.c4 * rf[:, 2]
    rho2 = c[0] * c[0] + c[1] * c[1] - p.b * p.b
    if rho2 < 0.0:
        return []
    nx1 = math.sqrt(rho2) - p.a1
    t1_base = math.atan2(c[1], c[0])
    t1_off = math.atan2(p.b, nx1 + p.a1)
    dz = c[2] - p.c1
    kappa2 = p.a2 * p.a2 + p.c3 * p.c3
    kappa = math.sqrt(kappa2)
    c2sq = p.c2 * p.c2
    psi3 = math.atan2(p.a2, p.c3)
    arms = []
    for shoulder, t1, horiz, sign_h in (('front', t1_base - t1_off, nx1, 1.0),
                                        ('back', t1_base + t1_off - math.pi, nx1 + 2.0 * p.a1, -1.0)):
        s_sq = horiz * horiz + dz * dz
        s = math.sqrt(s_sq)
        if s < 1e-12:
            continue
        g2 = _acos((s_sq + c2sq - kappa2) / (2.0 * s * p.c2))
        g3 = _acos((s_sq - c2sq - kappa2) / (2.0 * p.c2 * kappa))
        if math.isnan(g2) or math.isnan(g3):
            continue
        lean = sign_h * math.atan2(horiz, dz)
        for bend in (1.0, -1.0):
            t2 = lean - bend * g2
            t3 = bend * g3 - psi3
            # Elbow 'up': the elbow lies above the shoulder-wrist line (bend toward the reach).
            elbow = 'up' if (bend > 0) == (shoulder == 'front') else 'down'
            arms.append((shoulder, elbow, t1, t2, t3))
    out = []
    for shoulder, elbow, t1, t2, t3 in arms:
        r_arm = pin.rpy.rotate('z', t1) @ pin.rpy.rotate('y', t2 + t3)
        m = r_arm.T @ rf
        sin5 = math.hypot(m[0, 2], m[1, 2])
        t5 = math.atan2(sin5, m[2, 2])
        if sin5 > 1e-12:
            t4 = math.atan2(m[1, 2], m[0, 2])
            t6 = math.atan2(m[2, 1], -m[2, 0])
        else:
            # Wrist singular (t5 = 0): only t4 + t6 is defined; put it all on t6.
            t4, t6 = 0.0, math.atan2(m[1, 0], m[0, 0])
        # Wrist 'noflip' means the model's joint 5 value >= 0 (the URDF's own sign), as for
        # the numeric solver; the OPW angle t5 >= 0 maps to it through the sign correction.
        up, down = ('noflip', 'flip') if p.sign_corrections[4] > 0 else ('flip', 'noflip')
        for wrist, (w4, w5, w6) in ((up, (t4, t5, t6)), (down, (t4 + math.pi, -t5, t6 + math.pi))):
            th = (t1, t2, t3, w4, w5, w6)
            q = np.array([(th[i] + p.offsets[i]) * p.sign_corrections[i] for i in range(6)])
            out.append((np.mod(q + math.pi, TWO_PI) - math.pi, (shoulder, elbow, wrist)))
    return out


class IKSolver:
    """Every inverse-kinematics solution of a tool pose (relative to the base frame).

    Uses the closed-form OPW solution when the URDF fits its form (checked at
    construction by a forward-kinematics round trip), else a damped-least-squares solver
    seeded for every branch. `solver` says which ('opw' or 'numeric').
    """

    def __init__(self, robot: RobotModel, force_numeric: bool = False) -> None:
        self.robot = robot
        self.kin = Kinematics(robot)
        self.lower = robot.limits.lower_rad
        self.upper = robot.limits.upper_rad
        self.opw: OPWParameters | None = None
        self.not_opw_reason = 'numeric solver forced'
        if not force_numeric:
            try:
                self.opw = derive_opw_parameters(robot)
            except NotOPWError as err:
                self.not_opw_reason = str(err)
        self.solver = 'opw' if self.opw is not None else 'numeric'

    # -- raw solutions ---------------------------------------------------------------------

    def raw_solutions(self, pose: np.ndarray, seeds: Sequence[np.ndarray] = ()) -> list[tuple[np.ndarray, Branch]]:
        """Solutions of a 4x4 pose, principal values, joint limits ignored."""
        pos, rot = pose[:3, 3], pose[:3, :3]
        if self.opw is not None:
            return opw_inverse(self.opw, pos, rot)
        return self._numeric(pos, rot, seeds)

    def expand_turns(self, q: np.ndarray) -> list[tuple[np.ndarray, tuple[int, ...]]]:
        """Every 2 pi shift of each joint that stays within the limits (empty if none)."""
        per_joint = []
        for i, v in enumerate(q):
            k_lo = math.ceil((self.lower[i] - _LIMIT_TOL - v) / TWO_PI)
            k_hi = math.floor((self.upper[i] + _LIMIT_TOL - v) / TWO_PI)
            if k_hi < k_lo:
                return []
            per_joint.append(range(k_lo, k_hi + 1))
        out = []
        for ks in itertools.product(*per_joint):
            out.append((q + TWO_PI * np.asarray(ks, dtype=float), tuple(int(k) for k in ks)))
        return out

    def solve(self, pose: np.ndarray, within_limits: bool = True, seeds: Sequence[np.ndarray] = (),
              raise_if_empty: bool = True) -> list[IKSolution]:
        """All solutions of a 4x4 tool pose (m), relative to the base frame.

        With `within_limits`, every 2 pi multiple that fits the limits is a separate
        solution (joint_4 and joint_6 of the RV12L). Ordered by branch, then turns.

        Raises (when `raise_if_empty`):
            UnreachableError: no solution at all; OutOfLimitsError: none within limits.
        """
        pose = _pose(pose)
        raw = self.raw_solutions(pose, seeds)
        if not raw and raise_if_empty:
            p = pose[:3, 3]
            raise UnreachableError(f'pose at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m is out of reach '
                                   f'(solver {self.solver})')
        if not within_limits:
            return [IKSolution(q, br, self.solver, (0,) * len(q)) for q, br in raw]
        out = []
        for q, br in raw:
            for qq, turns in self.expand_turns(q):
                out.append(IKSolution(qq, br, self.solver, turns))
        if not out and raise_if_empty:
            raise OutOfLimitsError(f'pose is reachable only outside the joint limits '
                                   f'({len(raw)} solutions, all outside)')
        return out

    def solve_xyz_aot_deg(self, xyz_m: Sequence[float], aot_deg: Sequence[float], **kw) -> list[IKSolution]:
        """solve() for the paper's inputs: position (m) and A, O, T (deg)."""
        from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg

        return self.solve(pose_from_xyz_aot_deg(xyz_m, aot_deg), **kw)

    # -- numeric fallback -------------------------------------------------------------------

    def _numeric_seeds(self, pos: np.ndarray) -> list[np.ndarray]:
        lo, hi = np.maximum(self.lower, -math.pi), np.minimum(self.upper, math.pi)
        mid = 0.5 * (lo + hi)
        yaw = math.atan2(pos[1], pos[0])
        seeds = []
        for j1 in (yaw, yaw + math.pi, yaw - math.pi / 2, yaw + math.pi / 2):
            for j2, j3 in ((0.5, 0.5), (-0.5, -0.5), (1.0, -1.0), (-1.0, 1.0)):
                for j5 in (0.8, -0.8):
                    s = mid.copy()
                    s[0] = math.atan2(math.sin(j1), math.cos(j1))
                    if len(s) >= 6:
                        s[1], s[2], s[4] = j2, j3, j5
                    seeds.append(s)
        return seeds

    def _numeric(self, pos: np.ndarray, rot: np.ndarray, seeds: Sequence[np.ndarray] = ()) -> list[tuple[np.ndarray, Branch]]:
        found: list[tuple[np.ndarray, Branch]] = []
        for seed in list(seeds) + self._numeric_seeds(pos):
            q = self.numeric_from(pos, rot, np.asarray(seed, dtype=float))
            if q is None:
                continue
            q = np.mod(q + math.pi, TWO_PI) - math.pi
            if any(np.max(np.abs(np.mod(q - f + math.pi, TWO_PI) - math.pi)) < 1e-5 for f, _ in found):
                continue
            found.append((q, self.geometric_branch(q)))
        return found

    def numeric_from(self, pos: np.ndarray, rot: np.ndarray, seed: np.ndarray, iters: int = 200,
                     tol: float = 1e-10, damping: float = 1e-3) -> np.ndarray | None:
        """Damped least squares from a seed (rad); None when it does not converge."""
        q = seed.copy()
        lam2 = damping * damping
        for _ in range(iters):
            p, r = self.kin.fk_pr(q)
            err = np.concatenate([pos - p, pin.log3(rot @ r.T)])
            if float(err @ err) < tol * tol:
                return q
            jac = self.kin.jacobian(q)
            q = q + jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
        return None

    def geometric_branch(self, q: np.ndarray) -> Branch:
        """Branch label of a joint vector from the arm's shape (see `geometric_branch`)."""
        return geometric_branch(self.kin.model, self.kin.data, q)


def geometric_branch(model: pin.Model, data: pin.Data, q: np.ndarray) -> Branch:
    """Branch label of a joint vector from the arm's shape: the one naming of branches that
    the numeric solver, the planner and the jump detector (node, replay) share.

    Shoulder: the wrist (joint 5 origin) ahead of or behind joint 1 along the arm's
    facing; elbow: joint 3 above or below the joint 2 to wrist line; wrist: sign of q5.
    Runs forward kinematics into `data` (its joint placements are overwritten).
    """
    pin.forwardKinematics(model, data, q)
    o = [data.oMi[j].translation for j in (1, 2, 3, 5)]
    r1 = data.oMi[1].rotation
    w1 = r1.T @ (o[3] - o[0])
    shoulder = 'front' if w1[0] >= 0.0 else 'back'
    s, e, w = (r1.T @ (x - o[0]) for x in o[1:])
    h = 1.0 if shoulder == 'front' else -1.0
    cross = h * (w[0] - s[0]) * (e[2] - s[2]) - (w[2] - s[2]) * h * (e[0] - s[0])
    elbow = 'up' if cross > 0.0 else 'down'
    wrist = 'noflip' if q[4] >= 0.0 else 'flip'
    return shoulder, elbow, wrist


def _pose(pose) -> np.ndarray:
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise InputError(f'pose must be a finite 4x4 homogeneous transform, got shape {arr.shape}')
    r = arr[:3, :3]
    if np.linalg.norm(r.T @ r - np.eye(3)) > 1e-6 or np.linalg.det(r) < 0:
        raise InputError('pose rotation is not a proper rotation matrix')
    return arr
