"""Seam planning: joint and Cartesian motions sampled in time, with branch jumps recorded."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.robot.ik import IKSolver, UnreachableError, branch_label, fewest_turns_first
from rv12l_dynamics.engine.jumps import JumpDetector, detect_all
from rv12l_dynamics.robot.kinematics import DEFAULT_MIN_SINGULAR_VALUE, Kinematics, SingularityError
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    TimeLaw = Callable[[float], tuple[float, float, float]]

    from rv12l_dynamics.engine import jumps
    from rv12l_dynamics.robot.model import RobotModel

TWO_PI = 2.0 * math.pi

START_TOL_M = 1e-3
START_TOL_RAD = math.radians(0.1)
"""How far (m, rad) a given start joint vector may miss the start pose: the paper prints
its joint vectors rounded (they reach the pose within 0.22 mm and 0.02 deg)."""


class PlanningError(Rv12lError, ValueError):
    """A motion that cannot be planned: bad duration or step, bad start, unreachable path."""


class StartConfigurationError(PlanningError):
    """The given start joint vector does not put the tool at the start pose."""


@dataclass(frozen=True)
class JumpEvent:
    """Where the joint path could not continue its branch smoothly.

    A jump is a step between two samples that the node's jump detector classifies
    (JumpDetector.classify_step, as the node classifies a trajectory's points on receipt):
    the same definition, the same thresholds, so that the planner flags a step exactly
    where the node would.

    Attributes:
        time_s: time of the sample after the jump (s); index: that sample's index.
        q_before, q_after: joint vectors (rad) of the samples either side.
        jump_rad: q_after - q_before per joint (rad).
        cause: 'joint_limit', 'unreachable' (the branch ceases to exist), 'singularity' (the
            node's singularity measures), or 'speed' (a step beyond the jump thresholds elsewhere).
        jump: False for a singular sample reached smoothly (joint rates damped there).
        branch_before, branch_after: branch labels either side.
        detail: a sentence for people (which joint, how close to singular).
        kind, severity: the detector's classification of the step (jumps.JumpKind value,
            Severity name), '' for a singular sample.
    """

    time_s: float
    index: int
    q_before: np.ndarray
    q_after: np.ndarray
    jump_rad: np.ndarray
    cause: str
    jump: bool
    branch_before: str
    branch_after: str
    detail: str
    sigma_min: float = math.nan
    kind: str = ''
    severity: str = ''

    def as_dict(self) -> dict:
        return {'time_s': self.time_s, 'index': self.index, 'q_before_rad': self.q_before.tolist(),
                'q_after_rad': self.q_after.tolist(), 'jump_rad': self.jump_rad.tolist(),
                'jump_deg': np.degrees(self.jump_rad).tolist(), 'cause': self.cause, 'jump': self.jump,
                'branch_before': self.branch_before, 'branch_after': self.branch_after,
                'sigma_min': self.sigma_min, 'detail': self.detail, 'kind': self.kind,
                'severity': self.severity}


@dataclass
class Trajectory:
    """A sampled joint trajectory: arrays of shape (N, n), model joint order.

    Attributes:
        t_s: sample times (s), q (rad), qd (rad/s), qdd (rad/s^2).
        branches: branch label per sample; events: jumps and singular samples.
        sigma_min: smallest singular value of the tool Jacobian per sample.
        solver: the IK solver that answered ('opw', 'numeric', or 'joint' for joint motion).
        tau: joint torques (N m) once computed (`with_torques`).
        detections: the shared jump detector's events (jumps.JumpEvent) once run (`detect`):
            the planner's `events` say why the path left its branch; the detector says what
            a controller (the node, replay) would see in the motion and its torques.
    """

    t_s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joint_names: tuple[str, ...]
    branches: list[str]
    events: list[JumpEvent] = field(default_factory=list)
    sigma_min: np.ndarray | None = None
    solver: str = 'joint'
    tau: np.ndarray | None = None
    detections: list[jumps.JumpEvent] | None = None

    @property
    def jumps(self) -> list[JumpEvent]:
        return [e for e in self.events if e.jump]

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def with_torques(self, robot: RobotModel, wrench=None, frame='tool') -> Trajectory:
        """Fill `tau` (N m) by RNEA along the samples (InverseDynamics.torque_batch), plus the
        friction of an identified model (robot.friction); `wrench` (N, N m) on the tool in
        `frame` axes ('tool' or 'base')."""
        from rv12l_dynamics.robot.dynamics import InverseDynamics

        self.tau = InverseDynamics(robot).torque_batch(self.q, self.qd, self.qdd, wrench, frame)
        if robot.friction is not None:  # an identified model's, as torque_node adds it
            from rv12l_dynamics.robot.friction import friction_torque

            self.tau = self.tau + friction_torque(self.qd, *robot.friction)
        return self

    def detect(self, robot: RobotModel, thresholds: jumps.JumpThresholds | None = None) -> list[jumps.JumpEvent]:
        """Run the shared jump detector (jumps.detect_all, the node's and replay's code) over
        t, q, qd, qdd, tau (when computed) and the branch labels; stores and returns the events."""
        self.detections = detect_all(robot, self.t_s, self.q, self.qd, self.qdd, self.tau, self.branches,
                                     thresholds)
        return self.detections

    def as_dict(self, samples: bool = True) -> dict:
        out = {'joint_names': list(self.joint_names), 'solver': self.solver, 'n_samples': len(self.t_s),
               'duration_s': self.duration_s, 'events': [e.as_dict() for e in self.events]}
        if self.detections is not None:
            out['detections'] = [detector_event_dict(e) for e in self.detections]
        if samples:
            out.update(t_s=self.t_s.tolist(), q_rad=self.q.tolist(), qd_rad_s=self.qd.tolist(),
                       qdd_rad_s2=self.qdd.tolist(), branches=self.branches)
            if self.tau is not None:
                out['tau_nm'] = self.tau.tolist()
        return out


def detector_event_dict(event: jumps.JumpEvent) -> dict:
    """A jump detector event as JSON-ready SI values (kind, joint, time, severity, ...)."""
    return {'kind': event.kind.value, 'joint': event.joint, 'time_s': float(event.t_s), 'index': int(event.index),
            'severity': event.severity.name, 'magnitude': float(event.magnitude),
            'threshold': float(event.threshold), 'unit': event.unit, 'cause': event.cause}


def quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 and its tau derivatives."""
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2)
    return s, ds, dds


MAX_STEPS = 1_000_000
"""The most time steps a plan may have: 1000 s at 1 ms (minutes of IK and dynamics solves)."""


def sample_times(duration_s: float, dt_s: float) -> np.ndarray:
    """0, dt, 2 dt, ..., duration (s); the last step is shorter if dt does not divide it."""
    duration_s, dt_s = float(duration_s), float(dt_s)
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise PlanningError(f'duration must be a positive number of seconds, got {duration_s!r}')
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise PlanningError(f'time step dt must be a positive number of seconds, got {dt_s!r}')
    if dt_s > duration_s:
        raise PlanningError(f'time step dt ({dt_s} s) is longer than the duration ({duration_s} s)')
    steps = duration_s / dt_s
    if not steps <= MAX_STEPS + 1e-9:  # (also an infinite ratio)
        raise PlanningError(f'{duration_s:g} s at a step of {dt_s:g} s is {steps:.4g} steps, more than the '
                            f'{MAX_STEPS} a plan may have (each sample is an IK and a dynamics solve): '
                            'take a larger dt')
    n = math.ceil(steps - 1e-9)
    t = np.arange(n + 1) * dt_s
    t[-1] = duration_s
    return t


def _segments(n_seg: int, duration_s: float, segment_durations_s) -> np.ndarray:
    if segment_durations_s is None:
        return np.full(n_seg, duration_s / n_seg)
    d = np.asarray(segment_durations_s, dtype=float)
    if d.shape != (n_seg,) or not np.all(d > 0.0):
        raise PlanningError(f'segment durations must be {n_seg} positive numbers (s), got {segment_durations_s!r}')
    return d * (duration_s / d.sum())


def plan_joint(robot: RobotModel, q_start, q_end, duration_s: float, dt_s: float,
               via: Sequence = (), segment_durations_s=None) -> Trajectory:
    """Joint-space motion: quintic rest-to-rest from q_start to q_end (rad), through `via`
    joint vectors (stopping at each), sampled every dt_s over duration_s."""
    t = sample_times(duration_s, dt_s)
    knots = [robot.joint_vector('q_start (rad)', q_start)]
    knots += [robot.joint_vector(f'via[{i}] (rad)', v) for i, v in enumerate(via)]
    knots.append(robot.joint_vector('q_end (rad)', q_end))
    lim = robot.limits
    for i, k in enumerate(knots):
        bad = np.flatnonzero((k < lim.lower_rad - 1e-9) | (k > lim.upper_rad + 1e-9))
        if bad.size:
            raise PlanningError(f'joint knot {i} is outside the limits of ' + ', '.join(robot.joint_names[j] for j in bad))
    seg = _segments(len(knots) - 1, float(duration_s), segment_durations_s)
    bounds = np.concatenate([[0.0], np.cumsum(seg)])
    n = robot.nq
    q, qd, qdd = (np.empty((len(t), n)) for _ in range(3))
    idx = np.clip(np.searchsorted(bounds, t, side='right') - 1, 0, len(seg) - 1)
    for k, (ti, si) in enumerate(zip(t, idx)):
        tau = min(max((ti - bounds[si]) / seg[si], 0.0), 1.0)
        s, ds, dds = quintic(np.array(tau))
        delta = knots[si + 1] - knots[si]
        q[k] = knots[si] + s * delta
        qd[k] = ds / seg[si] * delta
        qdd[k] = dds / seg[si] ** 2 * delta
    solver = IKSolver(robot, force_numeric=True)
    branches = [branch_label(solver.geometric_branch(x)) for x in q]
    kin = Kinematics(robot)
    sig = np.array([kin.closeness(x).sigma_min for x in q])
    return Trajectory(t, q, qd, qdd, robot.joint_names, branches, [], sig, 'joint')


class CartesianPath:
    """Straight-line position, slerp orientation, through via poses.

    The time scaling is quintic rest-to-rest per segment unless `time_laws` says otherwise:
    one TimeLaw per segment (e.g. a retimed one), mapping the time from the segment's start
    (s) to its path position s in [0, 1], ds/dt (1/s) and d2s/dt2 (1/s^2). `at(t)` gives the pose (4x4, m), twist
    (v m/s, w rad/s) and its derivative (m/s^2, rad/s^2) along the base axes, all analytic.
    """

    def __init__(self, poses: Sequence[np.ndarray], duration_s: float, segment_durations_s=None,
                 time_laws: Sequence[TimeLaw] | None = None) -> None:
        self.poses = [np.asarray(p, dtype=float) for p in poses]
        self.seg = _segments(len(self.poses) - 1, float(duration_s), segment_durations_s)
        if time_laws is not None and len(time_laws) != len(self.seg):
            raise PlanningError(f'{len(time_laws)} time laws for {len(self.seg)} segments')
        self.time_laws = time_laws
        self.bounds = np.concatenate([[0.0], np.cumsum(self.seg)])
        # Orientation: R(s) = R0 exp(s w), so the angular velocity R0 w sdot has a fixed
        # direction in space along each segment.
        self.dp = [b[:3, 3] - a[:3, 3] for a, b in zip(self.poses, self.poses[1:])]
        self.w = [pin.log3(a[:3, :3].T @ b[:3, :3]) for a, b in zip(self.poses, self.poses[1:])]
        self.w_base = [a[:3, :3] @ w for a, w in zip(self.poses, self.w)]

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        si = int(np.clip(np.searchsorted(self.bounds, t_s, side='right') - 1, 0, len(self.seg) - 1))
        d = self.seg[si]
        if self.time_laws is not None:
            s, sd, sdd = self.time_laws[si](min(max(t_s - self.bounds[si], 0.0), d))
        else:
            tau = min(max((t_s - self.bounds[si]) / d, 0.0), 1.0)
            s, ds, dds = (float(x) for x in quintic(np.array(tau)))
            sd, sdd = ds / d, dds / (d * d)
        a = self.poses[si]
        pose = np.eye(4)
        pose[:3, :3] = a[:3, :3] @ pin.exp3(s * self.w[si])
        pose[:3, 3] = a[:3, 3] + s * self.dp[si]
        twist = np.concatenate([sd * self.dp[si], sd * self.w_base[si]])
        accel = np.concatenate([sdd * self.dp[si], sdd * self.w_base[si]])
        return pose, twist, accel


def _wrap_near(q: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """q shifted by whole turns per joint to be nearest ref (rad)."""
    return ref + np.mod(q - ref + math.pi, TWO_PI) - math.pi


def _damped(jac: np.ndarray, rhs: np.ndarray, damping: float) -> np.ndarray:
    return jac.T @ np.linalg.solve(jac @ jac.T + damping * damping * np.eye(6), rhs)


def start_solution(solver: IKSolver, start_pose: np.ndarray, q_start=None, branch: str | None = None):
    """The IK solution the motion starts from: the one nearest q_start (rad), or the
    first of `branch` ('front/up/noflip'), or the first within limits.

    Raises:
        StartConfigurationError: q_start misses the start pose (beyond START_TOL_M /
            START_TOL_RAD) or `branch` has no solution within limits.
    """
    sols = solver.solve(start_pose)
    robot = solver.robot
    if q_start is not None:
        q0 = robot.joint_vector('q_start (rad)', q_start)
        p, r = solver.kin.fk_pr(q0)
        dp = float(np.linalg.norm(p - start_pose[:3, 3]))
        dr = float(np.linalg.norm(pin.log3(start_pose[:3, :3].T @ r)))
        if dp > START_TOL_M or dr > START_TOL_RAD:
            raise StartConfigurationError(
                f'the start joint vector {np.round(np.degrees(q0), 3).tolist()} deg puts the tool '
                f'{dp * 1e3:.2f} mm and {math.degrees(dr):.3f} deg from the start pose '
                f'(tolerance {START_TOL_M * 1e3:.1f} mm, {math.degrees(START_TOL_RAD):.2f} deg): it is '
                'not a solution of the start pose')
        best = min(sols, key=lambda s: float(np.max(np.abs(s.q - q0))))
        if float(np.max(np.abs(best.q - q0))) > 0.05:
            raise StartConfigurationError('the start joint vector reaches the start pose but matches no '
                                          'solution within the joint limits')
        return best
    if branch is not None:
        mine = [s for s in sols if s.label == branch]
        if mine:  # as `rv12l point` picks a branch's solution (another one: give --initial)
            return min(mine, key=fewest_turns_first)
        raise StartConfigurationError(f'branch {branch!r} has no solution of the start pose within limits '
                                      f'(available: {sorted({s.label for s in sols})})')
    return sols[0]


def plan_cartesian(robot: RobotModel, start_pose, end_pose, duration_s: float, dt_s: float,
                   q_start=None, branch: str | None = None, via: Sequence = (),
                   segment_durations_s=None, solver: IKSolver | None = None,
                   min_singular_value: float = DEFAULT_MIN_SINGULAR_VALUE,
                   time_laws: Sequence[TimeLaw] | None = None,
                   thresholds: jumps.JumpThresholds | None = None, untimed: bool = False) -> Trajectory:
    """Cartesian motion of the tool (4x4 poses, m, relative to the base), sampled every dt_s.

    The joints follow the start branch: at each sample, the IK solution of that branch
    nearest the previous q (2 pi multiples considered). Where none continues it smoothly
    (joint limit, branch ceasing to exist, singularity), the path switches to the nearest
    feasible solution that does (else the nearest one) and, if the step to it is one, a
    JumpEvent is recorded; the jump stays in q. "Smoothly" is the node's definition: a step
    the jump detector (`thresholds`, default JumpThresholds.for_robot, the node's) does not
    classify (JumpDetector.classify_step, as the node classifies a trajectory's points).

    `time_laws`: one TimeLaw per segment instead of the quintic (then `segment_durations_s`
    gives each law's duration).

    A dt_s beyond what the detector can judge (JumpDetector.coarsest_step_s) is refused, unless
    `untimed`: a grid of path positions whose steps only the absolute threshold judges (retime's
    geometric pass).

    Joint rates are the paper's (section 3.1): qd = J^-1 v, qdd = J^-1 (a - Jdot qd), from
    the path's analytic twist v and its derivative a; damped least squares where J is
    singular (flagged as an event).

    Raises:
        PlanningError: bad duration / dt; StartConfigurationError: bad q_start or branch;
        UnreachableError: a sample of the path is out of reach for every branch.
    """
    t = sample_times(duration_s, dt_s)
    solver = solver or IKSolver(robot)
    kin = solver.kin
    poses = [_as_pose(start_pose, 'start pose')] + [_as_pose(p, f'via pose {i}') for i, p in enumerate(via)]
    poses.append(_as_pose(end_pose, 'end pose'))
    path = CartesianPath(poses, float(duration_s), segment_durations_s, time_laws)
    first = start_solution(solver, poses[0], q_start, branch)
    n, count = robot.nq, len(t)
    q, qd, qdd = (np.empty((count, n)) for _ in range(3))
    sig = np.empty(count)
    branches: list[str] = []
    events: list[JumpEvent] = []
    cur_branch = first.branch
    lower, upper = robot.limits.lower_rad, robot.limits.upper_rad

    def rates(k: int, qk: np.ndarray, twist: np.ndarray, accel: np.ndarray) -> float | None:
        try:
            qd[k], qdd[k] = kin.joint_rates(qk, twist, accel, min_singular_value)
            return None
        except SingularityError as err:
            jac = kin.jacobian(qk)
            qd[k] = _damped(jac, twist, min_singular_value)
            qdd[k] = _damped(jac, accel - kin.jdot_qd(qk, qd[k]), min_singular_value)
            return err.sigma_min

    detector = JumpDetector(robot, thresholds, history=1)
    coarsest = detector.coarsest_step_s
    if not untimed and float(np.max(np.diff(t))) > coarsest * (1.0 + 1e-9):
        raise PlanningError(f'time step dt {float(dt_s):g} s is coarser than the jump detector can judge '
                            f'({coarsest:.4g} s: beyond it the absolute jumps.position_jump_rad caps the step '
                            'a joint may make, and a joint well within its speed limit reads as a jump): '
                            f'take dt at most {coarsest:.4g} s')
    for k, tk in enumerate(t):
        pose, twist, accel = path.at(float(tk))
        if k == 0:
            qk = first.q.copy()
        else:
            prev = q[k - 1]
            dt = float(tk - t[k - 1])

            def step(qn: np.ndarray):
                return detector.classify_step(prev, qn, dt)

            seeds = (prev,) if solver.solver == 'numeric' else ()
            sols = solver.solve(pose, seeds=seeds, raise_if_empty=False)
            same = [s for s in sols if s.branch == cur_branch]
            cand = min(same, key=lambda s: float(np.max(np.abs(s.q - prev))), default=None)
            if cand is not None and step(cand.q) is None:
                qk = cand.q
            else:
                if not sols:
                    raw = solver.solve(pose, within_limits=False, seeds=seeds, raise_if_empty=False)
                    p = pose[:3, 3]
                    if not raw:
                        raise UnreachableError(f'the path leaves the workspace at t = {tk:.3f} s, '
                                               f'position ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m')
                    raise PlanningError(f'at t = {tk:.3f} s the path is reachable only outside the joint limits')
                steps = [(step(s.q), s) for s in sols]
                smooth = [s for c, s in steps if c is None]
                new = min(smooth or sols, key=lambda s: float(np.max(np.abs(s.q - prev))))
                qk = new.q
                found = next(c for c, s in steps if s is new)
                if found is not None:
                    cause, detail = _diagnose(solver, pose, seeds, cur_branch, prev, step, lower, upper,
                                              robot.joint_names, detector)
                    jump = qk - prev
                    worst = int(np.argmax(np.abs(jump)))
                    events.append(JumpEvent(
                        time_s=float(tk), index=k, q_before=prev.copy(), q_after=qk.copy(), jump_rad=jump,
                        cause=cause, jump=True, branch_before=branch_label(cur_branch), branch_after=new.label,
                        detail=f'{detail}; largest jump {math.degrees(jump[worst]):+.1f} deg on '
                               f'{robot.joint_names[worst]}',
                        sigma_min=kin.closeness(prev).sigma_min, kind=found.kind.value,
                        severity=found.severity.name))
                cur_branch = new.branch
        q[k] = qk
        singular = rates(k, qk, twist, accel)
        sig[k] = kin.closeness(qk).sigma_min
        if singular is not None:
            events.append(JumpEvent(
                time_s=float(tk), index=k, q_before=q[max(k - 1, 0)].copy(), q_after=qk.copy(),
                jump_rad=qk - q[max(k - 1, 0)], cause='singularity', jump=False,
                branch_before=branch_label(cur_branch), branch_after=branch_label(cur_branch),
                detail=f'Jacobian near singular (sigma_min {singular:.3g} < {min_singular_value:.3g}); '
                       'joint rates damped at this sample', sigma_min=singular))
        branches.append(branch_label(cur_branch))
    return Trajectory(t, q, qd, qdd, robot.joint_names, branches, events, sig, solver.solver)


def _diagnose(solver: IKSolver, pose, seeds, branch, prev, step, lower, upper, names, detector) -> tuple[str, str]:
    """Why the branch did not continue: a joint limit, the branch vanishing, a singularity
    (the node's: a measure below its leave threshold either side), or a step too fast for the
    node's jump thresholds. step(q): the detector's classification of prev -> q (None: smooth)."""
    raw = [s for s in solver.solve(pose, within_limits=False, seeds=seeds, raise_if_empty=False)
           if s.branch == branch]
    if not raw:
        return 'unreachable', f'branch {branch_label(branch)} has no solution here (edge of its workspace)'
    cont = min((_wrap_near(s.q, prev) for s in raw), key=lambda x: float(np.max(np.abs(x - prev))))
    if step(cont) is None:
        out = np.flatnonzero((cont < lower - 1e-9) | (cont > upper + 1e-9))
        if out.size:
            # (With how far past: 360.0003 deg printed as 360.0 beside a 360.0 limit read as within.)
            parts = [f'{names[j]} would need {math.degrees(cont[j]):.1f} deg, '
                     f'{math.degrees(max(lower[j] - cont[j], cont[j] - upper[j])):.2g} deg past its limit '
                     f'(limits {math.degrees(lower[j]):.1f} .. {math.degrees(upper[j]):.1f})' for j in out]
            return 'joint_limit', 'joint limit: ' + ', '.join(parts)
    th = detector.thresholds
    leave = {'jacobian_inv_cond': th.jacobian_leave, 'wrist_rad': th.wrist_leave_rad, 'elbow_rad': th.elbow_leave_rad,
             'shoulder_m': th.shoulder_leave_m}
    m = detector.measure(prev)
    near = [k.split('_')[0] for k, lim in leave.items() if k in m and m[k] < lim]
    if not near:
        near = [k.split('_')[0] for k, lim in leave.items() if k in (mc := detector.measure(cont)) and mc[k] < lim]
    if near:
        return 'singularity', (f'branch {branch_label(branch)} continues only by a step the jump detector flags, '
                               f'at the {" and ".join(near)} singularity (jacobian inverse condition number '
                               f'{m["jacobian_inv_cond"]:.3g} before the jump)')
    return 'speed', (f'branch {branch_label(branch)} continues only by a step the jump detector flags: faster than '
                     'the jump thresholds allow (position_jump_factor x the speed limits); give the seam more time')


def _as_pose(pose, name: str) -> np.ndarray:
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise PlanningError(f'{name} must be a finite 4x4 transform, got shape {arr.shape}')
    return arr


def plan_seam(robot: RobotModel, start_xyz_m: Sequence[float], start_aot_deg: Sequence[float],
              end_xyz_m: Sequence[float], end_aot_deg: Sequence[float], duration_s: float, dt_s: float,
              q_start_deg: Sequence[float] | None = None, branch: str | None = None,
              via: Sequence[tuple[Sequence[float], Sequence[float]]] = (), with_torques: bool = True,
              wrench=None, wrench_frame: str = 'tool', detect: bool = True,
              thresholds: jumps.JumpThresholds | None = None, **kw) -> Trajectory:
    """plan_cartesian with the paper's inputs: positions (m), A, O, T and q_start in degrees.

    `via` is a list of (xyz m, aot deg) pairs. Torques (N m, with `wrench` on the tool in
    `wrench_frame` axes) are filled unless with_torques is False; then, unless detect is
    False, the shared jump detector runs over the result (`Trajectory.detections`).
    """
    q0 = None if q_start_deg is None else np.radians(np.asarray(q_start_deg, dtype=float))
    traj = plan_cartesian(robot, pose_from_xyz_aot_deg(start_xyz_m, start_aot_deg),
                          pose_from_xyz_aot_deg(end_xyz_m, end_aot_deg), duration_s, dt_s,
                          q_start=q0, branch=branch,
                          via=[pose_from_xyz_aot_deg(p, a) for p, a in via], thresholds=thresholds, **kw)
    if with_torques:
        traj.with_torques(robot, wrench, wrench_frame)
    if detect:
        traj.detect(robot, thresholds)
    return traj


PLAN_STATE_RATE_HZ = 500.0
"""joint_states rate of a planned seam's bag, Hz: the node's default control rate, as the
shipped bags (scripts/make_bags.py)."""


def write_bag(traj: Trajectory, path, storage: str = 'sqlite3', state_rate_hz: float = PLAN_STATE_RATE_HZ,
              custom: dict[str, str] | None = None, wrench=None, wrench_frame: str = 'tool0'):
    """Write the seam as `ros2 bag record` would have had a robot tracked it perfectly
    (bags.tracking.write_recording): one trajectory_msgs/msg/JointTrajectory on /joint_trajectory
    logged at the bag start and taking effect 0.2 s later (Recording.start_delay_s), and
    sensor_msgs/msg/JointState on /joint_states at `state_rate_hz` (Hz) sampled from it with
    the node's own spline, 0.3 s past its end. Replayed, the bag gives the seam's torques
    and jumps; a trajectory the node refuses (e.g. over the URDF speed limit at a jump) still
    leaves the measured states, which carry the jump. `custom`: the metadata's custom_data
    (replay.PLAN_KEY: the planner's account, for the report). `wrench`: t_s from the motion's
    start -> (force N, torque N m) in `wrench_frame` (a link), logged on /tool_wrench."""
    from rv12l_dynamics.bags.tracking import Recording, write_recording

    rec = Recording(tuple(traj.joint_names), traj.t_s, traj.q, traj.qd, traj.qdd, state_rate_hz=state_rate_hz)
    if wrench is not None:
        delay = rec.start_delay_s
        rec = replace(rec, wrench=lambda t_bag_s: wrench(t_bag_s - delay), wrench_frame=wrench_frame)
    return write_recording(rec, path, storage, custom=custom)
