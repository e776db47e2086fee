"""`rv12l ik`: every inverse-kinematics solution of a hand pose, with its branch and solver."""

from __future__ import annotations

import argparse
import json
import math

from rv12l_dynamics.cli.common import DefaultsHelpFormatter, add_robot_options, robot_from_args
from rv12l_dynamics.cli.poses import (AOT_HELP, add_pose_options, describe_pose, pose_of_args, reexpressed_note,
                                      xyz_aot_pose)
from rv12l_dynamics.errors import InputError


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
    # The pose as six numbers, or as `rv12l point` takes it (--pose, --quat): a user who has just
    # typed one command types the other the same way.
    p.add_argument('aot', type=float, nargs='*', metavar='X Y Z A O T',
                   help=f'hand (tool0) pose relative to the base: {AOT_HELP} (or --pose / --quat)')
    add_pose_options(p)
    p.add_argument('--ignore-limits', action='store_true',
                   help='list the principal solutions (-180..180 deg) whether or not they are within '
                        'the joint limits')
    add_robot_options(p)
    p.add_argument('--json', action='store_true', help='print JSON (radians)')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.robot.ik import IKSolver

    typed = _typed_pose(args)
    robot = robot_from_args(args)
    pose = xyz_aot_pose('pose', typed) if typed is not None else pose_of_args(args)
    solver = IKSolver(robot)
    sols = solver.solve(pose, within_limits=not args.ignore_limits)
    lower, upper = robot.limits.lower_rad, robot.limits.upper_rad
    aot = typed if typed is not None else args.pose
    note = reexpressed_note(aot[3:], pose) if aot is not None else None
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


def _typed_pose(args: argparse.Namespace) -> list[float] | None:
    """The six positional numbers X Y Z A O T, None when the pose comes as --pose or --quat."""
    given = args.pose is not None or args.quat is not None
    if args.aot and given:
        raise InputError('give the hand pose once: X Y Z A O T, --pose X Y Z A O T or --quat X Y Z QX QY QZ QW')
    if given:
        return None
    if len(args.aot) != 6:
        raise InputError(f'a hand pose is 6 numbers, X Y Z (m) A O T (deg), got {len(args.aot)}'
                         f'{": " + " ".join(f"{v:g}" for v in args.aot) if args.aot else ""}'
                         ' (or --pose X Y Z A O T, --quat X Y Z QX QY QZ QW)')
    return list(args.aot)
