"""Initial-configuration advisor: plan the seam from every IK branch and recommend one."""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.robot.dynamics import InverseDynamics, WrenchFrame
from rv12l_dynamics.robot.ik import IKSolver
from rv12l_dynamics.engine.jumps import Severity
from rv12l_dynamics.robot.kinematics import DEFAULT_MIN_SINGULAR_VALUE
from rv12l_dynamics.planning.planner import detector_event_dict, plan_cartesian
from rv12l_dynamics.robot.rotations import pose_from_xyz_aot_deg

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rv12l_dynamics.engine.jumps import JumpThresholds
    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.planning.planner import Trajectory


@dataclass
class BranchReport:
    """The seam planned from one initial configuration (arrays per joint, model order).

    ok: no jump along the seam: neither the planner's branch switches (`jumps`) nor an
    ERROR of the shared jump detector (`detections`, jumps.detect_all over t, q, qd, qdd,
    tau and the branch labels: the same code the node and replay run). speed_ok /
    torque_ok: peaks within the URDF's velocity and effort limits. limit_margin_rad:
    closest approach to a joint limit (rad).
    """

    index: int
    q0_rad: np.ndarray
    branch: str
    turns: tuple[int, ...]
    jumps: list[dict]
    singular_samples: int
    limit_hits: list[dict]
    limit_margin_rad: np.ndarray
    min_sigma: float
    min_sigma_time_s: float
    peak_speed_rad_s: np.ndarray
    peak_torque_nm: np.ndarray
    peak_torque_rate_nm_s: np.ndarray
    speed_ok: bool
    torque_ok: bool
    ok: bool
    detections: list[dict] = field(default_factory=list)

    @property
    def detector_errors(self) -> int:
        return sum(1 for d in self.detections if d['severity'] == 'ERROR')

    @property
    def detector_warnings(self) -> int:
        return sum(1 for d in self.detections if d['severity'] == 'WARN')

    def as_dict(self) -> dict:
        return {
            'index': self.index, 'q0': self.q0_rad.tolist(), 'q0_deg': np.degrees(self.q0_rad).tolist(),
            'branch': self.branch, 'turns': list(self.turns), 'ok': self.ok, 'jumps': self.jumps,
            'singular_samples': self.singular_samples, 'limit_hits': self.limit_hits,
            'limit_margin_rad': self.limit_margin_rad.tolist(), 'min_sigma': self.min_sigma,
            'min_sigma_time_s': self.min_sigma_time_s, 'peak_speed_rad_s': self.peak_speed_rad_s.tolist(),
            'peak_torque_nm': self.peak_torque_nm.tolist(),
            'peak_torque_rate_nm_s': self.peak_torque_rate_nm_s.tolist(),
            'speed_ok': self.speed_ok, 'torque_ok': self.torque_ok,
            'detections': self.detections, 'detector_errors': self.detector_errors,
            'detector_warnings': self.detector_warnings,
        }


@dataclass
class Advice:
    """Every branch's report, the ranking (best first) and the recommendation.

    recommended: index into `branches` of the advised start, or None (see `reason`).
    """

    branches: list[BranchReport]
    ranking: list[int]
    recommended: int | None
    reason: str
    joint_names: tuple[str, ...] = field(default=())
    solver: str = ''

    def as_dict(self) -> dict:
        return {'joint_names': list(self.joint_names), 'solver': self.solver,
                'branches': [b.as_dict() for b in self.branches], 'ranking': self.ranking,
                'recommended': self.recommended, 'reason': self.reason}

    def to_json(self, **kw) -> str:
        return json.dumps(self.as_dict(), **kw)


def _score(b: BranchReport, limits) -> tuple:
    speed_ratio = float(np.max(b.peak_speed_rad_s / limits.velocity_rad_s))
    torque_ratio = float(np.max(b.peak_torque_nm / limits.effort_nm))
    # Each joint's room to its limits along the seam, as a share of its range, worst first:
    # of starts that are otherwise alike (a wrist flip, a turn of joint 6) the one that
    # keeps furthest from the limits leaves the most room for the next seam.
    room = tuple(-round(float(r), 4) for r in np.sort(b.limit_margin_rad / (limits.upper_rad - limits.lower_rad)))
    # Jumps first (the paper's failure: the planner's branch switches, then the detector's
    # ERRORs), then hardware limits and the detector's warnings, then how gentle the seam is
    # (to 0.1 %: round-off must not decide), then the room to the limits.
    return (len(b.jumps), b.detector_errors, b.singular_samples, not b.speed_ok, not b.torque_ok,
            b.detector_warnings, round(-min(b.min_sigma, 1.0), 4), round(max(speed_ratio, torque_ratio), 3),
            room)


def branch_report(robot: RobotModel, traj: Trajectory, index: int = 0, turns: Sequence[int] = (),
                  wrench=None, wrench_frame: WrenchFrame | str = WrenchFrame.TOOL,
                  thresholds: JumpThresholds | None = None,
                  limit_warn_rad: float = math.radians(1.0), dyn: InverseDynamics | None = None) -> BranchReport:
    """Evaluate one planned seam: jumps (the planner's and the shared detector's), limit
    hits, closest approach to a singularity, per-joint peaks. Fills traj.tau (N m) with
    the wrench if it is not there yet, and traj.detections (planning.Trajectory.detect)."""
    lim = robot.limits
    if traj.tau is None:
        dyn = dyn or InverseDynamics(robot)
        traj.tau = dyn.torque_batch(traj.q, traj.qd, traj.qdd, wrench, wrench_frame)
    tau = traj.tau
    dt = np.diff(traj.t_s)[:, None]
    rate = np.abs(np.diff(tau, axis=0) / dt).max(axis=0) if len(dt) else np.zeros(robot.nq)
    margin = np.minimum(traj.q - lim.lower_rad, lim.upper_rad - traj.q)
    hits = [e.as_dict() for e in traj.events if e.cause == 'joint_limit']
    for j in np.flatnonzero(margin.min(axis=0) < limit_warn_rad):
        k = int(np.argmin(margin[:, j]))
        hits.append({'joint': robot.joint_names[j], 'time_s': float(traj.t_s[k]),
                     'margin_rad': float(margin[k, j])})
    peak_speed = np.abs(traj.qd).max(axis=0)
    peak_tau = np.abs(tau).max(axis=0)
    k_sig = int(np.argmin(traj.sigma_min))
    jumps = [e.as_dict() for e in traj.jumps]
    detections = [detector_event_dict(e) for e in traj.detect(robot, thresholds)]
    errors = any(d['severity'] == Severity.ERROR.name for d in detections)
    return BranchReport(
        index=index, q0_rad=traj.q[0].copy(), branch=traj.branches[0], turns=tuple(turns), jumps=jumps,
        singular_samples=sum(1 for e in traj.events if not e.jump), limit_hits=hits,
        limit_margin_rad=margin.min(axis=0), min_sigma=float(traj.sigma_min[k_sig]),
        min_sigma_time_s=float(traj.t_s[k_sig]), peak_speed_rad_s=peak_speed, peak_torque_nm=peak_tau,
        peak_torque_rate_nm_s=rate, speed_ok=bool(np.all(peak_speed <= lim.velocity_rad_s)),
        torque_ok=bool(np.all(peak_tau <= lim.effort_nm)), ok=not jumps and not errors,
        detections=detections)


def advise(robot: RobotModel, start_pose, end_pose, duration_s: float, dt_s: float,
           via: Sequence = (), wrench=None,
           min_singular_value: float = DEFAULT_MIN_SINGULAR_VALUE,
           limit_warn_rad: float = math.radians(1.0),
           wrench_frame: WrenchFrame | str = WrenchFrame.TOOL,
           thresholds: JumpThresholds | None = None) -> Advice:
    """Plan the seam from every IK solution of the start pose (each branch and each whole
    turn of joints 4 and 6) and rank them; poses are 4x4 (m) relative to the base.

    Each seam is also run through the shared jump detector (jumps.detect_all, with
    `thresholds`, default JumpThresholds.for_robot); a detector ERROR makes a start not ok
    and ranks it behind every start without one. `wrench` (N, N m) acts on the tool, in
    `wrench_frame` axes.

    Raises what plan_cartesian raises for the path itself (bad duration, unreachable path).
    """
    solver = IKSolver(robot)
    dyn = InverseDynamics(robot)
    lim = robot.limits
    sols = solver.solve(np.asarray(start_pose, dtype=float))
    reports = []
    for i, sol in enumerate(sols):
        traj = plan_cartesian(robot, start_pose, end_pose, duration_s, dt_s, q_start=sol.q, via=via,
                              solver=solver, min_singular_value=min_singular_value,
                              thresholds=thresholds)
        reports.append(branch_report(robot, traj, i, sol.turns, wrench, wrench_frame, thresholds,
                                     limit_warn_rad, dyn))
        reports[-1].branch = sol.label
    ranking = sorted(range(len(reports)), key=lambda i: _score(reports[i], lim))
    good = [i for i in ranking if reports[i].ok]
    if good:
        best = reports[good[0]]
        reason = (f'branch {best.branch} (start {np.round(np.degrees(best.q0_rad), 2).tolist()} deg) '
                  f'follows the seam without a jump; {len(good)} of {len(reports)} starts do')
        rec = good[0]
    else:
        causes = sorted({j['cause'] for r in reports for j in r.jumps})
        found = sorted({d['kind'] for r in reports for d in r.detections if d['severity'] == 'ERROR'})
        parts = []
        if causes:
            parts.append('planner: ' + ', '.join(causes))
        if found:
            parts.append('jump detector errors: ' + ', '.join(found))
        rec, reason = None, f'every start configuration jumps along this seam ({"; ".join(parts)})'
    return Advice(reports, ranking, rec, reason, robot.joint_names, solver.solver)


def advise_seam(robot: RobotModel, start_xyz_m: Sequence[float], start_aot_deg: Sequence[float],
                end_xyz_m: Sequence[float], end_aot_deg: Sequence[float], duration_s: float, dt_s: float,
                **kw) -> Advice:
    """advise() with the paper's inputs: positions (m) and A, O, T (deg)."""
    return advise(robot, pose_from_xyz_aot_deg(start_xyz_m, start_aot_deg),
                  pose_from_xyz_aot_deg(end_xyz_m, end_aot_deg), duration_s, dt_s, **kw)
