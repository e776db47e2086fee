"""The annotated trajectory for joint_trajectory_controller at several rates: its points and
bytes, the time to make it, and how far JTC's linear interpolation of the efforts between
its points strays from the RNEA torque along the node's spline (sampled at --check-hz)."""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from rv12l_dynamics import paper
from rv12l_dynamics.engine.annotate import annotate
from rv12l_dynamics.engine.messages import encode_joint_trajectory
from rv12l_dynamics.engine.trajectory import JointTrajectoryData, TrajectorySampler, validate
from rv12l_dynamics.planning.planner import plan_joint, plan_seam
from rv12l_dynamics.robot.dynamics import InverseDynamics
from rv12l_dynamics.robot.model import RobotModel


def _long(robot: RobotModel, seconds: float) -> JointTrajectoryData:
    move = plan_joint(robot, np.radians([10, 30, 20, -15, 40, 5]), np.radians([60, -10, 45, 40, -20, 90]), seconds, 0.001)
    return JointTrajectoryData(robot.joint_names, 1000.0, move.t_s, move.q, move.qd, move.qdd)


def _cases(robot: RobotModel) -> dict[str, JointTrajectoryData]:
    seam = plan_seam(robot, *paper.SEAM_START, *paper.SEAM_END, paper.SEAM_DURATION_S, paper.SEAM_DT_S,
                     with_torques=False, detect=False)
    sparse = plan_joint(robot, np.radians([10, 30, 20, -15, 40, 5]), np.radians([60, -10, 45, 40, -20, 90]), 2.0, 0.1)
    return {f'paper seam ({len(seam.t_s)} points at {1 / paper.SEAM_DT_S:g} Hz)':
            JointTrajectoryData(robot.joint_names, 1000.0, seam.t_s, seam.q, seam.qd, seam.qdd),
            f'joint move (2 s, {len(sparse.t_s)} points at 10 Hz)':
            JointTrajectoryData(robot.joint_names, 1000.0, sparse.t_s, sparse.q, sparse.qd, sparse.qdd)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rates', type=float, nargs='+', default=[0.0, 50.0, 100.0, 250.0, 500.0, 1000.0],
                        help='annotation rates, Hz (0: the received points only)')
    parser.add_argument('--check-hz', type=float, default=5000.0, help='where the error is looked at, Hz')
    parser.add_argument('--long-s', type=float, default=99.9,
                        help='then the time to annotate a joint move of this many seconds given at 1 kHz (0: skip)')
    args = parser.parse_args()
    print(f'load average {os.getloadavg()[0]:.2f}')
    robot = RobotModel.default()
    dyn = InverseDynamics(robot)
    for label, traj in _cases(robot).items():
        checked = validate(traj, robot.joint_names, 1000.0)
        sampler = TrajectorySampler(robot.joint_names)
        sampler.set(checked, 1000.0 + checked.time_from_start_s[0],
                    (checked.positions[0], checked.velocities[0], checked.accelerations[0]))
        t_check = np.arange(checked.time_from_start_s[0], checked.time_from_start_s[-1], 1.0 / args.check_hz)
        exact = dyn.torque_batch(*sampler.sample_many(1000.0 + t_check))
        print(f'{label}: error of the linearly interpolated effort against RNEA at {args.check_hz:g} Hz')
        print(f'{"rate Hz":>8} {"points":>7} {"MB":>6} {"make ms":>8} {"max err N m":>12} {"rms err N m":>12}')
        for rate in args.rates:
            t0 = time.perf_counter()
            ann = annotate(dyn, checked, rate, received_stamp_s=0.0)
            raw = encode_joint_trajectory(ann)
            made_ms = (time.perf_counter() - t0) * 1e3
            t_pts = ann.time_from_start_ns * 1e-9
            linear = np.column_stack([np.interp(t_check, t_pts, ann.effort[:, j]) for j in range(robot.nq)])
            err = linear - exact
            print(f'{rate:8g} {len(t_pts):7d} {len(raw) / 1e6:6.3f} {made_ms:8.1f} '
                  f'{np.max(np.abs(err)):12.4g} {np.sqrt(np.mean(err ** 2)):12.4g}')

    if args.long_s > 0:
        traj = _long(robot, args.long_s)
        checked = validate(traj, robot.joint_names, 1000.0)
        t0 = time.perf_counter()
        ann = annotate(dyn, checked, 100.0, received_stamp_s=0.0)
        raw = encode_joint_trajectory(ann)
        print(f'{args.long_s:g} s joint move given at 1 kHz ({len(traj.time_from_start_s)} points): annotated '
              f'and encoded in {time.perf_counter() - t0:.2f} s, {len(ann.time_from_start_ns)} points, '
              f'{len(raw) / 1e6:.1f} MB; load average {os.getloadavg()[0]:.2f}')


if __name__ == '__main__':
    main()
