"""`rv12l point`: the paper's example 3.3.1 as a command, torques at one instant."""

from __future__ import annotations

import argparse
import json
import math

from rv12l_dynamics.cli.common import add_robot_options, robot_from_args, to_radians
from rv12l_dynamics.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'point', help='joint torques and their eq. 2 breakdown at one instant',
        description='Joint torques at one instant (the paper\'s example 3.3.1): from joint '
                    'positions, velocities and accelerations and a tool wrench, print q, qd, '
                    'qdd, tau and the eq. 2 breakdown (inertial, Coriolis + centrifugal, '
                    'gravity, external). Joint values are typed in degrees (deg, deg/s, '
                    'deg/s^2) unless --radians is given.',
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    joints = p.add_argument_group('joint state')
    joints.add_argument('--q', type=float, nargs='+', metavar='Q', help='joint positions, deg')
    joints.add_argument('--qd', type=float, nargs='+', metavar='QD',
                        help='joint velocities, deg/s (default: zeros)')
    joints.add_argument('--qdd', type=float, nargs='+', metavar='QDD',
                        help='joint accelerations, deg/s^2 (default: zeros)')
    joints.add_argument('--radians', action='store_true',
                        help='read --q/--qd/--qdd as rad, rad/s, rad/s^2')
    wrench = p.add_argument_group('tool wrench (exerted by the environment on the torch)')
    wrench.add_argument('--wrench', type=float, nargs=6, metavar=('FX', 'FY', 'FZ', 'NX', 'NY', 'NZ'),
                        help='force (N) and moment about the tool origin (N m)')
    wrench.add_argument('--wrench-frame', choices=('base', 'tool'), default='base',
                        help='axes the wrench is given in')
    add_robot_options(p)
    p.add_argument('--json', action='store_true', help='print JSON (SI units, radians)')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.dynamics import InverseDynamics

    robot = robot_from_args(args)
    n = robot.nq
    degrees = not args.radians
    if args.q is None:
        raise InputError('--q is required (one value per joint: ' + ', '.join(robot.joint_names) + ')')
    q = robot.joint_vector('--q', to_radians(args.q, degrees))
    qd = robot.joint_vector('--qd', to_radians(args.qd, degrees) if args.qd else [0.0] * n)
    qdd = robot.joint_vector('--qdd', to_radians(args.qdd, degrees) if args.qdd else [0.0] * n)
    terms = InverseDynamics(robot).terms(q, qd, qdd, args.wrench, args.wrench_frame)
    if args.json:
        print(json.dumps({
            'joint_names': list(robot.joint_names),
            'q': q.tolist(), 'qd': qd.tolist(), 'qdd': qdd.tolist(),
            'tau': terms.tau.tolist(), 'terms': terms.as_dict(),
            'wrench': list(args.wrench or [0.0] * 6), 'wrench_frame': args.wrench_frame,
        }))
        return 0
    print_table(robot.joint_names, q, qd, qdd, terms)
    print(f'wrench ({args.wrench_frame} axes, N and N m): '
          + (' '.join(f'{w:g}' for w in args.wrench) if args.wrench else 'none')
          + f'; payload {robot.payload.mass_kg:g} kg on {robot.tool_link}')
    return 0


def print_table(names, q, qd, qdd, terms) -> None:
    header = (f'{"joint":<10}{"q deg":>10}{"qd deg/s":>10}{"qdd deg/s2":>11}{"tau N m":>11}'
              f'{"inertial":>11}{"cor+cent":>11}{"gravity":>11}{"external":>11}')
    print(header)
    for i, name in enumerate(names):
        print(f'{name:<10}{math.degrees(q[i]):>10.3f}{math.degrees(qd[i]):>10.3f}'
              f'{math.degrees(qdd[i]):>11.3f}{terms.tau[i]:>11.3f}{terms.inertial[i]:>11.3f}'
              f'{terms.coriolis_centrifugal[i]:>11.3f}{terms.gravity[i]:>11.3f}'
              f'{terms.external[i]:>11.3f}')
