#!/usr/bin/env python3
"""Make the shipped bags in bags/ with the package's own planner, and their expected replays.

    .venv/bin/python scripts/make_bags.py            # bags/ and bags/expected/ (refuses to overwrite)
    .venv/bin/python scripts/make_bags.py --force    # remake them all

The bags, as `ros2 bag record` would have written them had a robot tracked the motion:
- paper_seam_jump (sqlite3): example 3.3.2 from q0 = (-130.02, -2.95, 70.594, 72.93,
  -81.23, -68.48) deg: joint 1 reaches its limit and the path changes branch at t = 2.35 s.
- paper_seam_smooth (mcap): the same seam from q0 = (49.977, 67.675, 70.594, 94.864,
  71.475, 32.93) deg: smooth.
  Both: one joint_trajectory goal (the plan, dt 0.01 s, 5 s) logged at the start, taking
  effect 0.2 s later, and joint_states at 500 Hz (the node's control rate) following it.
- seam_with_wrench (mcap): the smooth seam with a process wrench on the torch
  (tool_wrench at 100 Hz in tool0 axes), joint_states at 250 Hz.
- gravity_only (sqlite3): joint_states only, 250 Hz, a slow hand-guided-like joint motion
  with a 0.25 s dropout of joint_states at t = 2 s (the node holds gravity compensation).

Expected outputs (bags/expected/<name>.json) are the replay with config/rv12l.yaml: the
commanded torques every DECIMATION-th cycle and every jump-detector event; test/test_replay.py
replays each bag and compares.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import shutil
import sys

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from rv12l_dynamics.robot.model import RobotModel  # noqa: E402
from rv12l_dynamics.bags.outputs import BAG, claim  # noqa: E402
from rv12l_dynamics.planning.planner import plan_joint, plan_seam  # noqa: E402
from rv12l_dynamics.bags.replay import ReplayOptions, replay_bag  # noqa: E402
from rv12l_dynamics.reference.synthbags import Recording, write_recording  # noqa: E402

SEAM = ((0.5, 0.4, 1.7), (30, 50, 60), (0.3, -0.7, 1.9), (20, -30, 50))
"""Example 3.3.2: start P (m), A O T (deg); end P (m), A O T (deg)."""
Q_JUMP_DEG = (-130.02, -2.95, 70.594, 72.93, -81.23, -68.48)
Q_SMOOTH_DEG = (49.977, 67.675, 70.594, 94.864, 71.475, 32.93)
DURATION_S, DT_S = 5.0, 0.01
DECIMATION = 10
"""Expected torques are kept for every 10th cycle (50 Hz at 500 Hz): small files, every
feature of the seams still sampled (the jump itself is covered by the events)."""
PARAMS = REPO / 'config' / 'rv12l.yaml'


def process_wrench(t_s: float):
    """A welding torch's contact and cable load, N and N m in tool0 axes: mostly along the
    torch, slowly varying as the wire feeds."""
    return ((4.0, -2.5, -30.0 - 5.0 * math.sin(2 * math.pi * 0.8 * t_s)),
            (0.3, 0.2 * math.cos(2 * math.pi * 0.5 * t_s), 0.05))


def recordings(robot: RobotModel) -> dict[str, tuple[Recording, str]]:
    jump = plan_seam(robot, *SEAM, DURATION_S, DT_S, q_start_deg=Q_JUMP_DEG, with_torques=False, detect=False)
    smooth = plan_seam(robot, *SEAM, DURATION_S, DT_S, q_start_deg=Q_SMOOTH_DEG, with_torques=False, detect=False)
    names = robot.joint_names

    def motion(tr, **kw):
        return Recording(names, tr.t_s, tr.q, tr.qd, tr.qdd, **kw)

    q_a = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])
    q_b = np.radians([35.0, 45.0, 30.0, 20.0, 55.0, -30.0])
    guided = plan_joint(robot, q_a, q_b, 4.0, 0.004)

    def guided_state(t_s: float):
        k = int(np.clip(round(t_s / 0.004), 0, len(guided.t_s) - 1))
        return guided.q[k], guided.qd[k]

    return {
        'paper_seam_jump': (motion(jump, state_rate_hz=500.0), 'sqlite3'),
        'paper_seam_smooth': (motion(smooth, state_rate_hz=500.0), 'mcap'),
        'seam_with_wrench': (motion(smooth, state_rate_hz=250.0, wrench=process_wrench), 'mcap'),
        'gravity_only': (Recording(names, states=guided_state, states_duration_s=4.5, state_rate_hz=250.0,
                                   gaps_s=[(2.0, 2.25)]), 'sqlite3'),
    }


def expected_of(summary, decimation: int = DECIMATION) -> dict:
    """The expected replay as JSON: decimated torques (N m) and all detector events."""
    s = summary.series
    sl = slice(0, None, decimation)
    return {
        'bag': summary.bag.name,
        'params_file': 'config/rv12l.yaml',
        'joint_names': list(s.joint_names),
        'cycles': summary.cycles,
        'commands': summary.commands,
        'decimation': decimation,
        't0_ns': int(round(s.t0_s * 1e9)),
        'cycle_index': list(range(0, len(s.t_s), decimation)),
        't_rel_s': [round(float(t - s.t0_s), 9) for t in s.t_s[sl]],
        'tau_nm': s.tau_nm[sl].tolist(),
        'peak_torque_nm': summary.peak_torque_nm,
        'events': [event_dict(e, s.t0_s) for e in s.events],
    }


def event_dict(e, t0_s: float) -> dict:
    return {'kind': e.kind.value, 'joint': e.joint, 'index': int(e.index), 'severity': e.severity.name,
            't_rel_s': round(float(e.t_s - t0_s), 6), 'magnitude': float(e.magnitude),
            'threshold': float(e.threshold), 'unit': e.unit}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--out', type=Path, default=REPO / 'bags', help='folder of the bags (default: %(default)s)')
    ap.add_argument('--force', action='store_true', help='remake bags that exist')
    args = ap.parse_args(argv)
    robot = RobotModel.default()
    (args.out / 'expected').mkdir(parents=True, exist_ok=True)
    for name, (rec, storage) in recordings(robot).items():
        path = args.out / name
        if path.exists():
            if not args.force:
                print(f'{path} exists (use --force to remake it)')
                continue
            claim(path, BAG, force=True)  # only a bag is replaced; anything else there is refused
            shutil.rmtree(path)
        write_recording(rec, path, storage)
        summary = replay_bag(path, None, ReplayOptions(params_file=PARAMS, record=True))
        (args.out / 'expected' / f'{name}.json').write_text(json.dumps(expected_of(summary), indent=1) + '\n')
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f'{path} ({storage}, {size / 1024:.0f} kB): {summary.cycles} cycles, '
              f'{len(summary.events)} events {dict(summary.jumps_by_kind)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
