"""`rv12l program`: plan a welding program (seams and air moves) over every IK branch."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import textwrap
import time

import numpy as np

from rv12l_dynamics.cli.common import DefaultsHelpFormatter, add_robot_options, exit_status_epilog, robot_from_args

EXAMPLE = '''example program file (YAML; poses X Y Z in m and the paper's A O T in deg):

  dt_s: 0.01              # sample step of the planned motion, s
  air_speed_share: 0.5    # air moves at this share of the URDF joint speed limits
  home_deg: [0, 60, 60, 0, 60, 0]   # optional: start and end there (not a singular pose)
  seams:
    - name: fillet_1
      start: {xyz_m: [0.8, 0.3, 1.2], aot_deg: [0, 90, 0]}
      end:   {xyz_m: [0.8, -0.3, 1.2], aot_deg: [0, 90, 0]}
      speed_m_s: 0.3      # peak welding speed along the seam (or duration_s)
      via: []             # optional poses passed through, in order
      wrench: {force_n: [0, 0, -20], torque_nm: [0, 0, 0], frame: tool}   # optional

'''


class _Formatter(DefaultsHelpFormatter):
    """The description wrapped; the epilog's example kept as typed (a YAML block to copy)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith('example program file'):
            head, _, tail = text.partition('\n\n  ')
            example, _, statuses = ('  ' + tail).partition('\n\n')
            return head + '\n\n' + example + '\n\n' + textwrap.fill(statuses, width, initial_indent=indent,
                                                                   subsequent_indent=indent)
        return super()._fill_text(text, width, indent)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        'program', help='plan a welding program: the start branch of every seam, no jump, fewest reconfigurations',
        description='Plan every seam of a program from every IK solution of its start pose (each branch and '
                    'each whole turn of joints 4 and 6), then choose the sequence of starts that welds '
                    'every seam without a jump, reconfigures the fewest times in the air moves between '
                    'seams, then has the fewest jump-detector warnings and torque steps, then takes the '
                    'least time (a graph search over the ladder of starts). Prints the chosen start '
                    'of each seam and why, and the alternatives; -o writes the whole program as one '
                    'bag (a /joint_trajectory and the ideal /joint_states, as `rv12l plan -o`), which '
                    '`rv12l replay` and `rv12l report` take.',
        epilog=EXAMPLE + exit_status_epilog(damaged=False),
        formatter_class=_Formatter)
    p.add_argument('program', type=Path, metavar='PROGRAM.yaml', help='the program file')
    p.add_argument('-o', '--output', type=Path, metavar='BAG', help='write the whole program as a bag here')
    p.add_argument('--force', action='store_true', help='replace a bag this package wrote at -o')
    p.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3', help='bag storage of -o')
    p.add_argument('--json', action='store_true', help='print the plan as JSON (SI units) instead of text')
    add_robot_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from rv12l_dynamics.planning.program import load_program, plan_program

    target = None
    if args.output is not None:
        from rv12l_dynamics.bags.outputs import BAG, claim

        target = claim(args.output, BAG, args.force)
        for note in target.notes:
            print(f'rv12l program: {note}', file=sys.stderr)
    robot = robot_from_args(args)
    program = load_program(args.program, robot)
    t0 = time.perf_counter()

    def progress(i: int, n: int, name: str) -> None:
        if not args.json and sys.stderr.isatty():
            print(f'\rplanning seam {i + 1} of {n} ({name}) from every start...', end='', file=sys.stderr, flush=True)
    plan = plan_program(robot, program, progress)
    if not args.json and sys.stderr.isatty():
        print('\r' + ' ' * 70 + '\r', end='', file=sys.stderr)
    elapsed = time.perf_counter() - t0
    for w in plan.warnings:
        print(f'rv12l program: warning: {w}', file=sys.stderr)
    if target is not None:
        _write(plan, target, args)
    if args.json:
        print(json.dumps(dict(plan.as_dict(), planning_s=elapsed), indent=1))
        return 0
    _print(plan, args.program, elapsed)
    if target is not None:
        print(f'wrote {target.path} ({plan.duration_s:.2f} s of motion)')
    return 0


def _print(plan, path: Path, elapsed_s: float) -> None:
    seams = len(plan.choices)
    greedy = plan.greedy_reconfigurations
    print(f'program {path}: {seams} seam{"s" * (seams != 1)}, {len(plan.air_moves)} air move'
          f'{"s" * (len(plan.air_moves) != 1)}, {plan.duration_s:.2f} s; '
          f'{plan.reconfigurations} reconfigurations between seams (each seam\'s best start alone: {greedy}); '
          f'planned in {elapsed_s:.1f} s')
    for (name, a, b), kind in zip(plan.segments, plan.kinds):
        choice = next((c for c in plan.choices if c.seam.name == name), None) if kind == 'seam' else None
        if choice is None:
            print(f'  {a:8.2f}-{b:8.2f} s  {name}')
            continue
        q0 = ', '.join(f'{v:.2f}' for v in np.degrees(choice.chosen.traj.q[0]))
        share = float(np.max(choice.chosen.report.peak_torque_nm / plan.effort_limits_nm))
        print(f'  {a:8.2f}-{b:8.2f} s  seam {name}: start ({q0}) deg, peak torque {share:.0%} of its limit')
        print(f'      {choice.reason}')
        if choice.alternatives:
            shown = choice.alternatives[:4]
            more = len(choice.alternatives) - len(shown)
            print('      not chosen: ' + '; '.join(shown) + (f'; and {more} more' if more > 0 else ''))


def _write(plan, target, args) -> Path:
    from rv12l_dynamics.bags.replay import PLAN_KEY
    from rv12l_dynamics.planning.planner import write_bag

    first = plan.choices[0].chosen
    record = {'start_branch': first.branch,
              'q0_deg': [round(v, 4) for v in np.degrees(plan.trajectory.q[0]).tolist()],
              'verdict': 'smooth', 'recommendation': None,
              'program': dict(plan.as_dict(), time_offset_s=TRAJECTORY_DELAY_S)}
    wrench, frame = _wrench_of(plan)
    return write_bag(plan.trajectory, target, storage=args.storage, custom={PLAN_KEY: json.dumps(record)},
                     wrench=wrench, wrench_frame=frame)


TRAJECTORY_DELAY_S = 0.2
"""The bag's trajectory starts this long after its first message (planner.write_bag's
Recording.start_delay_s): where the report puts the program's segments."""


def _wrench_of(plan):
    """The seams' process wrenches as a function of the program's time (zero in the air), and
    the link they are given in; (None, '') when no seam has one."""
    spans = [(a, b, c.seam.wrench) for (name, a, b), kind in zip(plan.segments, plan.kinds) if kind == 'seam'
             for c in plan.choices if c.seam.name == name and c.seam.wrench is not None]
    if not spans:
        return None, ''
    seam = next(c.seam for c in plan.choices if c.seam.wrench is not None)
    frame = plan.robot_links[1] if seam.wrench_frame == 'tool' else plan.robot_links[0]

    def at(t_s: float):
        for a, b, w in spans:
            if a <= t_s < b:
                return w[:3], w[3:]
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    return at, frame
