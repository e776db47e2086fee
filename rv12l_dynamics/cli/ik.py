"""`rv12l ik`: every inverse-kinematics solution of a hand pose, with its branch and solver."""

from __future__ import annotations

import argparse
import json
import math

from rv12l_dynamics.cli.common import DefaultsHelpFormatter, add_robot_options, robot_from_args
from rv12l_dynamics.cli.poses import AOT_METAVAR, describe_pose, reexpressed_note, xyz_aot_pose


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'ik', help='every IK solution of a hand pose (branch label, solver, joint values)',
        description='Inverse kinematics of a hand (tool0) pose relative to the base: every '
                    'solution within the joint limits, each whole turn of a joint whose range '
                    'exceeds 360 deg listed separately. Branch labels read SHOULDER/ELBOW/WRIST '
                    '(front|back / up|down / noflip|flip); they are what `rv12l point --branch` '
                    'and `rv12l plan --branch` take. The table is in degrees, JSON in radians '
                    '(q_rad; q_deg as well).',
        formatter_class=DefaultsHelpFormatter)
    for name, what in zip(AOT_METAVAR, ('position x, m', 'position y, m', 'position z, m',
                                        'orientation A (deg): R = Rz(A) Ry(O) Rx(T)', 'orientation O, deg',
                                        'orientation T, deg')):
        p.add_argument(name.lower(), type=float, metavar=name, help=what)
    p.add_argument('--ignore-limits', action='store_true',
                   help='list the principal solutions (-180..180 deg) whether or not they are within '
                        'the joint limits')
    add_robot_options(p)
    p.add_argument('--json', action='store_true', help='print JSON (radians)')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.robot.ik import IKSolver

    robot = robot_from_args(args)
    pose = xyz_aot_pose('pose', [args.x, args.y, args.z, args.a, args.o, args.t])
    solver = IKSolver(robot)
    sols = solver.solve(pose, within_limits=not args.ignore_limits)
    lower, upper = robot.limits.lower_rad, robot.limits.upper_rad
    note = reexpressed_note([args.a, args.o, args.t], pose)
    if args.json:
        out = []
        for s in sols:
            d = s.as_dict()
            d['label'] = s.label
            d['within_limits'] = bool(((s.q >= lower - 1e-9) & (s.q <= upper + 1e-9)).all())
            out.append(d)
        print(json.dumps({'joint_names': list(robot.joint_names), 'solver': solver.solver,
                          'pose': pose.tolist(), 'solutions': out, 'note': note}))
        return 0
    print(f'hand pose {describe_pose(pose)}: {len(sols)} solutions '
          f'{"(limits ignored)" if args.ignore_limits else "within the joint limits"}, solver {solver.solver}')
    if note:
        print(note)
    print(f'{"#":>3}  {"branch":<18}' + ''.join(f'{n + " deg":>13}' for n in robot.joint_names) + '  turns')
    for i, s in enumerate(sols):
        flag = '' if ((s.q >= lower - 1e-9) & (s.q <= upper + 1e-9)).all() else '  (outside limits)'
        print(f'{i:>3}  {s.label:<18}' + ''.join(f'{math.degrees(v):>13.3f}' for v in s.q)
              + '  ' + ','.join(str(t) for t in s.turns) + flag)
    return 0
