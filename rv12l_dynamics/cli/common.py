"""Options every robot-facing subcommand shares: which URDF, which chain, which payload."""

from __future__ import annotations

import argparse
import math

from rv12l_dynamics.robot.payload import DEFAULT_TORCH, Payload

SIGMA_MIN_NOTE = ('smallest singular value of the tool Jacobian, 0 at a singularity; no single unit, '
                  'as the Jacobian\'s rows mix m/rad (hand speed) and rad/rad (hand turn rate)')
"""What the printed sigma_min is, for a line under a table or beside a figure."""


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults in the help, but only where they say something: not "(default:
    None)" or "(default: False)", and not after a help text that gives its own default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ''
        if '%(default)' in text or 'default:' in text or action.default in (None, False, [], argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def check_state_rate(rate_hz: float) -> None:
    """--state-rate of a command that writes joint_states: from above 0 to the node's fastest
    state rate (a typed 1e6 wrote a million messages a second of motion, 2.6 GB of memory in
    a minute and counting)."""
    from rv12l_dynamics.engine.params import MAX_RATE_HZ
    from rv12l_dynamics.errors import InputError

    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= MAX_RATE_HZ):
        raise InputError(f'--state-rate must be a number of Hz above 0 and at most {MAX_RATE_HZ:g}, got {rate_hz!r}')


def add_robot_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group('robot')
    group.add_argument('--urdf', metavar='PATH',
                       help='robot URDF file (default: the bundled RV12L, config/rv12l.urdf)')
    group.add_argument('--base', default='base_link', metavar='LINK',
                       help='base link of the chain (default: %(default)s)')
    group.add_argument('--tool', default='tool0', metavar='LINK',
                       help='tool link of the chain, where the payload and wrench act '
                            '(default: %(default)s)')
    group.add_argument('--no-payload', action='store_true',
                       help='leave the torch out (default: the 12 kg torch of the model notes)')
    group.add_argument('--payload-mass', type=float, metavar='KG',
                       help=f'torch mass in kg (default: {DEFAULT_TORCH.mass_kg:g})')
    group.add_argument('--payload-com', type=float, nargs=3, metavar=('X', 'Y', 'Z'),
                       help='torch centre of mass in the tool frame, m (default: %s)'
                            % ' '.join(f'{c:g}' for c in DEFAULT_TORCH.com_m))
    group.add_argument('--model', metavar='MODEL.yaml',
                       help='an identified model (rv12l identify -o): its link inertias and payload '
                            'instead of the URDF\'s and the torch options; its URDF and chain unless --urdf')


def robot_from_args(args: argparse.Namespace):
    """The RobotModel the options name (imported here: pinocchio loads in ~0.3 s)."""
    from rv12l_dynamics.robot.model import RobotModel, default_urdf_path

    if getattr(args, 'model', None):
        return _identified_robot(args)
    if args.no_payload:
        payload = Payload.none()
    else:
        payload = Payload(
            mass_kg=DEFAULT_TORCH.mass_kg if args.payload_mass is None else args.payload_mass,
            com_m=DEFAULT_TORCH.com_m if args.payload_com is None else tuple(args.payload_com),
            inertia_kgm2=DEFAULT_TORCH.inertia_kgm2)
    return RobotModel(args.urdf or default_urdf_path(), base_link=args.base, tool_link=args.tool,
                      payload=payload)


def _identified_robot(args: argparse.Namespace):
    from rv12l_dynamics.errors import InputError
    from rv12l_dynamics.identification import modelfile
    from rv12l_dynamics.robot.model import RobotModel, default_urdf_path

    if args.no_payload or args.payload_mass is not None or args.payload_com is not None:
        raise InputError('--model carries the payload: --no-payload, --payload-mass and --payload-com do not '
                         'go with it')
    mf = modelfile.read(args.model)
    robot = RobotModel(args.urdf or mf.urdf or default_urdf_path(), base_link=mf.base_link, tool_link=mf.tool_link,
                       payload=mf.payload)
    return modelfile.apply(mf, robot)


def to_radians(values, degrees: bool) -> list[float]:
    return [math.radians(v) for v in values] if degrees else list(values)


def exit_status_epilog(damaged: bool = True, commands: bool = False) -> str:
    """The exit statuses of a command that writes files (the --help epilog)."""
    return ('exit status: 0 done; '
            + ('1 the bag was damaged or messages were skipped (what could be read was replayed and '
               'written); ' if damaged else '')
            + '2 nothing done: bad input, or an output path refused (taken without --force, or not '
              'something --force may replace: --force replaces only a bag directory or a report '
              'folder this package wrote, never the input, a folder holding it, or another output); '
              '3 an output could not be written (disk full, read-only, no permission; nothing '
              'half-written is left). Leftovers of killed runs (.NAME.partial-PID) are removed by '
              'the next run into the same place.'
            + (' 4 no effort command at all (e.g. a bag without joint_states: the node commands only '
               'once it knows the arm\'s measured state); the reason is a warning line.' if commands else ''))
