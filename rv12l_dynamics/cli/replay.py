"""`rv12l replay`: a recorded bag through torque_node's pipeline offline, its outputs into a new bag."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from rv12l_dynamics.cli.common import exit_status_epilog
from rv12l_dynamics.errors import InputError


def add_replay_options(p: argparse.ArgumentParser) -> None:
    """Options shared with `rv12l report`: which parameters, which topics."""
    node = p.add_argument_group('node (as torque_node would run)')
    node.add_argument('--params-file', metavar='YAML', type=Path,
                      help='the node\'s ROS 2 parameters file, its sections matched as rcl does ("/**/torque_node:" '
                           'in any namespace, "torque_node:" in the root one only, "/cell_1/torque_node:"), '
                           'e.g. config/rv12l.yaml (default: the parameter table defaults, which are '
                           'config/rv12l.yaml\'s values: 500 Hz control rate, 12 kg torch)')
    node.add_argument('-p', '--param', action='append', default=[], metavar='NAME:=VALUE',
                      help='set one parameter after the file, value in YAML, e.g. -p control_rate_hz:=1000.0 '
                           '(repeatable)')
    node.add_argument('--namespace', default='', metavar='NS',
                      help='the node\'s namespace, e.g. /cell1: its relative topics (joint_states, '
                           'effort_controller/commands, ~/feedforward) resolve under it (default: none)')
    node.add_argument('--topic', action='append', default=[], metavar='FROM:=TO',
                      help='remap a topic as --ros-args -r does, e.g. joint_states:=/cell1/joint_states '
                           '(repeatable; inputs joint_states, joint_trajectory, tool_wrench; outputs '
                           'effort_controller/commands, ~/feedforward, ~/torque_terms, /diagnostics)')
    node.add_argument('--no-columnar', dest='columnar', action='store_false',
                      help='run every cycle through the one-message-at-a-time path (the oracle of the '
                           'columnar fast path, whose output is the same byte for byte; default: fast path)')


def options_from_args(args: argparse.Namespace, **kw):
    from rv12l_dynamics.bags.replay import ReplayOptions, parse_param

    params = dict(parse_param(p) for p in args.param)
    return ReplayOptions(params_file=args.params_file, parameters=params, namespace=args.namespace,
                         remaps=list(args.topic), columnar=args.columnar, **kw)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'replay', help='replay a bag through the torque pipeline offline (no ROS needed)',
        description='Replay a recorded ROS 2 bag (sqlite3 or MCAP) through torque_node\'s pipeline, '
                    'without ROS: its joint_states, joint_trajectory and tool_wrench messages go in '
                    'as the live node receives them (at their bag log times), the control cycle runs '
                    'at control_rate_hz on the bag\'s clock, and everything the node would publish '
                    '(effort_controller/commands, ~/feedforward, ~/torque_terms, /diagnostics) is '
                    'written to a new bag, stamped with the cycle times. Same bag and parameters, same '
                    'output, byte for byte. Prints a summary: samples, duration (s), jumps by kind, '
                    'peak |torque| per joint (N m), speed (x real time). Given a folder of bags, '
                    'replays them in parallel and writes one summary table (CSV) with them: into the '
                    'folder itself, or into -o DIR (for a read-only folder or the installed bags). '
                    'A bag that cannot be replayed or written is a row of that table with its error; '
                    'the others go on.',
        epilog=exit_status_epilog(commands=True))
    p.add_argument('bag', type=Path, metavar='BAG',
                   help='a bag folder (with metadata.yaml), or a folder of bag folders')
    p.add_argument('-o', '--output', type=Path, metavar='OUT',
                   help='output bag folder (default: BAG_replay beside BAG); for a folder of bags, the '
                        'folder (made if missing) that receives every <bag>_replay and '
                        'replay_summary.csv (default: the input folder, each beside its bag)')
    p.add_argument('--force', action='store_true',
                   help='replace an existing output bag, the --report folder and a folder\'s summary table '
                        'if this package wrote them (only a bag directory: metadata.yaml and its storage files; '
                        'default: refuse)')
    p.add_argument('--with-inputs', action='store_true',
                   help='copy the input topics into the output bag too (default: outputs only)')
    p.add_argument('--storage', choices=('sqlite3', 'mcap'),
                   help='output storage (default: mcap, as ros2 bag records since Iron, whatever the '
                        "input's; sqlite3 makes a replay 2-3 times slower)")
    p.add_argument('--progress', action=argparse.BooleanOptionalAction, default=None,
                   help='progress bar on stderr (default: only when stderr is a terminal)')
    p.add_argument('--report', type=Path, metavar='DIR',
                   help='also write the seam report (PNG figures, HTML page, CSV series) to DIR')
    folder = p.add_argument_group('a folder of bags')
    folder.add_argument('--jobs', type=int, metavar='N',
                        help='parallel processes (default: one per core, at most one per bag)')
    folder.add_argument('--table', type=Path, metavar='CSV',
                        help='summary table path (default: replay_summary.csv in -o OUT, else in FOLDER)')
    add_replay_options(p)
    p.set_defaults(run=run)


def say(command: str, notes) -> None:
    """What the output guard cleaned up, on stderr."""
    for note in notes:
        print(f'rv12l {command}: {note}', file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.bags.outputs import BAG, EXIT_WRITE_FAILED, claim
    from rv12l_dynamics.bags.replay import default_output, find_bags, format_table, replay_bag, replay_folder

    bag: Path = args.bag
    is_folder = bag.is_dir() and not (bag / 'metadata.yaml').is_file() and find_bags(bag)
    if is_folder:
        if args.report is not None:
            raise InputError(f'--report is for one bag; {bag} is a folder of bags (rv12l report on each '
                             '<bag>_replay draws it)')
        if args.jobs is not None and args.jobs < 1:
            raise InputError(f'--jobs must be >= 1, got {args.jobs}')
        opts = options_from_args(args, with_inputs=args.with_inputs, force=args.force, storage=args.storage)
        summaries, errors, table = replay_folder(bag, opts, workers=args.jobs, table=args.table,
                                                 output_dir=args.output)
        print(format_table(summaries))
        print(f'summary table: {table}' if table is not None else 'summary table: not written')
        for err in errors:
            print(f'rv12l replay: error: {err}', file=sys.stderr)
        if any(e.exit_status == EXIT_WRITE_FAILED for e in errors):
            return EXIT_WRITE_FAILED
        if errors and not summaries:
            return 2
        return 1 if errors or any(s.exit_status for s in summaries) else 0
    opts = options_from_args(args, with_inputs=args.with_inputs, force=args.force, storage=args.storage,
                             progress=args.progress, record=args.report is not None)
    output = args.output or default_output(bag)
    # Both outputs claimed before the replay: neither may be the input, around it, or the other.
    target = claim(output, BAG, args.force, inputs=[bag], others=[('--report', args.report)])
    report = None
    if args.report is not None:
        from rv12l_dynamics.report import check_report_dir

        report = check_report_dir(args.report, args.force, inputs=[bag], others=[('-o', output)])
        say('replay', report.notes)
    summary = replay_bag(bag, target, opts)
    print(summary.format())
    if report is not None:
        from rv12l_dynamics.report import write_report

        files = write_report(summary, report)
        print(f'report: {files["html"]}')
    return summary.exit_status
