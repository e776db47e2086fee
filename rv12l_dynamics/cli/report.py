"""`rv12l report`: the paper's figures 4-7 for a seam in a bag: positions, torques, jumps, eq. 2 terms."""

from __future__ import annotations

import argparse
from pathlib import Path

from rv12l_dynamics.cli.common import exit_status_epilog
from rv12l_dynamics.cli.replay import add_replay_options, options_from_args, say


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'report', help='figures and tables of a seam in a bag (replays it offline)',
        description='Replay a bag as `rv12l replay` does (no output bag), or read a recording of a '
                    'live torque_node (a bag holding torque_node/feedforward), and write the seam report '
                    'into DIR: positions.png (joint positions, deg, over time: the paper\'s figs. 4 '
                    'and 6), torques.png (drive torques, N m: figs. 5 and 7), torque_terms.png (the '
                    'eq. 2 breakdown: inertial, Coriolis + centrifugal, gravity, external), with the '
                    'jump detector\'s events marked and labelled; report.html (one self-contained '
                    'page, images embedded, events table); series.csv and events.csv. Times are s '
                    'since the bag\'s first input message. A recording\'s messages are matched to its '
                    'first feedforward message\'s joints by name; one without a value per joint is '
                    'skipped and counted. Commanded torques in a recording that are not finite (inf or '
                    'nan) give a warning line, NON-FINITE in the summary, red crosses in torques.png '
                    'and exit status 1: the report is written, but a CI check should fail.',
        epilog=exit_status_epilog(commands=True))
    p.add_argument('bag', type=Path, metavar='BAG', help='a bag folder (sqlite3 or MCAP, with metadata.yaml)')
    p.add_argument('-o', '--output', type=Path, required=True, metavar='DIR', help='report folder (created)')
    p.add_argument('--title', help='title of the figures and page (default: "Seam <bag name>")')
    p.add_argument('--force', action='store_true',
                   help='replace DIR if it holds a report this package wrote (never other files; '
                        'default: refuse)')
    p.add_argument('--progress', action=argparse.BooleanOptionalAction, default=None,
                   help='progress bar on stderr (default: only when stderr is a terminal)')
    add_replay_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.bags.replay import replay_bag
    from rv12l_dynamics.report import check_report_dir, write_report

    from rv12l_dynamics.bags.recording import is_recording, summary_from_recording

    target = check_report_dir(args.output, args.force, inputs=[args.bag])
    say('report', target.notes)
    if is_recording(args.bag, args.namespace or ''):
        # A recording of a live torque_node: draw what it published, do not replay.
        summary = summary_from_recording(args.bag, args.namespace or '')
    else:
        summary = replay_bag(args.bag, None, options_from_args(args, record=True, progress=args.progress))
    print(summary.format())
    if not summary.commands:
        print('report: not written (nothing to draw)')
        return summary.exit_status
    files = write_report(summary, target, title=args.title)
    print(f'report: {files["html"]} (+ {", ".join(n for n in files if n not in ("html", "report.html"))})')
    return summary.exit_status
