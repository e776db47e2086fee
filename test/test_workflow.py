"""The welding engineer's chain as commands (issue 14.1-3): `rv12l plan -o`, `rv12l replay -o`,
`rv12l report` of the plan bag and of the replay's output, each a process of its own."""

from __future__ import annotations

import csv
import json
from pathlib import Path
import re

import numpy as np
import pytest

from test_cli_plan import PAPER_Q1_DEG, PAPER_Q2_DEG, SEAM
from test_replay import rv12l_cli

START_DELAY_S = 0.2
"""The plan bag's trajectory takes effect 0.2 s after its first message (synthbags.Recording)."""


def _csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline='', encoding='utf-8') as f:
        return list(csv.DictReader(f))


def _line(text: str, head: str) -> str:
    (line,) = [ln.strip() for ln in text.splitlines() if ln.strip().startswith(head)]
    return line


def _clamped(text: str) -> int:
    return int(re.search(r'(\d+) cycles beyond effort limits', text).group(1))


def _chain(tmp_path: Path, initial) -> dict:
    """plan -o PLAN (JSON, samples), replay PLAN -o OUT --report R_REPLAY, report OUT, report PLAN."""
    plan_bag, out = tmp_path / 'plan', tmp_path / 'out'
    planned = rv12l_cli('plan', *SEAM, '--initial', *initial, '-o', str(plan_bag), '--json', '--samples')
    assert planned.returncode == 0, planned.stderr
    replay = rv12l_cli('replay', str(plan_bag), '-o', str(out), '--report', str(tmp_path / 'r_replay'))
    assert replay.returncode == 0, replay.stdout + replay.stderr
    report_out = rv12l_cli('report', str(out), '-o', str(tmp_path / 'r_out'))
    assert report_out.returncode == 0, report_out.stdout + report_out.stderr
    report_plan = rv12l_cli('report', str(plan_bag), '-o', str(tmp_path / 'r_plan'))
    assert report_plan.returncode == 0, report_plan.stdout + report_plan.stderr
    return {'plan': json.loads(planned.stdout), 'replay': replay.stdout, 'report_out': report_out.stdout,
            'report_plan': report_plan.stdout,
            **{k: {'events': _csv(tmp_path / k / 'events.csv'), 'series': _csv(tmp_path / k / 'series.csv')}
               for k in ('r_replay', 'r_out', 'r_plan')}}


def _agree(c: dict) -> None:
    """The reports of the plan bag (replayed) and of the replay's output (read as recorded)
    say what the replay said: the same events (kind, joint, time), clamped cycles, inputs,
    jumps and torques."""
    events = [(e['t_s'], e['kind'], e['joint'], e['severity']) for e in c['r_replay']['events']]
    for k in ('r_out', 'r_plan'):
        assert [(e['t_s'], e['kind'], e['joint'], e['severity']) for e in c[k]['events']] == events, k
    for text in (c['report_out'], c['report_plan']):
        assert _clamped(text) == _clamped(c['replay'])
        for head in ('inputs:', 'jumps:'):
            assert _line(text, head) == _line(c['replay'], head)
    assert 'a recording of torque_node' in c['report_out']
    cols = ['t_s'] + [f'tau_nm.joint_{i}' for i in range(1, 7)]
    for k in ('r_out', 'r_plan'):
        assert [[r[c_] for c_ in cols] for r in c[k]['series']] == \
               [[r[c_] for c_ in cols] for r in c['r_replay']['series']], k


def _on_knots(series: list[dict[str, str]], dt_s: float, n: int) -> list[tuple[int, int]]:
    """(row, plan sample) for the cycles that fall on the plan's samples (t from the bag start)."""
    out = []
    for i, r in enumerate(series):
        k = (float(r['t_s']) - START_DELAY_S) / dt_s
        if abs(k - round(k)) < 1e-6 and 0 < round(k) < n - 1:
            out.append((i, int(round(k))))
    return out


def test_a_planned_smooth_seam_replays_into_its_torques_and_its_reports_agree(tmp_path):
    """The paper's 3.3.2 seam from its second vector: replayed, the commanded torques at the
    plan's samples are the planner's RNEA torques, within 1e-3 N m (series.csv carries 9
    significant digits; the cycle time is a float of ~1.7e9 s, see test_replay's
    test_replay_torques_match_the_planner_at_its_samples)."""
    c = _chain(tmp_path, PAPER_Q2_DEG)
    s = c['plan']['samples']
    tau = np.array(s['tau_nm'])
    assert 'inputs: joint_states 2750, joint_trajectory 1' in c['replay']
    assert 'rejected' not in _line(c['replay'], 'inputs:')
    assert _line(c['replay'], 'jumps:') == 'jumps: none'
    series = c['r_out']['series']
    assert {r['source'] for r in c['r_replay']['series'][: len(series) // 2]} >= {'trajectory'}
    knots = _on_knots(series, c['plan']['dt_s'], len(s['t_s']))
    assert len(knots) > 400
    cols = [f'tau_nm.joint_{i}' for i in range(1, 7)]
    worst = max(float(np.max(np.abs(np.array([float(series[i][c_]) for c_ in cols]) - tau[k]))) for i, k in knots)
    assert worst < 1e-3
    _agree(c)


def test_a_planned_jump_seam_replays_into_its_jump_and_its_reports_agree(tmp_path):
    """From the paper's first vector joint_1 flips 179 deg at t = 2.35 s: the trajectory is
    refused at receipt (over the URDF speed limit, with the reason), the ideal tracking's
    joint_states still carry the jump, and the replay reports it as an ERROR on joint_1
    there, with torques beyond the effort limits; both reports say the same."""
    c = _chain(tmp_path, PAPER_Q1_DEG)
    (jump,) = c['plan']['jumps']
    t_jump = START_DELAY_S + jump['time_s']
    assert 'rejected: joint_trajectory 1' in c['replay'] and 'over its URDF velocity limit' in c['replay']
    errors = [e for e in c['r_replay']['events'] if e['severity'] == 'ERROR']
    assert errors and {e['joint'] for e in errors} >= {'joint_1'}
    assert all(abs(float(e['t_s']) - t_jump) < 0.05 for e in errors)
    assert _clamped(c['replay']) > 0
    _agree(c)


def test_a_trajectory_only_bag_replays_into_no_command_and_says_why(tmp_path):
    """One JointTrajectory and no joint_states (what plan -o wrote before): exit status 4, one
    line naming the missing joint_states; the report says the same."""
    from rv12l_dynamics.planning.planner import plan_joint
    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    robot = RobotModel.default()
    tr = plan_joint(robot, np.zeros(6), np.radians([10, 20, 10, 0, 30, 0]), 1.0, 0.01)
    # No joint_states: the first would come 10 s in, after the recording's end.
    rec = Recording(robot.joint_names, tr.t_s, tr.q, tr.qd, tr.qdd, state_offset_s=10.0)
    bag = write_recording(rec, tmp_path / 'traj_only')
    out = rv12l_cli('replay', str(bag), '-o', str(tmp_path / 'out'))
    assert out.returncode == 4, out.stdout + out.stderr
    (why,) = [ln for ln in out.stdout.splitlines() if 'no effort command' in ln]
    assert 'no joint_states on /joint_states' in why
    rep = rv12l_cli('report', str(bag), '-o', str(tmp_path / 'rep'))
    assert rep.returncode == 4 and 'no effort command' in rep.stdout and not (tmp_path / 'rep').exists()
    assert '4 no effort command' in rv12l_cli('replay', '--help').stdout


def test_a_trajectory_on_another_name_is_said_with_its_remedy(tmp_path):
    """replay --namespace /cell1 of a bag whose trajectory is on /arm_controller/joint_trajectory:
    the measured-state compensation is replayed (exit 0) and one warning line names the unused
    topic and the --topic rule that uses it; with that rule the trajectory is read."""
    import sys

    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.planning.planner import plan_seam
    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'scripts'))
    import make_bags

    robot = RobotModel.default()
    tr = plan_seam(robot, *make_bags.SEAM, make_bags.DURATION_S, make_bags.DT_S,
                   q_start_deg=make_bags.Q_SMOOTH_DEG, with_torques=False, detect=False)
    bag = write_recording(Recording(robot.joint_names, tr.t_s, tr.q, tr.qd, tr.qdd), tmp_path / 'cell1',
                          topics={'joint_states': '/cell1/joint_states',
                                  'joint_trajectory': '/arm_controller/joint_trajectory'})
    out = rv12l_cli('replay', str(bag), '--namespace', '/cell1', '-o', str(tmp_path / 'a'))
    assert out.returncode == 0, out.stdout + out.stderr
    (line,) = [ln for ln in out.stdout.splitlines() if 'present but unused' in ln]
    assert '/arm_controller/joint_trajectory' in line and '/cell1/joint_trajectory' in line
    assert line.endswith('--topic joint_trajectory:=/arm_controller/joint_trajectory')
    assert 'joint_trajectory' not in _line(out.stdout, 'inputs:')
    fixed = rv12l_cli('replay', str(bag), '--namespace', '/cell1', '-o', str(tmp_path / 'b'),
                      '--topic', 'joint_trajectory:=/arm_controller/joint_trajectory')
    assert fixed.returncode == 0, fixed.stdout + fixed.stderr
    assert _line(fixed.stdout, 'inputs:') == 'inputs: joint_states 2750, joint_trajectory 1'
    assert 'present but unused' not in fixed.stdout
