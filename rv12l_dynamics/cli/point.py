"""`rv12l point`: the paper's example 3.3.1 as a command, torques at one instant."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from rv12l_dynamics.cli.common import SIGMA_MIN_NOTE, DefaultsHelpFormatter, add_robot_options, robot_from_args, to_radians
from rv12l_dynamics.cli.poses import add_pose_options, describe_pose, pose_of_args, pose_record, reexpressed_note
from rv12l_dynamics.errors import InputError, Rv12lError


class SingularPoseError(Rv12lError):
    """The hand pose puts an IK solution at or near a singularity: J^-1 v is undefined."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'point', help='joint torques and their eq. 2 breakdown at one instant',
        description='Joint torques at one instant (the paper\'s example 3.3.1). Either joint '
                    'values (--q, --qd, --qdd), or the paper\'s hand inputs: a pose (--pose X Y Z '
                    'A O T or --quat), twist (--twist) and acceleration (--accel); then inverse '
                    'kinematics gives q for each branch, qd = J^-1 v and qdd = J^-1 (a - Jdot qd). '
                    'Prints q, qd, qdd, tau and the eq. 2 breakdown (inertial, Coriolis + '
                    'centrifugal, gravity, external). Angles are typed in degrees (deg, deg/s, '
                    'deg/s^2) unless --radians is given; JSON is SI (rad). With --pose/--quat and '
                    'no --branch, one row per IK branch (JSON: a list of objects, one per branch, '
                    'each with its branch label and solver).',
        formatter_class=DefaultsHelpFormatter)
    joints = p.add_argument_group('joint state (one route)')
    joints.add_argument('--q', type=float, nargs='+', metavar='Q', help='joint positions, deg')
    joints.add_argument('--qd', type=float, nargs='+', metavar='QD',
                        help='joint velocities, deg/s (default: zeros)')
    joints.add_argument('--qdd', type=float, nargs='+', metavar='QDD',
                        help='joint accelerations, deg/s^2 (default: zeros)')
    hand = p.add_argument_group('hand state (the other route, the paper\'s inputs; base axes, tool0 origin)')
    add_pose_options(hand)
    hand.add_argument('--twist', type=float, nargs=6, metavar=('VX', 'VY', 'VZ', 'WX', 'WY', 'WZ'),
                      help='hand linear velocity (m/s) and angular velocity (deg/s) (default: at rest)')
    hand.add_argument('--accel', type=float, nargs=6, metavar=('AX', 'AY', 'AZ', 'BX', 'BY', 'BZ'),
                      help='hand linear acceleration (m/s^2) and angular acceleration (deg/s^2) '
                           '(default: zeros)')
    hand.add_argument('--branch', metavar='LABEL',
                      help='IK branch SHOULDER/ELBOW/WRIST, e.g. front/down/noflip (see `rv12l ik`); '
                           'default: every branch, one row each (joint values principal, in '
                           '-180..180 deg, where the limits allow)')
    p.add_argument('--radians', action='store_true',
                   help='read every typed angle as rad (--q/--qd/--qdd, A O T, the angular parts of '
                        '--twist/--accel)')
    wrench = p.add_argument_group('tool wrench (exerted by the environment on the torch)')
    wrench.add_argument('--wrench', type=float, nargs=6, metavar=('FX', 'FY', 'FZ', 'NX', 'NY', 'NZ'),
                        help='force (N) and moment about the tool origin (N m)')
    wrench.add_argument('--wrench-frame', choices=('base', 'tool'), default='base',
                        help='axes the wrench is given in')
    add_robot_options(p)
    p.add_argument('--json', action='store_true', help='print JSON (SI units, radians)')
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    hand_route = args.pose is not None or args.quat is not None
    if hand_route:
        if args.q is not None or args.qd is not None or args.qdd is not None:
            raise InputError('give either joint values (--q/--qd/--qdd) or a hand pose (--pose/--quat), not both')
        return run_pose(args)
    for opt, val in (('--twist', args.twist), ('--accel', args.accel), ('--branch', args.branch)):
        if val is not None:
            raise InputError(f'{opt} needs a hand pose (--pose or --quat); with --q give --qd/--qdd instead')
    return run_joints(args)


def run_joints(args: argparse.Namespace) -> int:
    from rv12l_dynamics.robot.dynamics import InverseDynamics

    robot = robot_from_args(args)
    n = robot.nq
    degrees = not args.radians
    if args.q is None:
        raise InputError('--q is required (one value per joint: ' + ', '.join(robot.joint_names)
                         + '), or a hand pose with --pose X Y Z A O T / --quat')
    q = robot.joint_vector('--q', to_radians(args.q, degrees))
    qd = robot.joint_vector('--qd', to_radians(args.qd, degrees) if args.qd else [0.0] * n)
    qdd = robot.joint_vector('--qdd', to_radians(args.qdd, degrees) if args.qdd else [0.0] * n)
    from rv12l_dynamics.robot.kinematics import Kinematics

    terms = with_friction(robot, InverseDynamics(robot).terms(q, qd, qdd, args.wrench, args.wrench_frame), qd)
    _refuse_non_finite(robot, terms)
    tool_pose = Kinematics(robot).fk(q)
    _warn_outside_limits(robot, q, degrees)
    if args.json:
        rec = _record(robot, q, qd, qdd, terms, args)
        rec['tool_pose'] = dict(frame=robot.tool_link, relative_to=robot.base_link, **pose_record(tool_pose))
        print(json.dumps(rec))
        return 0
    print_table(robot.joint_names, q, qd, qdd, terms)
    if robot.friction is not None:
        print('friction of the identified model (in tau, not in the breakdown), N m: '
              + ' '.join(f'{v:.3f}' for v in terms.tau - _rigid(terms)))
    print(f'tool pose ({robot.tool_link} in {robot.base_link}) {describe_pose(tool_pose)}')
    _print_wrench(args, robot)
    return 0


def _refuse_non_finite(robot, terms, where: str = '') -> None:
    """InputError naming the first joint and term that overflowed (a typed 1e200 deg/s): NaN
    torques printed with exit 0 read as a result, and NaN is not JSON."""
    for term in ('tau', 'inertial', 'coriolis_centrifugal', 'gravity', 'external'):
        values = np.asarray(getattr(terms, term), dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            j = robot.joint_names[bad[0]]
            raise InputError(f'{where}the torques are not finite ({term} of {j} is {values[bad[0]]}): the speeds, '
                             'accelerations or wrench typed overflow the dynamics; check their units (deg/s, deg/s^2, '
                             'N, N m) and size')


def _warn_outside_limits(robot, q: np.ndarray, degrees: bool) -> None:
    """Torques are computed anywhere, but a q beyond the joint limits is usually a typo (or
    radians typed as degrees): said on stderr, the output unchanged."""
    lo, hi = robot.limits.lower_rad, robot.limits.upper_rad
    for j, v, a, b in zip(robot.joint_names, q, lo, hi):
        if not a - 1e-6 <= v <= b + 1e-6:  # URDFs give limits to 6 decimals of a radian
            unit, f = ('deg', math.degrees) if degrees else ('rad', float)
            print(f'warning: {j} = {f(v):g} {unit} is outside its limits [{f(a):g}, {f(b):g}] {unit}',
                  file=sys.stderr)


def _rigid(terms) -> np.ndarray:
    return terms.inertial + terms.coriolis_centrifugal + terms.gravity + terms.external


def with_friction(robot, terms, qd: np.ndarray):
    """The terms with tau plus the joint friction of an identified model (robot.friction, as
    torque_node adds it), the breakdown left the rigid-body one."""
    if robot.friction is None:
        return terms
    import dataclasses

    from rv12l_dynamics.robot.friction import friction_torque

    return dataclasses.replace(terms, tau=terms.tau + friction_torque(qd, *robot.friction))


def _record(robot, q, qd, qdd, terms, args) -> dict:
    return {
        'joint_names': list(robot.joint_names),
        'q': q.tolist(), 'qd': qd.tolist(), 'qdd': qdd.tolist(),
        'tau': terms.tau.tolist(), 'terms': terms.as_dict(),
        'friction': None if robot.friction is None else (terms.tau - _rigid(terms)).tolist(),
        'wrench': list(args.wrench or [0.0] * 6), 'wrench_frame': args.wrench_frame,
    }


def _hand_vector(name: str, values, radians: bool) -> np.ndarray:
    if values is None:
        return np.zeros(6)
    v = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(v)):
        raise InputError(f'{name} values must be finite numbers')
    if not radians:
        v[3:] = np.radians(v[3:])
    return v


def select_solutions(solutions, branch: str | None):
    """One solution per branch (fewest whole turns added), or the one of `branch`."""
    from rv12l_dynamics.robot.ik import ALL_BRANCHES, branch_label, fewest_turns_first

    labels = [branch_label(b) for b in ALL_BRANCHES]
    if branch is not None and branch not in labels:
        raise InputError(f'--branch must be one of {", ".join(labels)}; got {branch!r}')
    best: dict[str, object] = {}
    for s in solutions:
        key = fewest_turns_first(s)
        if s.label not in best or key < best[s.label][0]:
            best[s.label] = (key, s)
    chosen = [best[lab][1] for lab in labels if lab in best]
    if branch is not None:
        chosen = [s for s in chosen if s.label == branch]
        if not chosen:
            raise InputError(f'branch {branch} has no solution of this pose within the joint limits '
                             f'(available: {", ".join(best)})')
    return chosen


def run_pose(args: argparse.Namespace) -> int:
    from rv12l_dynamics.robot.dynamics import InverseDynamics
    from rv12l_dynamics.robot.ik import IKSolver
    from rv12l_dynamics.robot.kinematics import Kinematics, SingularityError

    robot = robot_from_args(args)
    pose = pose_of_args(args, args.radians)
    twist = _hand_vector('--twist', args.twist, args.radians)
    accel = _hand_vector('--accel', args.accel, args.radians)
    solver = IKSolver(robot)
    chosen = select_solutions(solver.solve(pose), args.branch)
    kin, dyn = Kinematics(robot), InverseDynamics(robot)
    records = []
    rates = {}
    for sol in chosen:
        try:
            rates[sol.label] = kin.joint_rates(sol.q, twist, accel)
        except SingularityError as err:
            rates[sol.label] = err
    singular = [s for s in chosen if isinstance(rates[s.label], SingularityError)]
    if singular:
        sol = singular[0]
        fine = [s.label for s in chosen if not isinstance(rates[s.label], SingularityError)]
        which = (f'every IK solution of this pose is singular; e.g. branch {sol.label}' if not fine
                 else f'branch {sol.label}')
        hint = f'; not singular: --branch {" | ".join(fine)}' if fine else ''
        raise SingularPoseError(f'{which}: {rates[sol.label]}{hint} (--q gives the torques at a joint '
                                'vector without J^-1)')
    for sol in chosen:
        qd, qdd = rates[sol.label]
        terms = with_friction(robot, dyn.terms(sol.q, qd, qdd, args.wrench, args.wrench_frame), qd)
        _refuse_non_finite(robot, terms, f'branch {sol.label}: ')
        rec = _record(robot, sol.q, qd, qdd, terms, args)
        rec.update(branch=sol.label, solver=sol.solver, turns=list(sol.turns),
                   closeness=kin.closeness(sol.q).as_dict(),
                   pose=pose.tolist(), twist=twist.tolist(), accel=accel.tolist())
        records.append((sol, terms, rec))
    if args.json:
        out = [r for _, _, r in records]
        print(json.dumps(out[0] if args.branch is not None else out))
        return 0
    print(f'hand pose {describe_pose(pose)}')
    note = reexpressed_note(args.pose[3:], pose, args.radians) if args.pose is not None else None
    if note:
        print(note)
    print(f'hand twist v = ({_fmt(twist[:3])}) m/s, w = ({_fmt(np.degrees(twist[3:]))}) deg/s; '
          f'acceleration ({_fmt(accel[:3])}) m/s^2, ({_fmt(np.degrees(accel[3:]))}) deg/s^2')
    if args.branch is not None:
        sol, terms, rec = records[0]
        c = rec['closeness']
        print(f'branch {sol.label} (solver {sol.solver}); sigma_min {c["sigma_min"]:.4g}, '
              f'condition number {c["condition_number"]:.4g} (sigma_min: {SIGMA_MIN_NOTE})')
        print_table(robot.joint_names, sol.q, np.asarray(rec['qd']), np.asarray(rec['qdd']), terms)
    else:
        n = robot.nq
        print(f'{len(records)} IK branches within limits (solver {solver.solver}); --branch LABEL for '
              'joint rates and the eq. 2 breakdown of one')
        print(f'{"branch":<18}' + ''.join(f'{"q" + str(i + 1) + " deg":>9}' for i in range(n))
              + '  ' + ''.join(f'{"tau" + str(i + 1) + " N m":>10}' for i in range(n)) + f'{"sigma_min":>10}')
        for sol, terms, rec in records:
            print(f'{sol.label:<18}' + ''.join(f'{math.degrees(v):>9.2f}' for v in sol.q) + '  '
                  # (+ 0.0: a -1e-13 N m is printed 0.0, not -0.0)
                  + ''.join(f'{round(v, 1) + 0.0:>10.1f}' for v in terms.tau.tolist())
                  + f'{rec["closeness"]["sigma_min"]:>10.4f}')
        print(f'(sigma_min: {SIGMA_MIN_NOTE})')
    _print_wrench(args, robot)
    return 0


def _fmt(values) -> str:
    return ', '.join(f'{v:g}' for v in np.round(values, 6))


def _print_wrench(args, robot) -> None:
    print(f'wrench ({args.wrench_frame} axes, N and N m): '
          + (' '.join(f'{w:g}' for w in args.wrench) if args.wrench else 'none')
          + f'; payload {robot.payload.mass_kg:g} kg on {robot.tool_link}')


def print_table(names, q, qd, qdd, terms) -> None:
    header = (f'{"joint":<10}{"q deg":>10}{"qd deg/s":>10}{"qdd deg/s2":>11}{"tau N m":>11}'
              f'{"inertial N m":>14}{"cor+cent N m":>14}{"gravity N m":>14}{"external N m":>14}')
    print(header)
    for i, name in enumerate(names):
        print(f'{name:<10}{math.degrees(q[i]):>10.3f}{math.degrees(qd[i]):>10.3f}'
              f'{math.degrees(qdd[i]):>11.3f}{terms.tau[i]:>11.3f}{terms.inertial[i]:>14.3f}'
              f'{terms.coriolis_centrifugal[i]:>14.3f}{terms.gravity[i]:>14.3f}'
              f'{terms.external[i]:>14.3f}')
