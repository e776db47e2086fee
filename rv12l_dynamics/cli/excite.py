"""`rv12l excite`: an excitation trajectory for `rv12l identify`, as a bag the node (or a JTC) can execute."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from rv12l_dynamics.cli.common import (DefaultsHelpFormatter, add_robot_options, check_state_rate, exit_status_epilog,
                                        robot_from_args)
from rv12l_dynamics.errors import InputError

EXCITATION_KEY = 'rv12l_excitation'
"""custom_data key of the bag: the Fourier series (JSON: q_start_rad, a, b, period_s, periods)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'excite', help='an excitation trajectory for rv12l identify (Fourier series, condition number optimised)',
        description='Make an excitation trajectory for the identification: per joint a finite Fourier series '
                    '(--harmonics of 1/--period) that starts and ends at rest at --start, kept within the '
                    'URDF position limits less --clearance, --speed-scale of the URDF speed limits and '
                    '--max-acc, checked on a fine grid, with coefficients optimised (SLSQP) for the condition '
                    'number of the identification\'s base regressor (inertial and friction parameters) over a '
                    'period. The limits are the only obstacles it knows: check the motion against the cell '
                    '(fixtures, the floor, cables) before running it, at reduced speed first. With -o, a bag '
                    'holding it as one trajectory_msgs/JointTrajectory on /joint_trajectory (points every --dt, '
                    'positions, velocities and accelerations: torque_node, `ros2 bag play` into a stock '
                    'joint_trajectory_controller, or `rv12l replay`) and the ideal joint_states; move the '
                    'robot to --start first. Record the robot running it with `ros2 bag record /joint_states` '
                    '(efforts included) and give that bag to `rv12l identify`.',
        epilog=exit_status_epilog(damaged=False), formatter_class=DefaultsHelpFormatter)
    p.add_argument('-o', '--output', metavar='BAG', help='write the trajectory to a new bag directory')
    p.add_argument('--force', action='store_true', help='replace an existing bag at -o')
    p.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3', help='bag storage plugin')
    p.add_argument('--joints', nargs='+', metavar='J',
                   help='joints to excite, by number (1-6) or name; the others stay at --start (a payload '
                        'change needs only the wrist: --joints 4 5 6) (default: all)')
    p.add_argument('--start', type=float, nargs='+', metavar='DEG',
                   help='where the motion starts and ends, one angle per joint, deg (default: the middle of '
                        'each joint\'s range)')
    p.add_argument('--period', type=float, default=10.0, metavar='S', help='period of the Fourier series, s')
    p.add_argument('--periods', type=int, default=3, metavar='N', help='periods written to the bag')
    p.add_argument('--harmonics', type=int, default=5, metavar='L',
                   help='harmonics per joint (at most 10: the optimisation\'s memory and time grow as its square)')
    p.add_argument('--clearance', type=float, default=5.0, metavar='DEG',
                   help='stay this far inside the URDF position limits, deg')
    p.add_argument('--speed-scale', type=float, default=0.5, metavar='F',
                   help='share of the URDF speed limits the motion may use')
    p.add_argument('--max-acc', type=float, nargs='+', default=[3.0], metavar='RAD_S2',
                   help='acceleration limit, rad/s^2, one for all joints or one per joint (URDFs carry none)')
    p.add_argument('--iterations', type=int, default=30, metavar='N', help='optimiser iterations (each ~1 s)')
    p.add_argument('--seed', type=int, default=0, help='seed of the optimiser\'s random start')
    p.add_argument('--dt', type=float, default=0.02, metavar='S', help='trajectory point spacing, s')
    p.add_argument('--state-rate', type=float, default=500.0, metavar='HZ',
                   help='rate of the ideal joint_states written with -o, Hz')
    p.add_argument('--json', action='store_true', help='print JSON (SI units)')
    add_robot_options(p)
    p.set_defaults(run=run)


def _moving(robot, joints) -> np.ndarray:
    mask = np.zeros(robot.nq, dtype=bool)
    if not joints:
        mask[:] = True
        return mask
    for j in joints:
        if j in robot.joint_names:
            mask[robot.joint_names.index(j)] = True
        elif j.isdigit() and 1 <= int(j) <= robot.nq:
            mask[int(j) - 1] = True
        else:
            raise InputError(f'--joints: {j!r} is neither a joint number 1-{robot.nq} nor a joint name '
                             f'({", ".join(robot.joint_names)})')
    return mask


def run(args: argparse.Namespace) -> int:
    for name, v, low in (('--period', args.period, 0.0), ('--clearance', args.clearance, -1e-12),
                         ('--speed-scale', args.speed_scale, 0.0), ('--dt', args.dt, 0.0)):
        if not (math.isfinite(v) and v > low):
            raise InputError(f'{name} must be a positive number, got {v!r}')
    if args.speed_scale > 1.0:
        # (a typed 5 for 0.5 gave peak speeds past the URDF's on three joints, said only in the table)
        raise InputError(f'--speed-scale is the share of the URDF speed limits the motion may use: at most 1, '
                         f'got {args.speed_scale:g}')
    check_state_rate(args.state_rate)
    from rv12l_dynamics.identification.excitation import MAX_HARMONICS
    from rv12l_dynamics.planning.planner import sample_times

    if not 1 <= args.harmonics <= MAX_HARMONICS or args.periods < 1 or args.iterations < 0:
        raise InputError(f'--harmonics must be from 1 to {MAX_HARMONICS}, --periods >= 1, --iterations >= 0')
    sample_times(args.period * args.periods, args.dt)  # (the bag's points: refused here if too many)
    if not all(math.isfinite(a) and a > 0 for a in args.max_acc):
        raise InputError('--max-acc values must be positive numbers of rad/s^2')
    target = None
    if args.output:
        from rv12l_dynamics.bags.outputs import BAG, claim

        target = claim(args.output, BAG, args.force)
        for note in target.notes:
            print(f'rv12l excite: {note}', file=sys.stderr)
    robot = robot_from_args(args)
    from rv12l_dynamics.identification.excitation import ExcitationLimits, optimise
    from rv12l_dynamics.identification.parameters import Regressor

    nq = robot.nq
    lim = robot.limits
    acc = np.broadcast_to(np.asarray(args.max_acc, dtype=float), (nq,)) if len(args.max_acc) in (1, nq) else None
    if acc is None:
        raise InputError(f'--max-acc takes 1 or {nq} values, got {len(args.max_acc)}')
    clear = math.radians(args.clearance)
    limits = ExcitationLimits(lim.lower_rad + clear, lim.upper_rad - clear,
                              args.speed_scale * lim.velocity_rad_s, acc)
    if np.any(limits.lower_rad >= limits.upper_rad):
        raise InputError(f'--clearance {args.clearance:g} deg leaves no range for a joint')
    if args.start is None:
        q_start = 0.5 * (lim.lower_rad + lim.upper_rad)
    else:
        q_start = robot.joint_vector('--start (deg)', np.radians(args.start))
    moving = _moving(robot, args.joints)
    ex = optimise(Regressor(robot.pin_model), limits, q_start, moving, args.period, args.harmonics,
                  iterations=args.iterations, seed=args.seed)
    traj = ex.trajectory
    duration = args.period * args.periods
    t = sample_times(duration, args.dt)
    q, qd, qdd = traj.evaluate(t)
    written = None
    if target is not None:
        from rv12l_dynamics.bags.tracking import Recording, write_recording

        record = {'q_start_rad': q_start.tolist(), 'a': traj.a.tolist(), 'b': traj.b.tolist(),
                  'period_s': args.period, 'periods': args.periods, 'condition_number': ex.condition_number}
        written = write_recording(Recording(robot.joint_names, t, q, qd, qdd, state_rate_hz=args.state_rate),
                                  target, args.storage, custom={EXCITATION_KEY: json.dumps(record)})
    names = robot.joint_names
    excited = [names[i] for i in np.flatnonzero(moving)]
    if args.json:
        print(json.dumps({'joint_names': list(names), 'excited': excited, 'condition_number': ex.condition_number,
                          'initial_condition_number': ex.initial_condition_number, 'n_base_parameters': ex.n_base,
                          'period_s': args.period, 'periods': args.periods, 'duration_s': duration,
                          'q_start_rad': q_start.tolist(), 'q_min_rad': q.min(axis=0).tolist(),
                          'q_max_rad': q.max(axis=0).tolist(), 'peak_speed_rad_s': np.abs(qd).max(axis=0).tolist(),
                          'peak_acceleration_rad_s2': np.abs(qdd).max(axis=0).tolist(),
                          'iterations': ex.iterations, 'bag': None if written is None else str(written)}))
        return 0
    print(f'excitation of {", ".join(excited)}: {args.harmonics} harmonics of {args.period:g} s, '
          f'{args.periods} period(s) ({duration:g} s), from and back to rest at --start')
    print(f'condition number of the base regressor ({ex.n_base} parameters): {ex.condition_number:.4g} '
          f'(random start {ex.initial_condition_number:.4g}; {ex.iterations} iterations: {ex.message})')
    print(f'{"per joint":<22}' + ''.join(f'{n:>11}' for n in names))
    for title, values in (('start deg', np.degrees(q_start)), ('min deg', np.degrees(q.min(axis=0))),
                          ('max deg', np.degrees(q.max(axis=0))), ('  URDF lower deg', np.degrees(lim.lower_rad)),
                          ('  URDF upper deg', np.degrees(lim.upper_rad)),
                          ('peak speed rad/s', np.abs(qd).max(axis=0)), ('  URDF limit rad/s', lim.velocity_rad_s),
                          ('peak acc rad/s^2', np.abs(qdd).max(axis=0))):
        print(f'{title:<22}' + ''.join(f'{v:>11.2f}' for v in values))
    if written is not None:
        print(f'bag: {written} ({len(t)} trajectory points every {args.dt:g} s, joint_states at '
              f'{args.state_rate:g} Hz, {args.storage})')
    return 0
