"""The `rv12l` command line: one tool, a subcommand per job (also `ros2 run rv12l_dynamics rv12l`)."""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import TYPE_CHECKING

from rv12l_dynamics.entry_points import interrupted
from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.heap import keep_heap

if TYPE_CHECKING:
    from collections.abc import Sequence

# Subcommand modules of this package, each with add_parser(subparsers) and run(args) -> int.
# Imported lazily so that `rv12l --help` stays fast.
COMMANDS = ('point', 'params', 'ik', 'plan', 'program', 'play', 'replay', 'report', 'excite', 'identify')


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='rv12l',
        description='Dynamics of a 6-axis arc-welding arm: feedforward torques, seam planning, '
                    'jump detection. Angles typed here are degrees unless an option says '
                    'otherwise; JSON output is SI (rad, rad/s, N m).')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name in COMMANDS:
        importlib.import_module(f'rv12l_dynamics.cli.{name}').add_parser(sub)
    parser.set_defaults(subcommands=sub.choices)  # (name -> its parser: see main)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (2 for a user's mistake, 3 for an output the disk
    refused, with a one-line message)."""
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        # The subcommand's usage and name, not the top level's ('rv12l: error: unrecognized
        # arguments: --duraton 5' after `rv12l plan ...`).
        args.subcommands[args.command].error(f'unrecognized arguments: {" ".join(unknown)}')
    keep_heap()  # replay and plan evaluate in blocks: without page faults (heap.py)
    try:
        return int(args.run(args) or 0)
    except Rv12lError as err:
        print(f'rv12l {args.command}: error: {err}', file=sys.stderr)
        return getattr(err, 'exit_status', 2)
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        # (what it was writing is not left behind: outputs are atomic, bags/outputs.py)
        return interrupted(f'rv12l {args.command}')


if __name__ == '__main__':
    from rv12l_dynamics.entry_points import rv12l

    sys.exit(rv12l())  # (as the console script: its SIGINT handling)
