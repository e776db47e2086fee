"""`rv12l program` (issue 18 item 3): the ladder-graph choice of start branches over a program."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rv12l_dynamics.cli import main
from rv12l_dynamics.planning.program import ProgramError, load_program, plan_program, program_from_dict
from rv12l_dynamics.robot.model import RobotModel

THREE = Path(__file__).parent / 'data' / 'program_three_seams.yaml'


@pytest.fixture(scope='module')
def robot():
    return RobotModel.default()


@pytest.fixture(scope='module')
def plan(robot):
    return plan_program(robot, load_program(THREE, robot))


def test_the_best_start_of_each_seam_alone_reconfigures_and_the_program_does_not(plan):
    assert plan.greedy_reconfigurations >= 1
    assert plan.reconfigurations == 0
    branches = [c.chosen.branch for c in plan.choices]
    assert len(set(branches)) == 1, branches
    assert all(c.chosen.report.ok for c in plan.choices)
    # at least one seam gave up its best start alone for the program, and says why
    given_up = [c for c in plan.choices if c.chosen is not c.alone_best]
    assert given_up and all('instead of its best start alone' in c.reason for c in given_up)


def test_the_whole_program_is_one_continuous_motion_within_the_speed_limits(plan, robot):
    traj = plan.trajectory
    assert np.all(np.diff(traj.t_s) > 0)
    names = [name for name, _, _ in plan.segments]
    assert names == ['a', 'air move to b', 'b', 'air move to c', 'c']
    # seams and air moves meet: no step in q at the joins, nor in the velocity (all rest to rest)
    step = np.abs(np.diff(traj.q, axis=0)).max(axis=0)
    assert np.all(step < robot.limits.velocity_rad_s * 0.02 * 1.01)
    assert np.all(np.abs(traj.qd).max(axis=0) <= robot.limits.velocity_rad_s)
    for name, a, b in plan.segments:
        k = np.searchsorted(traj.t_s, [a, b])
        assert np.allclose(traj.qd[k], 0.0, atol=1e-9), name
    assert traj.tau is not None and traj.tau.shape == traj.q.shape


def test_the_cli_writes_one_bag_that_replays_without_a_jump(tmp_path, capsys, plan):
    bag = tmp_path / 'program_bag'
    assert main(['program', str(THREE), '-o', str(bag)]) == 0
    out = capsys.readouterr().out
    assert '0 reconfigurations between seams' in out and "each seam's best start alone: 2" in out
    assert (bag / 'metadata.yaml').is_file()
    from rv12l_dynamics.bags.replay import replay_bag

    summary = replay_bag(bag)
    assert summary.inputs['joint_trajectory'] == 1 and not summary.rejected, summary.format()
    assert summary.commands > 0
    assert not [e for e in summary.events if e.severity.name == 'ERROR'], summary.format()
    # What the program's warnings count is what the node finds replaying the bag (one rule).
    assert [(e.kind, e.joint, e.severity) for e in plan.trajectory.detections] == \
        [(e.kind, e.joint, e.severity) for e in summary.events], summary.format()
    # the report says it is a program, with the seams' branches, and shades them
    out = tmp_path / 'out'
    assert main(['replay', str(bag), '-o', str(out)]) == 0
    assert main(['report', str(out), '-o', str(tmp_path / 'report')]) == 0
    page = (tmp_path / 'report' / 'report.html').read_text()
    assert 'Planned by <code>rv12l program</code>: 3 seams, 0 reconfigurations' in page
    assert 'Program out' in page


def write(tmp_path, doc) -> Path:
    p = tmp_path / 'p.yaml'
    p.write_text(yaml.safe_dump(doc) if not isinstance(doc, str) else doc)
    return p


GOOD = {'xyz_m': [0.85, -0.328, 1.569], 'aot_deg': [-17.7, 35.4, 41.6]}


@pytest.mark.parametrize('doc, message', [
    ({'seams': []}, '`seams:` must be a non-empty list'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'duration_s': 2}]}, 'seam s1: no end pose'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'speed_m_s': 0.1}]}, 'seam s1: start and end are the same'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': {'xyz_m': [1, 2], 'aot_deg': [0, 0, 0]}, 'duration_s': 1}]},
     'seam s1: end: xyz_m: must be 3 finite numbers'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD}]}, 'seam s1: give one of speed_m_s'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'duration_s': 2, 'speed': 3}]}, "unknown keys ['speed']"),
    ({'sems': []}, "unknown program keys ['sems']"),
    ('seams: [ {name: a', 'not a readable YAML program'),
    # a key pasted twice: PyYAML kept the last silently (this seam ran at 0.3 m/s, not 0.1)
    ('seams:\n  - name: s1\n    speed_m_s: 0.1\n    speed_m_s: 0.3\n', "key 'speed_m_s' given twice (line 4)"),
    # a quoted number was taken as the number
    ('seams:\n  - {name: s1, start: {xyz_m: [0.85, -0.328, 1.569], aot_deg: [-17.7, 35.4, 41.6]}, '
     'end: {xyz_m: [0.956, -0.257, 1.279], aot_deg: [-40.2, 25.7, 82.3]}, speed_m_s: "0.3"}\n',
     "seam s1: speed_m_s: must be a number in (0, 5] m/s, got '0.3' (a quoted string: write the number "
     'without quotes)'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': {'xyz_m': [0.85, '-0.3', 1.569], 'aot_deg': [-17.7, 35.4, 41.6]},
                 'duration_s': 1}]}, 'seam s1: end: xyz_m: must be 3 finite numbers (m), got'),
    ({'home_deg': [0, 0, 0, 0, 0, 'x'], 'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'duration_s': 1}]},
     'home_deg: must be 6 finite numbers'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'duration_s': 1, 'wrench': {'force_n': 5}}]},
     'seam s1: wrench force_n: must be 3 finite numbers'),
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'duration_s': 1, 'wrench': {'force_n': [0, 0, True]}}]},
     'seam s1: wrench force_n: must be 3 finite numbers'),
    ({'seams': [{'name': 'air move home', 'start': GOOD, 'end': GOOD, 'duration_s': 1}]}, 'may not start with "air move"'),
    ({'seams': [{'name': f's{i}', 'start': GOOD, 'end': GOOD, 'duration_s': 1} for i in range(201)]},
     '201 seams: at most 200'),
    ({'dt_s': 0.001, 'seams': [{'name': 's1', 'start': GOOD, 'end': GOOD, 'duration_s': 3600}]},
     'seam s1: 3600 s is 3600000 samples'),
    # (a 300-digit sample count in the line before)
    ({'seams': [{'name': 's1', 'start': GOOD, 'end': {'xyz_m': [0.85, -0.3, 1.569], 'aot_deg': [-17.7, 35.4, 41.6]},
                 'speed_m_s': 1e-300}]}, 'seam s1: 5.25e+298 s is 5.25e+300 samples of dt_s 0.01 s; at most 100000'),
])
def test_a_malformed_program_is_one_line_naming_the_segment(tmp_path, robot, doc, message):
    with pytest.raises(ProgramError, match=None) as err:
        load_program(write(tmp_path, doc), robot)
    assert message in str(err.value) and '\n' not in str(err.value)


def test_an_unreachable_seam_is_one_line_naming_it(tmp_path, robot, capsys):
    far = {'xyz_m': [3.0, 0.0, 1.0], 'aot_deg': [0, 90, 0]}
    p = write(tmp_path, {'dt_s': 0.05, 'seams': [{'name': 'far_one', 'start': far, 'end': GOOD, 'duration_s': 1}]})
    assert main(['program', str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('rv12l program: error:') and 'seam far_one: start pose' in err and '\n' not in err
    assert main(['program', str(tmp_path / 'missing.yaml')]) == 2
    assert 'no such program file' in capsys.readouterr().err


def test_a_seam_no_start_welds_without_a_jump_is_refused_with_its_name(tmp_path, robot):
    # (found by sampling random seams: every IK start of this one jumps)
    doc = yaml.safe_load(THREE.read_text())
    doc['seams'][1] = {'name': 'hopeless', 'duration_s': 2.0,
                       'start': {'xyz_m': [0.552, 0.226, 1.181], 'aot_deg': [-1.2, 116.6, -25.7]},
                       'end': {'xyz_m': [0.579, 0.219, 1.224], 'aot_deg': [-30.5, 132.5, 7.2]}}
    with pytest.raises(ProgramError, match='seam hopeless: no start configuration welds it without a jump'):
        plan_program(robot, program_from_dict(doc, robot))


def test_the_shipped_ten_seam_program_loads(robot):
    program = load_program(Path(__file__).parents[1] / 'config' / 'program_ten_seams.yaml', robot)
    assert len(program.seams) == 10 and program.home_rad is not None
    assert all(s.duration_s > 0 for s in program.seams)


def test_numbers_yaml_reads_as_strings_are_numbers(tmp_path, robot):
    """PyYAML (YAML 1.1) reads 5e-3 as the string '5e-3'."""
    p = write(tmp_path, 'dt_s: 5e-3\nseams:\n  - {name: s1, start: {xyz_m: [0.85, -0.328, 1.569], aot_deg: [-17.7, 35.4, 41.6]},'
                        ' end: {xyz_m: [0.956, -0.257, 1.279], aot_deg: [-40.2, 25.7, 82.3]}, duration_s: 2e0}\n')
    program = load_program(p, robot)
    assert program.dt_s == 0.005 and program.seams[0].duration_s == 2.0


def test_fast_air_moves_are_stretched_within_the_torque_and_acceleration_limits(robot):
    from rv12l_dynamics.engine.jumps import JumpThresholds

    doc = yaml.safe_load(THREE.read_text())
    doc['air_speed_share'] = 1.0
    doc['home_deg'] = [0, 60, 60, 0, 60, 0]
    plan = plan_program(robot, program_from_dict(doc, robot))
    acc = JumpThresholds.for_robot(robot).acceleration_rad_s2
    limit = np.array([acc[n] for n in robot.joint_names])
    assert len(plan.air_moves) == 4
    for air in plan.air_moves:
        assert np.all(np.abs(air.tau) <= robot.limits.effort_nm)
        assert np.all(np.abs(air.qdd) <= limit)
    assert plan.kinds == ['air', 'seam', 'air', 'seam', 'air', 'seam', 'air']
    assert not [w for w in plan.warnings if w.startswith('home_deg') or 'ERROR' in w], plan.warnings


def test_each_reason_agrees_with_the_choice(plan):
    for c in plan.choices:
        if c.chosen is not c.alone_best and c.chosen.branch == c.alone_best.branch:
            assert 'would reconfigure' not in c.reason, c.reason


def test_the_seams_process_wrench_is_in_the_program_bag(tmp_path, robot):
    from rv12l_dynamics.bags.replay import read_messages

    doc = yaml.safe_load(THREE.read_text())
    doc['seams'][1]['wrench'] = {'force_n': [0.0, 0.0, -20.0], 'frame': 'tool'}
    p = write(tmp_path, doc)
    bag = tmp_path / 'bag'
    assert main(['program', str(p), '-o', str(bag)]) == 0
    topics = {topic for topic, _, _ in read_messages(bag)}
    assert '/tool_wrench' in topics
