#!/usr/bin/env python3
"""What a robot would record running an excitation bag: a synthetic bag for `rv12l identify`.

    .venv/bin/python scripts/record_synthetic.py EXCITE_BAG -o RECORDED_BAG [--seed N] [--arm-nominal]

The trajectory on /joint_trajectory of EXCITE_BAG (from `rv12l excite -o`) is sampled as the
node and joint_trajectory_controller sample it (trajectory.TrajectorySampler), and the
ground-truth robot of rv12l_dynamics.identification.synthetic (masses, centres of mass,
inertias and the payload changed from the nominal model, Coulomb and viscous friction) gives
the drive torques; /joint_states carries position, velocity and effort with white noise
(SensorNoise: 2e-5 rad, 2e-3 rad/s, 0.2-3 N m per joint) at --rate Hz. --arm-nominal keeps
the arm's links nominal (only the payload and friction differ: for --payload-only).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
import sys

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from rv12l_dynamics.engine.messages import trajectory_data  # noqa: E402
from rv12l_dynamics.engine.trajectory import TrajectorySampler  # noqa: E402
from rv12l_dynamics.identification.synthetic import ground_truth, record_bag  # noqa: E402
from rv12l_dynamics.robot.model import RobotModel  # noqa: E402


def read_trajectory(bag: Path):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.msgtype == 'trajectory_msgs/msg/JointTrajectory']
        for c, _, raw in reader.messages(connections=conns):
            return trajectory_data(reader.deserialize(raw, c.msgtype))
    sys.exit(f'{bag}: no trajectory_msgs/msg/JointTrajectory')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('excitation', type=Path)
    ap.add_argument('-o', '--output', type=Path, required=True)
    ap.add_argument('--seed', type=int, default=0, help='seed of the sensor noise')
    ap.add_argument('--rate', type=float, default=250.0, help='joint_states rate, Hz')
    ap.add_argument('--arm-nominal', action='store_true', help='only the payload and friction differ')
    args = ap.parse_args()
    robot = RobotModel.default()
    traj = read_trajectory(args.excitation)
    sampler = TrajectorySampler(robot.joint_names)
    q0 = np.asarray(traj.positions[0], dtype=float)
    # the motion's clock starts at the first state: the trajectory starts then
    sampler.set(dataclasses.replace(traj, start_time_s=0.0), 0.0, (q0, None, None))

    def motion(t_s: float):
        s = sampler.sample(t_s)
        return s.q_rad.copy(), s.qd_rad_s.copy(), s.qdd_rad_s2.copy()

    truth = ground_truth(robot, arm_changed=not args.arm_nominal)
    duration = float(traj.time_from_start_s[-1])
    path = record_bag(truth, robot.joint_names, motion, duration, args.output, rate_hz=args.rate, seed=args.seed)
    print(f'{path}: {duration:g} s of joint_states with efforts at {args.rate:g} Hz; true payload '
          f'{truth.payload.mass_kg:g} kg at {truth.payload.com_m} m')
    return 0


if __name__ == '__main__':
    sys.exit(main())
