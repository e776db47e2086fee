"""`rv12l plan`: the paper's example 3.3.2 as a command: plan a seam, find its jumps, advise a start."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

import numpy as np

from rv12l_dynamics.cli.common import (SIGMA_MIN_NOTE, DefaultsHelpFormatter, add_robot_options, check_state_rate,
                                        exit_status_epilog, robot_from_args)
from rv12l_dynamics.cli.poses import AOT_METAVAR, xyz_aot_pose
from rv12l_dynamics.errors import InputError, Rv12lError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'plan', help='plan a Cartesian seam, report its jumps and torques, advise a start branch',
        description='Plan the tool along a seam (the paper\'s example 3.3.2): straight lines between '
                    'the start, via and end poses, orientation by slerp, quintic rest-to-rest time '
                    'scaling per segment, sampled every --dt. The joints follow the IK branch of '
                    'the start configuration; where that branch cannot continue (joint limit, '
                    'singularity, edge of its workspace) the path jumps to another, and the jump '
                    'is reported with its cause. Joint rates are the paper\'s qd = J^-1 v, '
                    'qdd = J^-1 (a - Jdot qd); torques by Newton-Euler. Every seam also runs '
                    'through the jump detector that torque_node and replay use (jumps.detect_all). '
                    'Poses: X Y Z in m and the paper\'s A O T in deg, R = Rz(A) Ry(O) Rx(T). '
                    'Tables in degrees where a person reads joint positions, JSON in SI (rad, '
                    'rad/s, N m). No bag is left behind on failure.',
        epilog=exit_status_epilog(damaged=False),
        formatter_class=DefaultsHelpFormatter)
    seam = p.add_argument_group('seam')
    seam.add_argument('--start', type=float, nargs=6, metavar=AOT_METAVAR, required=True,
                      help='start pose of the tool: X Y Z (m), A O T (deg)')
    seam.add_argument('--end', type=float, nargs=6, metavar=AOT_METAVAR, required=True,
                      help='end pose of the tool: X Y Z (m), A O T (deg)')
    seam.add_argument('--via', type=float, nargs=6, metavar=AOT_METAVAR, action='append', default=[],
                      help='a pose to pass through, stopping there (repeat for several, in order)')
    seam.add_argument('--duration', type=float, metavar='S',
                      help='total time of the seam, s (split evenly between segments); required '
                           'unless --retime')
    seam.add_argument('--dt', type=float, default=0.01, metavar='S', help='sample step, s')
    start = p.add_argument_group('start configuration (one of; default: the first IK solution of '
                                 'the start pose, see `rv12l ik`)')
    ex = start.add_mutually_exclusive_group()
    ex.add_argument('--initial', type=float, nargs=6, metavar=('Q1', 'Q2', 'Q3', 'Q4', 'Q5', 'Q6'),
                    help='start joint vector, deg; must put the tool at the start pose (within 1 mm '
                         'and 0.1 deg, the paper prints its vectors rounded)')
    ex.add_argument('--branch', metavar='LABEL',
                    help='start on this IK branch, e.g. front/down/noflip (of its solutions the one with the '
                         'fewest whole turns, as rv12l point shows it; another one: --initial)')
    ex.add_argument('--advise', action='store_true',
                    help='plan from every IK solution of the start pose, report each, rank them and '
                         'recommend one (with -o, the recommended seam is written; with --retime too, '
                         'each start\'s fastest timing is given and the recommended start retimed is written)')
    fast = p.add_argument_group('time-optimal timing (--retime)')
    fast.add_argument('--retime', action='store_true',
                      help='instead of --duration, time the seam\'s path as fast as the drives allow '
                           '(toppra), each segment rest-to-rest: the URDF joint speed limits, the URDF '
                           'efforts as torque limits against the inverse dynamics (payload and --wrench '
                           'included), --max-accel and --seam-speed; the result is planned again at '
                           '--dt and its peak speeds and torques checked against the limits')
    fast.add_argument('--seam-speed', type=float, metavar='M_S',
                      help='with --retime: the welding speed, the tool origin\'s top speed along the '
                           'seam, m/s; an error if the drives cannot hold it somewhere on the seam')
    fast.add_argument('--max-accel', type=float, nargs='+', metavar='DEG_S2',
                      help='with --retime: joint acceleration limits, deg/s^2, one for all joints or '
                           'one per joint (default: the jump detector\'s acceleration thresholds, URDF '
                           'speed reached in 0.2 s)')
    fast.add_argument('--smooth', type=float, metavar='S',
                      help='with --retime: average the time-optimal timing over this window, s, so that '
                           'the torques ramp instead of stepping where the acceleration switches (the jump '
                           'detector\'s torque_step and torque_rate); each segment takes this much longer; '
                           '0 for the bang-bang timing itself (default: retime.DEFAULT_SMOOTH_S, 0.1 s, '
                           'over which a torque swing from one effort limit to the other keeps to the jump '
                           'detector\'s torque rate)')
    dyn = p.add_argument_group('torques')
    dyn.add_argument('--wrench', type=float, nargs=6, metavar=('FX', 'FY', 'FZ', 'NX', 'NY', 'NZ'),
                     help='constant force (N) and moment about the tool origin (N m) exerted on the '
                          'torch (default: none)')
    dyn.add_argument('--wrench-frame', choices=('base', 'tool'), default='base',
                     help='axes the wrench is given in')
    p.add_argument('--params-file', metavar='YAML', type=Path,
                   help='the node\'s ROS 2 parameters file (as `rv12l replay --params-file`): its jumps.* '
                        'thresholds decide what the planner calls a jump, as the node would (default: the '
                        'node\'s default thresholds)')
    out = p.add_argument_group('output')
    out.add_argument('-o', '--output', metavar='BAG',
                     help='write the seam to a new ROS 2 bag directory as `ros2 bag record` would hold it '
                          'had the robot tracked it perfectly: the joint trajectory as one '
                          'trajectory_msgs/JointTrajectory on /joint_trajectory (taking effect 0.2 s after '
                          'the bag start), and the ideal tracking as sensor_msgs/JointState on /joint_states '
                          'at --state-rate, 0.3 s past the end; `rv12l replay BAG` and `rv12l report BAG` '
                          'give its torques and jumps')
    out.add_argument('--state-rate', type=float, default=500.0, metavar='HZ',
                     help='rate of the joint_states written with -o, Hz (the node\'s default control rate)')
    out.add_argument('--force', action='store_true',
                     help='replace an existing bag at -o (only a ROS 2 bag directory, and only once '
                          'the new one is complete)')
    out.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3',
                     help='bag storage plugin')
    out.add_argument('--json', action='store_true', help='print JSON (SI units, radians)')
    out.add_argument('--samples', action='store_true',
                     help='with --json (not --advise), include every sample (t, q, qd, qdd, tau)')
    add_robot_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    _check_timing_args(args)
    if args.wrench is not None and not all(math.isfinite(w) for w in args.wrench):
        raise InputError('--wrench values must be finite numbers')
    if args.initial is not None and not all(math.isfinite(v) for v in args.initial):
        raise InputError('--initial values must be finite numbers (deg)')
    check_state_rate(args.state_rate)
    bag = Path(args.output) if args.output else None
    if bag is not None:
        bag = _claim_bag(bag, args.force)
    robot = robot_from_args(args)
    args.thresholds = _node_thresholds(args.params_file, robot)
    start = xyz_aot_pose('--start', args.start)
    end = xyz_aot_pose('--end', args.end)
    via = [xyz_aot_pose(f'--via {i + 1}', v) for i, v in enumerate(args.via)]
    _check_reachable(robot, [('--start', start), *((f'--via {i + 1}', v) for i, v in enumerate(via)),
                             ('--end', end)])
    if args.retime and not args.advise:
        return _run_retime(args, robot, start, end, via, bag)
    if args.advise:
        return _run_advise(args, robot, start, end, via, bag)
    return _run_plan(args, robot, start, end, via, bag)


def _check_timing_args(args) -> None:
    """--duration or --retime and their options, checked before anything is loaded."""
    from rv12l_dynamics.planning.planner import sample_times

    if args.retime:
        if args.advise:
            if args.duration is None:
                raise InputError('--advise --retime needs --duration: the advice at that duration, beside '
                                 'each start\'s fastest timing')
            sample_times(args.duration, args.dt)
        elif args.duration is not None:
            raise InputError('--retime finds the duration: give --duration or --retime, not both '
                             '(or --advise --retime for both)')
        from rv12l_dynamics.planning.retime import check_step

        check_step(args.dt)
        if args.smooth is not None and not (math.isfinite(args.smooth) and args.smooth >= 0.0):
            raise InputError(f'--smooth must be zero or a positive number of seconds, got {args.smooth!r}')
        if args.seam_speed is not None and not (math.isfinite(args.seam_speed) and args.seam_speed > 0.0):
            raise InputError(f'--seam-speed must be a positive number of m/s, got {args.seam_speed!r}')
        if args.max_accel is not None and not (len(args.max_accel) in (1, 6) and all(
                math.isfinite(a) and a > 0.0 for a in args.max_accel)):
            raise InputError(f'--max-accel takes one or six positive numbers of deg/s^2, got {args.max_accel!r}')
        return
    if args.duration is None:
        raise InputError('--duration is required (or --retime for the fastest timing)')
    for name, value in (('--seam-speed', args.seam_speed), ('--max-accel', args.max_accel), ('--smooth', args.smooth)):
        if value is not None:
            raise InputError(f'{name} needs --retime')
    sample_times(args.duration, args.dt)


def _check_reachable(robot, poses) -> None:
    """Every knot pose must have an IK solution within the joint limits, before any planning."""
    from rv12l_dynamics.robot.ik import IKSolver, OutOfLimitsError, UnreachableError

    solver = IKSolver(robot)
    for name, pose in poses:
        p = pose[:3, 3]
        where = f'{name} pose at ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m'
        try:
            solver.solve(pose)
        except UnreachableError:
            raise UnreachableError(f'{where} is out of reach (solver {solver.solver})') from None
        except OutOfLimitsError as err:
            raise OutOfLimitsError(f'{where}: {err}') from None


def _run_plan(args, robot, start, end, via, bag) -> int:
    from rv12l_dynamics.planning.advisor import branch_report
    from rv12l_dynamics.robot.ik import IKSolver
    from rv12l_dynamics.planning.planner import plan_cartesian, start_solution

    solver = IKSolver(robot)
    q0 = None if args.initial is None else np.radians(args.initial)
    first = start_solution(solver, start, q0, args.branch)
    traj = plan_cartesian(robot, start, end, args.duration, args.dt, q_start=first.q, via=via, solver=solver,
                          thresholds=args.thresholds)
    traj.with_torques(robot, args.wrench, args.wrench_frame)
    report = branch_report(robot, traj, 0, first.turns, thresholds=args.thresholds)
    advice = None
    if bag is not None and not report.ok:
        # What the report of this bag will tell the engineer to do instead (~4 s more).
        from rv12l_dynamics.planning.advisor import advise

        advice = advise(robot, start, end, args.duration, args.dt, via=via, wrench=args.wrench,
                        wrench_frame=args.wrench_frame, thresholds=args.thresholds)
    written = (_write(traj, bag, args, _plan_record(first.label, first.q, report.ok, advice))
               if bag is not None else None)
    if args.json:
        d = report.as_dict()
        d.update(joint_names=list(robot.joint_names), solver=traj.solver, n_samples=len(traj.t_s),
                 duration_s=traj.duration_s, dt_s=args.dt, bag=None if written is None else str(written),
                 wrench=list(args.wrench or [0.0] * 6), wrench_frame=args.wrench_frame)
        if args.samples:
            d['samples'] = traj.as_dict(samples=True)
        print(json.dumps(d))
        return 0
    names = robot.joint_names
    print(f'seam: {len(traj.t_s)} samples over {traj.duration_s:g} s (dt {args.dt:g} s), '
          f'{len(via)} via pose(s), IK solver {traj.solver}')
    print(f'start branch {first.label}, q0 = ({_deg(first.q)}) deg'
          + (' (the exact IK solution nearest --initial)' if args.initial is not None else ''))
    _print_jumps(report, names)
    print(f'closest to a singularity: sigma_min {report.min_sigma:.4g} at t = {report.min_sigma_time_s:.2f} s '
          f'({SIGMA_MIN_NOTE})')
    _print_limit_hits(report, names)
    print(f'{"per joint":<22}' + ''.join(f'{n:>11}' for n in names))
    _row('peak speed rad/s', report.peak_speed_rad_s)
    _row('  URDF limit rad/s', robot.limits.velocity_rad_s)
    _row('peak |torque| N m', report.peak_torque_nm)
    _row('  URDF effort N m', robot.limits.effort_nm)
    _row('peak |dtau/dt| N m/s', report.peak_torque_rate_nm_s)
    verdict = 'smooth' if report.ok else 'JUMPS'
    print(f'verdict: {verdict}' + ('' if report.ok else ' (try --advise for a start that does not)'))
    if written is not None:
        print(f'bag: {written} ({len(traj.t_s)} trajectory points, joint_states at {args.state_rate:g} Hz, '
              f'{args.storage})')
    return 0


def _run_retime(args, robot, start, end, via, bag) -> int:
    from rv12l_dynamics.planning.advisor import branch_report
    from rv12l_dynamics.planning.planner import start_solution
    from rv12l_dynamics.planning.retime import retime
    from rv12l_dynamics.robot.ik import IKSolver

    solver = IKSolver(robot)
    q0 = None if args.initial is None else np.radians(args.initial)
    first = start_solution(solver, start, q0, args.branch)
    accel = None if args.max_accel is None else np.radians(args.max_accel)
    fast = retime(robot, [start, *via, end], args.dt, q_start=first.q, solver=solver, wrench=args.wrench,
                  wrench_frame=args.wrench_frame, accel_limit_rad_s2=accel, seam_speed_m_s=args.seam_speed,
                  thresholds=args.thresholds, **_smooth(args))
    traj = fast.trajectory
    report = branch_report(robot, traj, 0, first.turns, thresholds=args.thresholds)
    record = _plan_record(first.label, first.q, report.ok, None)
    record['retimed'] = {'duration_s': fast.duration_s, 'seam_speed_m_s': args.seam_speed}
    written = _write(traj, bag, args, record) if bag is not None else None
    if args.json:
        d = report.as_dict()
        d.update(joint_names=list(robot.joint_names), solver=traj.solver, n_samples=len(traj.t_s), dt_s=args.dt,
                 bag=None if written is None else str(written), wrench=list(args.wrench or [0.0] * 6),
                 wrench_frame=args.wrench_frame, retimed=fast.as_dict())
        d['duration_s'] = fast.duration_s
        if args.samples:
            d['samples'] = traj.as_dict(samples=True)
        print(json.dumps(d))
        return 0
    names = robot.joint_names
    cap = '' if args.seam_speed is None else f', seam speed at most {args.seam_speed:g} m/s'
    smooth = f', smoothed over {fast.smooth_s:g} s' if fast.smooth_s > 0.0 else ''
    print(f'retimed seam: {fast.duration_s:.3f} s, the fastest rest-to-rest timing within the limits{cap}{smooth} '
          f'(segments {", ".join(f"{d:.3f}" for d in fast.segment_durations_s)} s); '
          f'{len(traj.t_s)} samples at dt {args.dt:g} s, IK solver {traj.solver}')
    print(f'start branch {first.label}, q0 = ({_deg(first.q)}) deg')
    print(f'peak tool speed {fast.peak_tool_speed_m_s:.3f} m/s')
    print(f'{"per joint":<22}' + ''.join(f'{n:>11}' for n in names))
    _row('  accel limit rad/s^2', fast.accel_limit_rad_s2)
    _share_row('peak speed / limit', fast.speed_share)
    _share_row('peak |torque| / limit', fast.torque_share)
    _share_row('peak |accel| / limit', fast.accel_share)
    print('(shares of the URDF velocity and effort limits and of the acceleration limits, evaluated at every sample '
          'with the inverse dynamics' + (' and --wrench' if args.wrench else '') + ')')
    e, w = report.detector_errors, report.detector_warnings
    print('jump detector (jumps.detect_all): ' + ('none' if not report.detections
                                                 else f'{e} error(s), {w} warning(s)'))
    if written is not None:
        print(f'bag: {written} ({len(traj.t_s)} trajectory points, joint_states at {args.state_rate:g} Hz, '
              f'{args.storage})')
    return 0


def _node_thresholds(params_file: Path | None, robot):
    """The jump thresholds a node run with this params file uses (None: the defaults)."""
    if params_file is None:
        return None
    from rv12l_dynamics.bags.replay import ReplayOptions, ignored_note, setup_from_options
    from rv12l_dynamics.engine.node_config import thresholds_from_params

    setup = setup_from_options(ReplayOptions(params_file=params_file))
    if (note := ignored_note(setup)) is not None:
        # As replay and the node say it: a misspelt name would otherwise leave its default in force
        # without a word.
        print(f'rv12l plan: warning: {note}', file=sys.stderr)
    return thresholds_from_params(setup.values, robot)


def _smooth(args) -> dict:
    """retime's smooth_s when --smooth was given (else its default)."""
    return {} if args.smooth is None else {'smooth_s': args.smooth}


def _share_row(title: str, values) -> None:
    print(f'{title:<22}' + ''.join(f'{v:>11.1%}' for v in values))


def _run_advise(args, robot, start, end, via, bag) -> int:
    from rv12l_dynamics.planning.advisor import advise
    from rv12l_dynamics.planning.planner import plan_cartesian

    advice = advise(robot, start, end, args.duration, args.dt, via=via, wrench=args.wrench,
                    wrench_frame=args.wrench_frame, thresholds=args.thresholds)
    timings = None
    if args.retime:
        from rv12l_dynamics.planning.retime import retime_branches

        timings = retime_branches(robot, [start, *via, end], [b.q0_rad for b in advice.branches], args.dt,
                                  wrench=args.wrench, wrench_frame=args.wrench_frame,
                                  accel_limit_rad_s2=None if args.max_accel is None else np.radians(args.max_accel),
                                  seam_speed_m_s=args.seam_speed, thresholds=args.thresholds,
                                  **_smooth(args))
    written = None
    if bag is not None:
        if advice.recommended is None:
            raise Rv12lError(f'no bag written: no start is recommended ({advice.reason})')
        rec = advice.branches[advice.recommended]
        record = _plan_record(rec.branch, rec.q0_rad, rec.ok, advice)
        if timings is None:
            traj = plan_cartesian(robot, start, end, args.duration, args.dt, q_start=rec.q0_rad, via=via,
                                  thresholds=args.thresholds)
        else:  # the recommended start, retimed
            fast = timings[advice.recommended].retimed
            if fast is None:
                raise Rv12lError(f'no bag written: the recommended start #{advice.recommended} cannot be retimed '
                                 f'({timings[advice.recommended].reason})')
            traj = fast.trajectory
            record['retimed'] = {'duration_s': fast.duration_s, 'seam_speed_m_s': args.seam_speed}
        written = _write(traj, bag, args, record)
    if args.json:
        d = advice.as_dict()
        d['bag'] = None if written is None else str(written)
        if timings is not None:
            for b, timing in zip(d['branches'], timings):
                b['retimed'] = timing.as_dict()
        print(json.dumps(d))
        return 0
    names = robot.joint_names
    lim = robot.limits
    print(f'{len(advice.branches)} start configurations (IK solutions of the start pose, solver '
          f'{advice.solver}), each planned over {args.duration:g} s at dt {args.dt:g} s; best first')
    print(f'{"rank":>4} {"#":>3}  {"branch":<18}{"q0 (deg)":<50}{"jumps":>6}{"det E/W":>9}'
          f'{"limit":>7}{"min sigma":>11}{"speed":>7}{"torque":>8}'
          + ('' if timings is None else f'{"fastest":>9}{"margin":>8}') + '  verdict')
    for rank, i in enumerate(advice.ranking, 1):
        b = advice.branches[i]
        speed = float(np.max(b.peak_speed_rad_s / lim.velocity_rad_s))
        torque = float(np.max(b.peak_torque_nm / lim.effort_nm))
        verdict = 'RECOMMENDED' if i == advice.recommended else ('ok' if b.ok else 'jumps')
        q0 = ' '.join(f'{v:8.2f}' for v in np.degrees(b.q0_rad))
        print(f'{rank:>4} {i:>3}  {b.branch:<18}{q0:<50}{len(b.jumps):>6}'
              f'{f"{b.detector_errors}/{b.detector_warnings}":>9}{len(b.limit_hits):>7}'
              f'{b.min_sigma:>11.4f}{speed:>6.0%}{torque:>8.0%}' + _timing_cells(timings, i) + f'  {verdict}')
    print('(jumps: the planner\'s branch switches; det E/W: jump-detector errors/warnings; limit: joint-limit '
          f'hits and approaches within 1 deg; min sigma: {SIGMA_MIN_NOTE}; '
          'speed, torque: peak as a share of the URDF limit, worst joint'
          + ('' if timings is None else '; fastest: the shortest seam time within the limits (--retime), '
             'margin: 1 - its worst joint\'s peak torque share'
             + ('' if args.seam_speed is None else f', at most {args.seam_speed:g} m/s')) + ')')
    if timings is not None:
        untimed = [(i, t.reason) for i, t in enumerate(timings) if t.retimed is None]
        if untimed:
            print('starts that cannot be retimed:')
            for i, reason in untimed:
                print(f'  #{i} {advice.branches[i].branch}: {reason}')
    print()
    print('events per start (planner jumps; jump detector events, grouped; joint-limit approaches):')
    for i in advice.ranking:
        b = advice.branches[i]
        if not (b.jumps or b.detections or b.limit_hits):
            continue
        print(f'  #{i} {b.branch}:')
        for line in _compact_events(b, names):
            print(f'      {line}')
    if not any(b.jumps or b.detections or b.limit_hits for b in advice.branches):
        print('  none')
    for title, key in (('peak joint speed, rad/s', 'peak_speed_rad_s'), ('peak |torque|, N m', 'peak_torque_nm'),
                       ('peak |dtau/dt|, N m/s', 'peak_torque_rate_nm_s')):
        print()
        print(f'{title:<26}' + ''.join(f'{n:>11}' for n in names))
        for i in advice.ranking:
            b = advice.branches[i]
            print(f'  #{i:<3}{b.branch:<20}' + ''.join(f'{v:>11.1f}' if abs(v) >= 100 else f'{v:>11.3f}'
                                                   for v in getattr(b, key)))
    print()
    if advice.recommended is None:
        print(f'recommendation: none: {advice.reason}')
    else:
        b = advice.branches[advice.recommended]
        print(f'recommendation: #{advice.recommended} {b.branch}, --initial {_deg(b.q0_rad, sep=" ", digits=3)}')
        print(f'  {advice.reason}')
    if written is not None:
        print(f'bag: {written} (recommended seam, {len(traj.t_s)} trajectory points, joint_states at '
              f'{args.state_rate:g} Hz, {args.storage})')
    return 0


def _timing_cells(timings, i: int) -> str:
    if timings is None:
        return ''
    t = timings[i]
    if t.retimed is None:
        return f'{"-":>9}{"-":>8}'
    return f'{t.retimed.duration_s:>8.3f}s{t.torque_margin:>8.0%}'


def _print_jumps(report, names, indent: str = '', header: bool = True) -> None:
    if header:
        print(f'{indent}planner jumps: {len(report.jumps) or "none"}')
    for j in report.jumps:
        step = np.degrees(j['jump_rad'])
        big = [f'{names[k]} {step[k]:+.1f}' for k in np.argsort(-np.abs(step)) if abs(step[k]) >= 1.0]
        print(f'{indent}  t = {j["time_s"]:.2f} s  {j["cause"]}: {j["branch_before"]} -> {j["branch_after"]}; '
              f'joints (deg) {", ".join(big)}; the node: {j["severity"]} {j["kind"]}')
        print(f'{indent}    {j["detail"]}')
    if header:
        e, w = report.detector_errors, report.detector_warnings
        print(f'{indent}jump detector (jumps.detect_all): ' + ('none' if not report.detections
                                                                else f'{e} error(s), {w} warning(s)'))
    for d in report.detections:
        print(f'{indent}  t = {d["time_s"]:.2f} s  {d["severity"]:<5} {d["kind"]:<16} '
              f'{d["joint"] or "arm":<8} {d["cause"]}')


def _compact_events(b, names) -> list[str]:
    lines = []
    for j in b.jumps:
        step = np.degrees(j['jump_rad'])
        big = [f'{names[k]} {step[k]:+.1f}' for k in np.argsort(-np.abs(step)) if abs(step[k]) >= 1.0]
        why = j['detail'].split('; largest jump')[0]
        lines.append(f'jump t = {j["time_s"]:.2f} s, {j["cause"]}, {j["branch_before"]} -> {j["branch_after"]}: '
                     f'{", ".join(big)} deg ({why})')
    groups: dict[tuple, list[str]] = {}
    for d in b.detections:
        groups.setdefault((d['time_s'], d['severity'], d['kind']), []).append(d['joint'] or 'arm')
    if groups:
        lines.append('detector: ' + '; '.join(f'{t:.2f} s {sev} {kind} {", ".join(joints)}'
                                              for (t, sev, kind), joints in groups.items()))
    near = [h for h in b.limit_hits if 'margin_rad' in h]
    if near:
        lines.append('limits: ' + '; '.join(f'{h["joint"]} within {math.degrees(h["margin_rad"]):.2f} deg at '
                                            f'{h["time_s"]:.2f} s' for h in near))
    return lines


def _print_limit_hits(report, names) -> None:
    near = [h for h in report.limit_hits if 'margin_rad' in h]
    if not near:
        m = np.degrees(report.limit_margin_rad)
        k = int(np.argmin(m))
        print(f'joint limits: no hit; closest approach {m[k]:.1f} deg ({names[k]})')
        return
    for h in near:
        print(f'joint limit: {h["joint"]} within {math.degrees(h["margin_rad"]):.2f} deg of a limit '
              f'at t = {h["time_s"]:.2f} s')


def _row(title: str, values) -> None:
    print(f'{title:<22}' + ''.join(f'{v:>11.1f}' if abs(v) >= 100 else f'{v:>11.3f}' for v in values))


def _deg(q, sep: str = ', ', digits: int = 2) -> str:
    return sep.join(f'{v:.{digits}f}' for v in np.degrees(q))


def _claim_bag(path: Path, force: bool):
    """The -o path checked before any planning (outputs.claim), what it cleaned up said."""
    import sys

    from rv12l_dynamics.bags.outputs import BAG, claim

    target = claim(path, BAG, force)
    for note in target.notes:
        print(f'rv12l plan: {note}', file=sys.stderr)
    return target


def _plan_record(branch: str, q0_rad, ok: bool, advice) -> dict:
    """The planner's account of the seam it writes (replay.PLAN_KEY): start configuration
    (deg) and branch, verdict, and the advisor's recommendation when it was asked."""
    d = {'start_branch': branch, 'q0_deg': [round(v, 4) for v in np.degrees(q0_rad).tolist()],
         'verdict': 'smooth' if ok else 'JUMPS', 'recommendation': None}
    if advice is not None:
        rec = None if advice.recommended is None else advice.branches[advice.recommended]
        d['recommendation'] = {'branch': rec.branch if rec else None,
                               'q0_deg': [round(v, 3) for v in np.degrees(rec.q0_rad).tolist()] if rec else None,
                               'reason': advice.reason}
    return d


def _write(traj, target, args, record: dict) -> Path:
    from rv12l_dynamics.planning.planner import write_bag
    from rv12l_dynamics.bags.replay import PLAN_KEY

    return write_bag(traj, target, storage=args.storage, state_rate_hz=args.state_rate,
                     custom={PLAN_KEY: json.dumps(record)})
