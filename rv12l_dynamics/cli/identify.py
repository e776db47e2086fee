"""`rv12l identify`: the robot's dynamics (or its payload) from bags of its joint_states with efforts."""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import sys

from rv12l_dynamics.cli.common import DefaultsHelpFormatter, add_robot_options, exit_status_epilog, robot_from_args
from rv12l_dynamics.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'identify', help='identify link inertias, friction (or the payload alone) from bags with measured efforts',
        description='Identify the dynamics of the arm from bags of sensor_msgs/JointState with the drives\' '
                    'torques in `effort` (record the robot running `rv12l excite`\'s trajectory with '
                    '`ros2 bag record /joint_states`). Positions are low-pass filtered with zero phase '
                    '(Butterworth, --cutoff) and differentiated into velocities and accelerations; the '
                    'joint-torque regressor (Pinocchio) and a friction model (Coulomb, viscous) give the '
                    'base parameters, fitted by weighted least squares (standard deviations from it), and a '
                    'physically consistent set of link parameters (every link\'s pseudo-inertia positive '
                    'definite: mass > 0, inertia positive definite with the triangle inequality; friction '
                    '>= 0) by a semidefinite program (cvxpy, Clarabel). Data whose base regressor is worse '
                    'conditioned than --max-condition are refused, naming the joints that barely move. '
                    'The payload options (or --model\'s payload) name the torch mounted while recording: the '
                    'fit cannot tell it from the last link, and the model file keeps the arm less that torch, '
                    'so that loading it with the same payload gives the fit back. SI units in the JSON and '
                    'the model file.',
        epilog=exit_status_epilog(damaged=False), formatter_class=DefaultsHelpFormatter)
    p.add_argument('bags', nargs='+', metavar='BAG', help='bag(s) to identify from')
    p.add_argument('-o', '--output', metavar='MODEL.yaml',
                   help='write the identified model (--model MODEL.yaml of the commands; torque_node and '
                        'rv12l replay: -p model_file:=MODEL.yaml)')
    p.add_argument('--force', action='store_true', help='replace an existing model file at -o (and the .png at --plot) that this package wrote; '
                        'a file of anything else is refused, force or not')
    p.add_argument('--validate', action='append', default=[], metavar='BAG',
                   help='per-joint RMS torque residual of the nominal and the identified model on this bag, '
                        'not used for the fit (repeat for several)')
    p.add_argument('--plot', metavar='PNG',
                   help='with --validate: a page of measured, nominal and identified torques over time per joint')
    p.add_argument('--payload-only', action='store_true',
                   help='identify only the payload on the tool link (mass, centre of mass, inertia) and the '
                        'friction of the joints that move, the arm as the model has it: after a torch '
                        'change, from a short wrist motion (rv12l excite --joints 4 5 6); with --model, on that '
                        'model\'s arm (a full identification\'s arm is what it fitted less the payload it was '
                        'given: as right as that payload was)')
    p.add_argument('--topic', default='/joint_states', help='joint_states topic of the bags')
    p.add_argument('--cutoff', type=float, default=5.0, metavar='HZ',
                   help='low-pass cutoff for positions before differentiation, Hz')
    p.add_argument('--max-condition', type=float, default=1e4, metavar='K',
                   help='refuse data whose base regressor has a larger condition number')
    p.add_argument('--json', action='store_true', help='print JSON (SI units)')
    add_robot_options(p)
    p.set_defaults(run=run)


def _samples(robot, bags, args, warnings: list[str]):
    from rv12l_dynamics.bags.jointstates import read_joint_states
    from rv12l_dynamics.identification.signals import Samples, estimate

    parts = []
    for bag in bags:
        series = read_joint_states(bag, robot.joint_names, args.topic, warnings)
        parts.append(estimate(series, args.cutoff))
    samples = Samples.join(parts)
    warnings.extend(samples.warnings)
    return samples


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.identification import modelfile

    if not (math.isfinite(args.cutoff) and args.cutoff > 0):
        raise InputError(f'--cutoff must be a positive number of Hz, got {args.cutoff!r}')
    if not (math.isfinite(args.max_condition) and args.max_condition > 1):
        raise InputError(f'--max-condition must be a number > 1, got {args.max_condition!r}')
    if args.plot and not args.validate:
        raise InputError('--plot needs --validate BAG (the torques it draws are those of the validation bag)')
    _check_distinct(args.bags, args.validate)
    inputs = [*args.bags, *args.validate, *([args.model] if args.model else [])]
    target = None
    if args.output:
        from rv12l_dynamics.bags.outputs import claim

        target = claim(args.output, modelfile.MODEL_FILE, args.force, inputs=inputs, others=[('--plot', args.plot)])
    plot_target = _claim_plot(args) if args.plot and args.validate else None
    robot = robot_from_args(args)
    from rv12l_dynamics.identification.identify import identify, identify_payload, nominal_parameters
    from rv12l_dynamics.identification.validation import validate

    warnings: list[str] = []
    samples = _samples(robot, args.bags, args, warnings)
    ident = (identify_payload if args.payload_only else identify)(robot, samples, args.max_condition)
    warnings.extend(w for w in ident.warnings if w not in warnings)
    nominal = nominal_parameters(robot)
    val = None
    if args.validate:
        vwarn: list[str] = []
        vs = _samples(robot, args.validate, args, vwarn)
        warnings.extend(f'validation: {w}' for w in vwarn)
        val = validate(robot.pin_model, vs, nominal, ident.parameters)
        from rv12l_dynamics.identification.validation import contact_thresholds

        fitted = modelfile.from_document(modelfile.document(ident, robot, robot.urdf_xml, args.bags))
        identified = modelfile.apply(fitted, robot)
        val.contact_threshold_nm = contact_thresholds(identified, vs)
    doc = None
    if target is not None:
        urdf = args.urdf or (modelfile.read(args.model).urdf if args.model else None)
        if urdf is not None and not urdf.lstrip().startswith('<'):
            # the URDF this run loaded, wherever the model is used from (a relative path was
            # read from the user's working directory: not found, or another robot's file there)
            urdf = os.path.abspath(urdf)
        doc = modelfile.document(ident, robot, urdf, args.bags)
        light = [(n, link['mass_kg']) for n, link in doc['links'].items() if link['mass_kg'] <= 0.0]
        if light and ident.payload is None:
            warnings.append(f'{light[0][0]}\'s link less the payload given ({robot.payload.mass_kg:g} kg) weighs '
                            f'{light[0][1]:.3g} kg: the payload mounted is lighter than that; the model is right '
                            'with that payload, but identify the torch (--payload-only) before changing it')
    for w in warnings:
        print(f'rv12l identify: warning: {w}', file=sys.stderr)
    written = None if doc is None else modelfile.write(doc, target, args.force)
    plot = _plot(val, robot.joint_names, plot_target, args) if plot_target is not None else None
    if args.json:
        print(json.dumps(_json(ident, robot, samples, val, written, plot, warnings)))
        return 0
    _print(ident, robot, samples, val, written, plot, args)
    return 0


def _check_distinct(bags, validate) -> None:
    """Each bag once, and none both fitted and validated on: a bag given twice weighed double in
    the fit, and one validated on that was fitted gave a residual that looked like a good model's."""
    seen: dict[Path, str] = {}
    for option, given in [*(('BAG', b) for b in bags), *(('--validate', b) for b in validate)]:
        real = Path(given).resolve()
        if real in seen:
            first = seen[real]
            if first == 'BAG' and option == '--validate':
                raise InputError(f'--validate {given} is also a bag to fit: a validation needs a bag the fit '
                                 'did not see (record another run)')
            raise InputError(f'{given} is given twice ({first} and {option}): each bag once')
        seen[real] = option


def _json(ident, robot, samples, val, written, plot, warnings) -> dict:
    d = {'joint_names': list(robot.joint_names), 'kind': 'payload' if ident.payload is not None else 'full',
         'n_samples': len(samples), 'condition_number': ident.condition_number, 'n_base_parameters': ident.base.count,
         'friction': {'coulomb_nm': ident.coulomb_nm.tolist(), 'viscous_nm_s_rad': ident.viscous_nm_s_rad.tolist()},
         'base_parameters': [{'name': n, 'value': float(v), 'std': float(s)} for n, v, s in
                             zip(ident.base_labels, ident.least_squares.beta, ident.least_squares.std)],
         'validation': None if val is None else val.as_dict(),
         'model': None if written is None else str(written), 'plot': None if plot is None else str(plot),
         'warnings': warnings}
    if ident.payload is not None:
        p = ident.payload
        d['payload'] = {'mass_kg': p.mass_kg, 'com_m': list(p.com_m), 'inertia_kgm2': p.inertia_matrix.tolist(),
                        'mass_std_kg': float(ident.payload_std[0]), 'com_std_m': ident.payload_std[1:].tolist()}
    return d


def _row(title: str, values, fmt: str = '11.3f') -> None:
    print(f'{title:<24}' + ''.join(f'{v:{fmt}}' for v in values))


def _print(ident, robot, samples, val, written, plot, args) -> None:
    names = robot.joint_names
    what = 'payload' if ident.payload is not None else 'link parameters and friction'
    print(f'identified {what} from {len(args.bags)} bag(s): {len(samples)} samples (positions filtered at '
          f'{args.cutoff:g} Hz), {ident.base.count} base parameters, condition number {ident.condition_number:.4g}')
    if ident.payload is not None:
        p, sd = ident.payload, ident.payload_std
        print(f'payload mass {p.mass_kg:.3f} kg (std {sd[0]:.3g} kg); centre of mass in {robot.tool_link} '
              f'({", ".join(f"{c:.4f}" for c in p.com_m)}) m (std {", ".join(f"{s:.2g}" for s in sd[1:])} m)')
        print('payload inertia about its centre of mass, kg m^2: '
              + '; '.join(' '.join(f'{v:.4f}' for v in r) for r in p.inertia_matrix))
    print(f'{"per joint":<24}' + ''.join(f'{n:>11}' for n in names))
    _row('Coulomb friction N m', ident.coulomb_nm)
    _row('viscous N m s/rad', ident.viscous_nm_s_rad)
    if val is not None:
        print(f'validation on {", ".join(args.validate)} ({len(val.t_s)} samples), RMS of measured - model torque:')
        _row('  nominal model N m', val.rms_nominal_nm)
        _row('  identified model N m', val.rms_identified_nm)
        if val.contact_threshold_nm is not None:
            from rv12l_dynamics.identification.validation import CONTACT_MARGIN

            thr = ','.join(f'{v:.3g}' for v in val.contact_threshold_nm)
            print(f'contact thresholds ({CONTACT_MARGIN:g} x the largest torque residual of the node\'s contact observer on the '
                  f'validation bag): torque_node --ros-args -p contact.threshold_nm:=[{thr}]')
    if written is not None and ident.payload is not None:
        print(f'model: {written} (its payload: torque_node --ros-args -p payload_file:={written}; '
              f'rv12l replay BAG -p payload_file:={written})')
    elif written is not None:
        print(f'model: {written} (rv12l point/plan/excite --model {written}; torque_node --ros-args '
              f'-p model_file:={written}; rv12l replay BAG -p model_file:={written})')
    if plot is not None:
        print(f'plot: {plot}')


def _claim_plot(args):
    """The --plot path, checked before anything is fitted (a refused path costs no fit and
    leaves no model file written)."""
    from rv12l_dynamics.bags.outputs import PLOT, claim

    if Path(args.plot).suffix.lower() != '.png':
        from rv12l_dynamics.bags.outputs import OutputError

        raise OutputError(f'plot {Path(args.plot).absolute()}: not a .png file')
    return claim(Path(args.plot), PLOT, args.force, inputs=[*args.bags, *args.validate, *([args.model] if args.model else [])],
                 others=[('-o', args.output)])


def _plot(val, names, target, args) -> Path:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from rv12l_dynamics.bags.outputs import PNG_METADATA, staged

    rows = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.3 * rows + 1.2), sharex=True, squeeze=False)
    t = val.t_s - val.t_s[0]
    for j, name in enumerate(names):
        ax = axes[j // 2][j % 2]
        ax.plot(t, val.measured_nm[:, j], lw=0.6, color='0.6', label='measured')
        ax.plot(t, val.nominal_nm[:, j], lw=1.0, color='#c0392b', label=f'nominal (RMS {val.rms_nominal_nm[j]:.2f})')
        ax.plot(t, val.identified_nm[:, j], lw=1.0, color='#2471a3',
                label=f'identified (RMS {val.rms_identified_nm[j]:.2f})')
        ax.set_title(name, fontsize=9)
        ax.set_ylabel('torque, N m')
        ax.legend(fontsize=7, loc='upper right')
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time, s')
    fig.suptitle('validation: measured, nominal and identified joint torques')
    fig.tight_layout()
    with staged(target) as tmp:
        fig.savefig(tmp, dpi=100, format='png', metadata=PNG_METADATA)
    plt.close(fig)
    return target.path
