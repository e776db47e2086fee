"""How fast the seam can go: the time-optimal timing of a planned seam's path (toppra).

The path is the planner's (straight lines, slerp, through the via poses, on the start's IK
branch); only its timing changes. Each segment is retimed rest-to-rest (a via is a stop,
as in the planner) by toppra's reachability algorithm under

- the URDF's joint speed limits,
- joint acceleration limits: stated, or else the ones the jump detector holds a motion to
  (jumps.JumpThresholds.for_robot: URDF speed reached in jumps.ACCELERATION_RAMP_S), so
  that the node and replay raise no acceleration warning on the retimed seam,
- the drives' torque limits (the URDF's effort) against the package's own inverse dynamics,
  payload and the process wrench included (InverseDynamics.torque),
- a welding speed cap: the tool origin's speed along the seam, m/s (optional).

toppra's timing is bang-bang in acceleration, so its torques step where the acceleration
switches; it is averaged over a short window (DEFAULT_SMOOTH_S) so that they ramp instead.

toppra enforces its constraints at grid points. The result is therefore not trusted: it is
planned again at the output step with the planner itself (IK, qd = J^-1 v, qdd = J^-1 (a -
Jdot qd)) and evaluated with InverseDynamics; while a share of a limit is above 1, the limits
given to toppra are tightened by that share and the seam retimed again.
"""

from __future__ import annotations

from dataclasses import dataclass
import logging
import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.interpolate import CubicHermiteSpline
import toppra
from toppra import constraint as tc
from toppra.interpolator import AbstractGeometricPath

from rv12l_dynamics.engine.jumps import TORQUE_RATE_TIME_S, JumpThresholds
from rv12l_dynamics.planning.planner import PlanningError, plan_cartesian
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.kinematics import Kinematics

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.planning.planner import Trajectory
    from rv12l_dynamics.robot.ik import IKSolver
    from rv12l_dynamics.robot.model import RobotModel

# toppra logs its failures as warnings; they are reported here as one RetimeError instead.
logging.getLogger('toppra').addHandler(logging.NullHandler())

DEFAULT_GRID_POINTS = 200
"""Grid points per segment at which toppra enforces the limits."""

DEFAULT_SMOOTH_S = 2.0 * TORQUE_RATE_TIME_S
"""Smoothing window of the timing (s): a torque swing from one effort limit to the other
over it stays within the jump detector's default torque rate (effort / TORQUE_RATE_TIME_S)."""

MAX_TIGHTENINGS = 6
"""Retimes with tightened limits before giving up (a share still above 1)."""

MIN_DT_S = 5e-4
"""The finest output step (s) a retime takes: a 2 kHz control cycle, the fastest the node is
run at (it interpolates between samples). The seam is planned again at this step after every
tightening, an IK and a dynamics solve a sample: 1e-5 s on a 1.2 s seam ran past 90 s."""

SHARE_TOL = 1e-6
"""A share of a limit up to 1 + this counts as within it (rounding)."""


class RetimeError(PlanningError):
    """The seam cannot be retimed: it jumps, or the drives cannot hold it or the speed cap."""


def check_step(dt_s: float) -> None:
    """RetimeError unless dt_s (s) is a step retime takes: at least MIN_DT_S."""
    if not (math.isfinite(dt_s) and dt_s >= MIN_DT_S):
        raise RetimeError(f'the retimed seam\'s step dt (--dt) must be at least {MIN_DT_S:g} s, got {dt_s!r} (a 2 kHz '
                          'control cycle: the node interpolates between samples, and every sample is solved again '
                          'at each tightening of the limits)')


@dataclass
class Retimed:
    """A retimed seam, checked by evaluating it with the package's dynamics.

    Attributes:
        trajectory: the seam at the output step, torques (N m) filled.
        segment_durations_s: time of each segment (s).
        speed_share, torque_share: per joint, peak |qd| over the URDF velocity limit and
            peak |tau| over the URDF effort, at the output samples (at most 1).
        accel_share: per joint, peak |qdd| over its acceleration limit.
        peak_tool_speed_m_s: fastest tool origin speed along the path (m/s).
        seam_speed_m_s: the cap (m/s) or None; tightenings: retimes with tightened limits.
        accel_limit_rad_s2: the acceleration limits held (rad/s^2); smooth_s: the timing's
            smoothing window (s).
    """

    trajectory: Trajectory
    segment_durations_s: np.ndarray
    speed_share: np.ndarray
    torque_share: np.ndarray
    accel_share: np.ndarray
    peak_tool_speed_m_s: float
    seam_speed_m_s: float | None
    tightenings: int
    accel_limit_rad_s2: np.ndarray
    smooth_s: float

    @property
    def duration_s(self) -> float:
        return self.trajectory.duration_s

    def as_dict(self) -> dict:
        return {'duration_s': self.duration_s, 'segment_durations_s': self.segment_durations_s.tolist(),
                'speed_share': self.speed_share.tolist(), 'torque_share': self.torque_share.tolist(),
                'accel_share': self.accel_share.tolist(), 'accel_limit_rad_s2': self.accel_limit_rad_s2.tolist(),
                'peak_tool_speed_m_s': self.peak_tool_speed_m_s, 'seam_speed_m_s': self.seam_speed_m_s,
                'tightenings': self.tightenings, 'smooth_s': self.smooth_s}


def retime(robot: RobotModel, poses: Sequence[np.ndarray], dt_s: float, q_start=None, branch: str | None = None,
           solver: IKSolver | None = None, wrench=None, wrench_frame: str = 'tool',
           accel_limit_rad_s2=None, seam_speed_m_s: float | None = None,
           grid_points: int = DEFAULT_GRID_POINTS, thresholds=None,
           smooth_s: float = DEFAULT_SMOOTH_S) -> Retimed:
    """The fastest rest-to-rest timing of the Cartesian path through `poses` (4x4, m).

    Args:
        q_start, branch: the start configuration, as plan_cartesian takes them (rad).
        wrench: process wrench (N, N m) on the tool, in `wrench_frame` axes ('tool' or 'base').
        accel_limit_rad_s2: one number for every joint or one per joint (rad/s^2); None: the
            jump detector's acceleration thresholds.
        seam_speed_m_s: the tool origin's top speed along the path (m/s); None: no cap.
        dt_s: output sample step (s), at least MIN_DT_S.
        smooth_s: window (s) over which the time-optimal timing is averaged so that the
            torques ramp instead of stepping (_Profile); 0 for the bang-bang timing itself.
        thresholds: the jump detector's (JumpThresholds; None: the node's defaults), which
            decide where the planned path jumps (plan_cartesian).

    Raises:
        RetimeError: the path jumps, a limit cannot be held even at rest, the cap cannot be
            held, or the result still breaks a limit after MAX_TIGHTENINGS retimes;
        InputError (from the planner): bad poses or start.
    """
    check_step(dt_s)
    vlim = robot.limits.velocity_rad_s
    tau_lim = robot.limits.effort_nm
    alim = _accel_limits(robot, accel_limit_rad_s2)
    if seam_speed_m_s is not None and not (math.isfinite(seam_speed_m_s) and seam_speed_m_s > 0.0):
        raise RetimeError(f'the seam speed cap must be a positive number of m/s, got {seam_speed_m_s!r}')
    if not (math.isfinite(smooth_s) and smooth_s >= 0.0):
        raise RetimeError(f'the smoothing window must be zero or a positive number of seconds, got {smooth_s!r}')
    if int(grid_points) < 2:
        raise RetimeError(f'grid_points must be at least 2, got {grid_points!r}')
    dyn = InverseDynamics(robot)
    segments = _geometric_segments(robot, poses, int(grid_points), q_start, branch, solver, thresholds)
    if seam_speed_m_s is not None:
        for i, seg in enumerate(segments):
            _check_cap_held(robot, dyn, seg, i, len(segments), seam_speed_m_s, alim, wrench, wrench_frame)
    scale = {'speed': 1.0, 'torque': 1.0, 'accel': 1.0, 'tool': 1.0}
    for tightening in range(MAX_TIGHTENINGS + 1):
        laws, durations = [], []
        for i, seg in enumerate(segments):
            law, duration = _retime_segment(
                robot, dyn, seg, i, len(segments), vlim * scale['speed'], tau_lim * scale['torque'],
                alim * scale['accel'],
                None if seam_speed_m_s is None else seam_speed_m_s * scale['tool'], wrench, wrench_frame,
                smooth_s)
            laws.append(law)
            durations.append(duration)
        durations = np.array(durations)
        total = float(durations.sum())
        traj = plan_cartesian(robot, poses[0], poses[-1], total, min(dt_s, total), q_start=segments[0].q[0],
                              via=list(poses[1:-1]), segment_durations_s=durations, solver=solver,
                              thresholds=thresholds, time_laws=laws)
        if traj.jumps:
            j = traj.jumps[0]
            raise RetimeError(f'the retimed seam jumps at t = {j.time_s:.3f} s ({j.cause}), the path did not')
        traj.with_torques(robot, wrench, wrench_frame)
        tool_speed = float(np.max(_tool_speeds(robot, traj)))
        shares = _shares(robot, traj, alim, None if seam_speed_m_s is None else tool_speed / seam_speed_m_s)
        worst = {k: float(np.max(v)) for k, v in shares.items() if v is not None}
        if all(v <= 1.0 + SHARE_TOL for v in worst.values()):
            return Retimed(traj, durations, shares['speed'], shares['torque'], shares['accel'],
                           tool_speed, seam_speed_m_s, tightening, alim, float(smooth_s))
        for k, v in worst.items():
            if v > 1.0 + SHARE_TOL:
                scale[k] /= v * (1.0 + 1e-3)
    over = ', '.join(f'{k} {v:.3f}' for k, v in worst.items() if v > 1.0 + SHARE_TOL)
    raise RetimeError(f'the retimed seam still exceeds its limits after {MAX_TIGHTENINGS} tightenings '
                      f'(peak shares: {over}); try more grid points')


@dataclass
class _Segment:
    """One segment's path on a uniform grid of its path position s in [0, 1]: q (rad),
    dq/ds and d2q/ds2 per grid point, and the tool's path length dp/ds (m)."""

    s: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    length_m: float


def _uniform(t_s: float) -> tuple[float, float, float]:
    """The time law s = t over 1 s: the planner then gives dq/ds and d2q/ds2 as qd, qdd."""
    return t_s, 1.0, 0.0


GEOMETRIC_JUMP_FACTOR = 1e12
"""position_jump_factor of the geometric pass: its grid has no timing (s = t over 1 s), so only
the node's absolute position_jump_rad between two grid points makes a jump there; the relative
rule (factor x speed limit x dt) applies to the retimed seam, planned again at its timing."""


def _geometric_segments(robot, poses, n, q_start, branch, solver, thresholds) -> list[_Segment]:
    """Each segment's joint path from the planner itself, refusing a path that jumps (a step
    beyond the node's absolute position jump threshold, a flip: GEOMETRIC_JUMP_FACTOR)."""
    thresholds = (thresholds or JumpThresholds.for_robot(robot)).replace(position_jump_factor=GEOMETRIC_JUMP_FACTOR)
    out = []
    q0 = q_start
    for i, (a, b) in enumerate(zip(poses, poses[1:])):
        traj = plan_cartesian(robot, a, b, 1.0, 1.0 / n, q_start=q0, branch=branch if i == 0 else None,
                              solver=solver, thresholds=thresholds, time_laws=[_uniform], untimed=True)
        if traj.jumps:
            j = traj.jumps[0]
            raise RetimeError(
                f'segment {i + 1} of {len(poses) - 1}: the path jumps at {j.time_s:.0%} of the segment '
                f'({j.cause}, {j.branch_before} -> {j.branch_after}); a timing needs one smooth branch: '
                'choose another start (--advise)')
        out.append(_Segment(traj.t_s, traj.q, traj.qd, traj.qdd,
                            float(np.linalg.norm(b[:3, 3] - a[:3, 3]))))
        q0 = traj.q[-1]
    return out


class _GridPath(AbstractGeometricPath):
    """A segment's joint path as toppra's geometric path: exact at the grid points, where
    toppra evaluates its constraints; between them a cubic Hermite curve (q, dq/ds) and a
    linear d2q/ds2."""

    def __init__(self, seg: _Segment) -> None:
        self.seg = seg
        self._spline = CubicHermiteSpline(seg.s, seg.q, seg.dq, axis=0)

    @property
    def dof(self) -> int:
        return self.seg.q.shape[1]

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([self.seg.s[0], self.seg.s[-1]])

    @property
    def waypoints(self):
        return None

    def __call__(self, ss, order: int = 0) -> np.ndarray:
        ss = np.asarray(ss, dtype=float)
        if order in (0, 1):
            return self._spline(ss, order)
        if order == 2:
            cols = [np.interp(ss, self.seg.s, self.seg.ddq[:, j]) for j in range(self.dof)]
            return np.stack(cols, axis=-1)
        raise ValueError(f'path derivative of order {order} is not available')


def _tool_speed_constraint(dof: int, length_m: float, cap_m_s: float):
    """toppra constraint: the tool speed |dp/ds| ds/dt at most cap_m_s (m/s), as a bound on
    x = (ds/dt)^2 (the straight segment's dp/ds is its length)."""
    class ToolSpeed(tc.LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.dof = dof

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            xbound = np.zeros((len(gridpoints), 2))
            xbound[:, 1] = (cap_m_s / length_m) ** 2
            return None, None, None, None, None, None, xbound

    return ToolSpeed()


def _retime_segment(robot, dyn, seg: _Segment, i: int, n_seg: int, vlim, tau_lim, alim, cap_m_s,
                    wrench, wrench_frame, smooth_s: float):
    """toppra's time-optimal rest-to-rest (ds/dt, d2s/dt2) on the segment's grid, as a time law."""
    def inv_dyn(q, qd, qdd):
        return dyn.torque(q, qd, qdd, wrench, wrench_frame)

    cons = [tc.JointVelocityConstraint(vlim),
            tc.JointTorqueConstraint(inv_dyn, np.stack([-tau_lim, tau_lim], axis=1), np.zeros(robot.nq),
                                     discretization_scheme=tc.DiscretizationType.Interpolation)]
    cons.append(tc.JointAccelerationConstraint(alim, discretization_scheme=tc.DiscretizationType.Interpolation))
    if cap_m_s is not None and seg.length_m > 0.0:
        cons.append(_tool_speed_constraint(robot.nq, seg.length_m, cap_m_s))
    algo = toppra.algorithm.TOPPRA(cons, _GridPath(seg), gridpoints=seg.s, solver_wrapper='seidel')
    sdd, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None or sdd is None or not (np.all(np.isfinite(sd)) and np.all(np.isfinite(sdd))):
        raise RetimeError(_infeasible_reason(robot, dyn, seg, i, n_seg, tau_lim, wrench, wrench_frame))
    profile = _Profile(seg.s, np.maximum(sd, 0.0), smooth_s)
    return profile.law, profile.duration_s


class _Profile:
    """A segment's timing: ds/dt at the grid points with constant d2s/dt2 between them
    (toppra's own discretisation: x = (ds/dt)^2 linear in s), rest to rest.

    `law(t)` is that timing averaged over a sliding window of `smooth_s` seconds: the
    window's mean of s(t), so ds/dt and d2s/dt2 are its means too. toppra's profile is
    bang-bang in d2s/dt2, and a step in acceleration is a step in torque, which the jump
    detector reports (torque_step, torque_rate); averaged over the window, d2s/dt2 ramps
    instead, the segment taking `smooth_s` longer. The window may take a limit a little past
    toppra's; retime's check then tightens the limits.
    """

    def __init__(self, s: np.ndarray, sd: np.ndarray, smooth_s: float) -> None:
        ds = np.diff(s)
        x = sd * sd
        mean = sd[:-1] + sd[1:]
        if np.any(mean <= 0.0):
            raise RetimeError('the retimed segment stops inside (zero speed between two grid points)')
        self.s, self.sd = s, sd
        self.u = (x[1:] - x[:-1]) / (2.0 * ds)
        dt = 2.0 * ds / mean
        self.t = np.concatenate([[0.0], np.cumsum(dt)])
        # Integral of s over time up to each grid time, for the window's mean.
        area = s[:-1] * dt + 0.5 * sd[:-1] * dt**2 + self.u * dt**3 / 6.0
        self.area = np.concatenate([[0.0], np.cumsum(area)])
        self.smooth_s = float(smooth_s)
        self.duration_s = float(self.t[-1]) + self.smooth_s

    def _at(self, t_s: float) -> tuple[float, float, float, float]:
        """s, ds/dt, d2s/dt2 and the integral of s from 0, at t_s (s); at rest outside."""
        end = self.t[-1]
        if t_s <= 0.0:
            return 0.0, 0.0, 0.0, 0.0
        if t_s >= end:
            return float(self.s[-1]), 0.0, 0.0, float(self.area[-1] + self.s[-1] * (t_s - end))
        k = int(min(np.searchsorted(self.t, t_s, side='right') - 1, len(self.u) - 1))
        tau = t_s - self.t[k]
        s0, v0, u = self.s[k], self.sd[k], self.u[k]
        return (float(s0 + v0 * tau + 0.5 * u * tau * tau), float(v0 + u * tau), float(u),
                float(self.area[k] + s0 * tau + 0.5 * v0 * tau * tau + u * tau**3 / 6.0))

    def law(self, t_s: float) -> tuple[float, float, float]:
        w = self.smooth_s
        if w <= 0.0:
            return self._at(t_s)[:3]
        s1, v1, _, a1 = self._at(t_s)
        s0, v0, _, a0 = self._at(t_s - w)
        return (a1 - a0) / w, (s1 - s0) / w, (v1 - v0) / w


def _infeasible_reason(robot, dyn, seg, i, n_seg, tau_lim, wrench, wrench_frame) -> str:
    """Why toppra found no timing: a drive that cannot hold the path even at rest, if one."""
    names = robot.joint_names
    zero = np.zeros(robot.nq)
    for k in range(len(seg.s)):
        tau = dyn.torque(seg.q[k], zero, zero, wrench, wrench_frame)
        share = np.abs(tau) / tau_lim
        j = int(np.argmax(share))
        if share[j] > 1.0:
            return (f'segment {i + 1} of {n_seg}: at {seg.s[k]:.0%} of it {names[j]} needs {abs(tau[j]):.1f} N m '
                    f'at rest (gravity, payload, wrench) against its {tau_lim[j]:.1f} N m limit: no timing holds it')
    return f'segment {i + 1} of {n_seg}: toppra found no timing within the limits'


def _check_cap_held(robot, dyn, seg, i, n_seg, cap_m_s, alim, wrench, wrench_frame) -> None:
    """The welding speed must be holdable along the segment: at the cap's constant ds/dt
    (d2s/dt2 = 0), every joint's speed, acceleration and torque within its limit."""
    if seg.length_m <= 0.0:
        return
    sd = cap_m_s / seg.length_m
    lim = robot.limits
    names = robot.joint_names
    for k in range(len(seg.s)):
        qd, qdd = seg.dq[k] * sd, seg.ddq[k] * sd * sd
        checks = [('speed', np.abs(qd) / lim.velocity_rad_s),
                  ('torque', np.abs(dyn.torque(seg.q[k], qd, qdd, wrench, wrench_frame)) / lim.effort_nm)]
        checks.append(('acceleration', np.abs(qdd) / alim))
        for what, share in checks:
            j = int(np.argmax(share))
            if share[j] > 1.0:
                raise RetimeError(
                    f'--seam-speed {cap_m_s:g} m/s cannot be held: at {seg.s[k]:.0%} of segment {i + 1} of {n_seg} '
                    f'it needs {share[j]:.2f} times the {what} limit of {names[j]} (at most '
                    f'{cap_m_s / share[j] if what == "speed" else cap_m_s / math.sqrt(share[j]):.3g} m/s there)')


def _accel_limits(robot, accel_limit_rad_s2) -> np.ndarray:
    if accel_limit_rad_s2 is None:
        th = JumpThresholds.for_robot(robot).acceleration_rad_s2
        return np.array([th[n] for n in robot.joint_names])
    a = np.atleast_1d(np.asarray(accel_limit_rad_s2, dtype=float))
    if a.shape == (1,):
        a = np.full(robot.nq, a[0])
    if a.shape != (robot.nq,) or not np.all(np.isfinite(a)) or not np.all(a > 0.0):
        raise RetimeError(f'acceleration limits must be one or {robot.nq} positive numbers (rad/s^2), '
                          f'got {accel_limit_rad_s2!r}')
    return a


def _tool_speeds(robot, traj) -> np.ndarray:
    """Tool origin speed (m/s) at every sample, |J_v qd|."""
    kin = Kinematics(robot)
    return np.array([float(np.linalg.norm(kin.jacobian(q)[:3] @ qd)) for q, qd in zip(traj.q, traj.qd)])


def _shares(robot, traj, alim, tool_share: float | None) -> dict[str, np.ndarray | None]:
    """Peak share of each limit per joint (the tool's speed cap: one number, or None), on the samples."""
    lim = robot.limits
    return {'speed': np.max(np.abs(traj.qd), axis=0) / lim.velocity_rad_s,
            'torque': np.max(np.abs(traj.tau), axis=0) / lim.effort_nm,
            'accel': np.max(np.abs(traj.qdd), axis=0) / alim,
            'tool': None if tool_share is None else np.array([tool_share])}


@dataclass
class BranchTiming:
    """retime() from one start of the advisor: `retimed` when it can be timed, else `reason`."""

    index: int
    retimed: Retimed | None
    reason: str | None

    @property
    def torque_margin(self) -> float | None:
        """1 - the worst joint's peak torque share (the drives' headroom), None if not timed."""
        return None if self.retimed is None else 1.0 - float(np.max(self.retimed.torque_share))

    def as_dict(self) -> dict:
        return {'index': self.index, 'reason': self.reason, 'torque_margin': self.torque_margin,
                **({} if self.retimed is None else self.retimed.as_dict())}


def retime_branches(robot: RobotModel, poses: Sequence[np.ndarray], starts: Sequence[np.ndarray], dt_s: float,
                    **kw) -> list[BranchTiming]:
    """retime() from every start joint vector (rad; e.g. each advised branch's q0), keeping
    why a start cannot be timed (its path jumps, the cap is not held) instead of raising."""
    out = []
    for i, q0 in enumerate(starts):
        try:
            out.append(BranchTiming(i, retime(robot, poses, dt_s, q_start=q0, **kw), None))
        except RetimeError as err:
            out.append(BranchTiming(i, None, str(err)))
    return out
