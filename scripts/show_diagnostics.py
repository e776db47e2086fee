#!/usr/bin/env python3
"""Print the /diagnostics of a bag as an operator reads them: each status that is not OK,
once per change of its message, with the time since the bag's first message (a recording
made under use_sim_time stamps what came before the first /clock at 0: "before /clock").

    .venv/bin/python scripts/show_diagnostics.py demo_output/paper_seam_jump/recorded

On a ROS machine `ros2 topic echo /diagnostics` or rqt_robot_monitor show the same statuses
live; this reads a recording (of the node, or a replay's output bag).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import textwrap

LEVELS = {0: 'OK', 1: 'WARN', 2: 'ERROR', 3: 'STALE'}


def non_ok_statuses(bag: Path):
    """(seconds since the bag's first message, or None before the first /clock of a recording
    under use_sim_time, level name, status name, message, values) of every non-OK status whose
    message differs from that status's previous one."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    last: dict[str, str] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        # The recorder's clock reads 0 until the first /clock: time from the first message after it.
        t0 = next((t for _, t, _ in reader.messages(connections=conns) if t > 0), reader.start_time)
        for conn, t_ns, raw in reader.messages(connections=conns):
            for status in reader.deserialize(raw, conn.msgtype).status:
                level = status.level if isinstance(status.level, int) else int.from_bytes(status.level, 'little')
                if level == 0 or last.get(status.name) == status.message:
                    last[status.name] = status.message
                    continue
                last[status.name] = status.message
                yield ((t_ns - t0) * 1e-9 if t_ns > 0 else None, LEVELS.get(level, str(level)), status.name, status.message,
                       {kv.key: kv.value for kv in status.values})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', type=Path)
    ap.add_argument('--values', action='store_true', help='print each status\'s KeyValues too')
    ap.add_argument('--skip', action='append', default=[], metavar='CHECK',
                    help='leave out the statuses of this check, e.g. "loop timing" (repeatable)')
    args = ap.parse_args(argv)
    try:
        for t_s, level, name, message, values in non_ok_statuses(args.bag):
            if any(name.endswith(f': {check}') for check in args.skip):
                continue
            when = 'before /clock' if t_s is None else f't = {t_s:.3f} s'
            print(f'[{level}] {when}  {name}')
            print(textwrap.fill(message, 100, initial_indent='    ', subsequent_indent='    '))
            if args.values:
                for k, v in values.items():
                    print(f'      {k} = {v}')
    except Exception as err:  # noqa: BLE001 - any reader error is one line for the user
        print(f'show_diagnostics: error: {args.bag}: {err}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
