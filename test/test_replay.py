"""Bag replay: same input same output, the node's conventions, the shipped bags, damaged and wrong bags."""

from __future__ import annotations

import json
import re
from pathlib import Path
import shutil
import subprocess
import sys

import numpy as np
import pytest

from rv12l_dynamics.cli import main as cli_main
from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.bags.outputs import OutputError
from rv12l_dynamics.bags.replay import (
    NodeSetup, ReplayError, ReplayOptions, TopicMap, find_bags, format_table, load_params_file, read_messages,
    replay_bag, replay_folder)
from rv12l_dynamics.reference.synthbags import EPOCH_NS, Recording, write_recording

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
PARAMS = REPO / 'config' / 'rv12l.yaml'
SHIPPED = ('paper_seam_jump', 'paper_seam_smooth', 'seam_with_wrench', 'gravity_only')
NAMES = tuple(f'joint_{i}' for i in range(1, 7))
Q_HOME = np.radians([10.0, 30.0, 20.0, -15.0, 40.0, 5.0])

# Torques against the committed expectations: the replay is deterministic, so on the machine
# that made them they agree exactly; elsewhere only the float rounding of pinocchio's RNEA
# and numpy (another BLAS, another compiler) can differ, ~1e-12 relative. 1e-6 N m absolute
# plus 1e-9 relative is far above that and far below anything a user would care about.
TAU_ATOL_NM = 1e-6
TAU_RTOL = 1e-9


def still_bag(path: Path, seconds: float = 0.5, rate_hz: float = 250.0, storage: str = 'sqlite3',
              topics=None) -> Path:
    """joint_states at rest at Q_HOME: the smallest bag the node does something with."""
    rec = Recording(NAMES, states=lambda t: (Q_HOME, np.zeros(6)), states_duration_s=seconds,
                    state_rate_hz=rate_hz)
    return write_recording(rec, path, storage, topics=topics)


@pytest.fixture(scope='module')
def setup() -> NodeSetup:
    return NodeSetup.from_values(load_params_file(PARAMS))


@pytest.fixture(scope='module')
def jump_replay(tmp_path_factory, setup):
    out = tmp_path_factory.mktemp('jump') / 'out'
    summary = replay_bag(BAGS / 'paper_seam_jump', out, ReplayOptions(with_inputs=True, record=True), setup=setup)
    return summary, out


def test_same_input_same_output_byte_for_byte(jump_replay, setup, tmp_path):
    _, first = jump_replay
    second = tmp_path / 'again'
    replay_bag(BAGS / 'paper_seam_jump', second, ReplayOptions(with_inputs=True), setup=setup)
    a, b = read_messages(first), read_messages(second)
    assert len(a) > 5000
    assert a == b


def test_a_previewed_trajectory_replays_the_same_byte_for_byte(setup, tmp_path):
    """The smooth seam's trajectory is accepted and previewed: its 'trajectory preview' status
    goes into the bag without the preview's wall-clock evaluation time."""
    runs = [replay_bag(BAGS / 'paper_seam_smooth', tmp_path / name, ReplayOptions(), setup=setup)
            for name in ('a', 'b')]
    a, b = read_messages(tmp_path / 'a'), read_messages(tmp_path / 'b')
    assert runs[0].diagnostics and a == b
    assert any(b'trajectory preview' in raw and b'evaluated_in_s' not in raw for topic, _, raw in a
               if topic == '/diagnostics')


def test_outputs_follow_the_node(jump_replay):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    summary, out = jump_replay
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {'/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',
                         '/torque_node/feedforward': 'sensor_msgs/msg/JointState',
                         '/torque_node/torque_terms': 'std_msgs/msg/Float64MultiArray',
                         '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
                         '/joint_states': 'sensor_msgs/msg/JointState',
                         '/joint_trajectory': 'trajectory_msgs/msg/JointTrajectory'}
        t0 = round(summary.t0_s * 1e9)
        ff, terms, efforts, diags = [], [], [], []
        for conn, t, raw in reader.messages():
            if conn.topic.startswith('/joint'):
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            {'/torque_node/feedforward': ff, '/torque_node/torque_terms': terms,
             '/effort_controller/commands': efforts, '/diagnostics': diags}[conn.topic].append((t, msg))
    # Cycles on the bag clock: t0 + k / 500 Hz, stamped with the cycle time.
    assert all((t - t0) % 2_000_000 == 0 for t, _ in efforts)
    assert len(efforts) == len(ff) == len(terms) == summary.commands
    for (t, m), (_, e) in zip(ff, efforts):
        assert m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec == t
        assert list(m.name) == list(NAMES)
        np.testing.assert_array_equal(m.effort, e.data)
    dims = [(d.label, d.size, d.stride) for d in terms[0][1].layout.dim]
    assert dims == [('term:inertial,coriolis_centrifugal,gravity,external', 4, 24), ('joint:' + ','.join(NAMES), 6, 6)]
    # Where nothing was clamped the eq. 2 terms add up to the command.
    unclamped = [(m.data.reshape(4, 6), e.data) for (_, m), (_, e) in zip(terms, efforts)
                 if np.all(np.abs(e.data) < [600, 1200, 450, 70, 70, 35])]
    assert len(unclamped) > 2000
    for rows, tau in unclamped[::50]:
        np.testing.assert_allclose(rows.sum(axis=0), tau, atol=1e-9)
    # The jump goes out on /diagnostics in the cycle it is detected, stamped then.
    first_event = summary.events[0]
    # (t_s is the float of a ~1.7e9 s time: 0.24 us resolution.)
    at = [m for t, m in diags if abs(t - first_event.t_s * 1e9) < 1000]
    assert at and any(s.level >= 1 for s in at[0].status)
    assert all(s.name.startswith('torque_node: ') for _, m in diags for s in m.status)
    assert not any(s.name.endswith('loop timing') for _, m in diags for s in m.status)


def _event_key(e: dict) -> tuple:
    return (e['kind'], e['joint'], e['index'], e['severity'], e['t_rel_s'], e['unit'])


@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_bag_replays_as_expected(name, setup):
    expected = json.loads((BAGS / 'expected' / f'{name}.json').read_text())
    summary = replay_bag(BAGS / name, None, ReplayOptions(record=True), setup=setup)
    s = summary.series
    assert summary.damaged is None and summary.exit_status == 0
    assert (summary.cycles, summary.commands) == (expected['cycles'], expected['commands'])
    assert round(s.t0_s * 1e9) == expected['t0_ns']
    tau = s.tau_nm[::expected['decimation']]
    np.testing.assert_allclose(tau, np.array(expected['tau_nm']), atol=TAU_ATOL_NM, rtol=TAU_RTOL)
    events = [{'kind': e.kind.value, 'joint': e.joint, 'index': int(e.index), 'severity': e.severity.name,
               't_rel_s': round(float(e.t_s - s.t0_s), 6), 'unit': e.unit} for e in s.events]
    assert [_event_key(e) for e in events] == [_event_key(e) for e in expected['events']]


def test_paper_seams_jump_at_2_35_s_or_not_at_all():
    jump = json.loads((BAGS / 'expected' / 'paper_seam_jump.json').read_text())
    smooth = json.loads((BAGS / 'expected' / 'paper_seam_smooth.json').read_text())
    assert smooth['events'] == []
    kinds = {e['kind'] for e in jump['events']}
    # Its trajectory asks 235 times joint_1's speed limit at the branch flip: refused when it
    # comes (see the next test); the recorded joint_states still carry the jump, and the
    # detector sees it in them.
    assert {'position_jump', 'torque_step', 'velocity'} <= kinds
    # The goal takes effect 0.2 s after the bag starts; the branch change is between the
    # planner's samples at 2.34 and 2.35 s of the seam.
    motion = [e['t_rel_s'] - 0.2 for e in jump['events'] if e['kind'] != 'limit_proximity']
    assert 2.34 <= min(motion) <= 2.35 + 0.002


def test_replay_torques_match_the_planner_at_its_samples(setup):
    """At the cycles that fall on the plan's samples the spline passes through them: the
    torques are the planner's own RNEA torques there. Tolerance 1e-3 N m: the cycle time is a
    float of ~1.7e9 s (0.24 us resolution) times torque rates of up to ~1e3 N m/s."""
    from rv12l_dynamics.planning.planner import plan_seam

    sys.path.insert(0, str(REPO / 'scripts'))
    import make_bags

    robot = setup.robot
    plan = plan_seam(robot, *make_bags.SEAM, make_bags.DURATION_S, make_bags.DT_S,
                     q_start_deg=make_bags.Q_SMOOTH_DEG, detect=False)
    summary = replay_bag(BAGS / 'paper_seam_smooth', None, ReplayOptions(record=True), setup=setup)
    s = summary.series
    rel = np.round((s.t_s - s.t0_s - 0.2) * 1000).astype(int)  # ms into the seam
    on_knot = [(i, r // 10) for i, r in enumerate(rel) if r % 10 == 0 and 0 < r < 5000]
    assert len(on_knot) > 400
    worst = max(float(np.max(np.abs(s.tau_nm[i] - plan.tau[k]))) for i, k in on_knot)
    assert worst < 1e-3


def test_truncated_sqlite_bag_replays_what_was_read(tmp_path, setup):
    bag = tmp_path / 'cut'
    shutil.copytree(BAGS / 'paper_seam_jump', bag)
    db = next(bag.glob('*.db3'))
    db.write_bytes(db.read_bytes()[: db.stat().st_size // 2])
    out = tmp_path / 'out'
    summary = replay_bag(bag, out, ReplayOptions(), setup=setup)
    assert summary.damaged and 'salvaged' in summary.damaged
    assert summary.exit_status == 1
    assert 500 < summary.inputs['joint_states'] < 2750
    msgs = read_messages(out)
    assert msgs and max(t for _, t, _ in msgs) <= round((summary.t0_s + summary.duration_s) * 1e9)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith('.')] == []
    assert 'DAMAGED' in summary.format()


def test_truncated_mcap_bag_replays_what_was_read(tmp_path, setup):
    bag = tmp_path / 'cut'
    shutil.copytree(BAGS / 'paper_seam_smooth', bag)
    f = next(bag.glob('*.mcap'))
    f.write_bytes(f.read_bytes()[: f.stat().st_size * 2 // 3])
    summary = replay_bag(bag, tmp_path / 'out', ReplayOptions(), setup=setup)
    assert summary.damaged and summary.exit_status == 1
    assert 1000 < summary.inputs['joint_states'] < 2750
    assert summary.commands > 1000
    # Exit status 1 from the command line, output written.
    assert cli_main(['replay', str(bag), '-o', str(tmp_path / 'cli'), '--params-file', str(PARAMS)]) == 1
    assert (tmp_path / 'cli' / 'metadata.yaml').is_file()


def test_output_storage_is_mcap_unless_asked(tmp_path, setup):
    """MCAP by default (ros2 bag's default since Iron), whatever the input's storage; sqlite3 on
    request; the same messages either way."""
    a = tmp_path / 'default'
    replay_bag(BAGS / 'gravity_only', a, ReplayOptions(), setup=setup)  # an sqlite3 bag
    assert [p.suffix for p in a.iterdir() if p.name != 'metadata.yaml'] == ['.mcap']
    b = tmp_path / 'sqlite3'
    replay_bag(BAGS / 'gravity_only', b, ReplayOptions(storage='sqlite3'), setup=setup)
    assert [p.suffix for p in b.iterdir() if p.name != 'metadata.yaml'] == ['.db3']
    assert read_messages(a) == read_messages(b)
    c = tmp_path / 'cli'
    assert cli_main(['replay', str(BAGS / 'paper_seam_smooth'), '-o', str(c), '--storage', 'sqlite3',
                     '--params-file', str(PARAMS)]) == 0
    assert (c / 'cli_0.db3').is_file()  # as `ros2 bag record` names it


def test_bad_bags_are_typed_errors(tmp_path, setup):
    with pytest.raises(ReplayError, match='not found'):
        replay_bag(tmp_path / 'nope', None, setup=setup)
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ReplayError, match='metadata.yaml'):
        replay_bag(tmp_path / 'empty', None, setup=setup)
    garbage = tmp_path / 'garbage'
    shutil.copytree(BAGS / 'gravity_only', garbage)
    next(garbage.glob('*.db3')).write_bytes(b'this is not sqlite' * 100)
    with pytest.raises(ReplayError, match='cannot be opened'):
        replay_bag(garbage, tmp_path / 'g_out', setup=setup)
    assert not (tmp_path / 'g_out').exists()
    # Topics the node does not subscribe: say which ones the bag has.
    other = still_bag(tmp_path / 'other', topics={'joint_states': '/robot/joint_states'})
    with pytest.raises(ReplayError, match='/robot/joint_states'):
        replay_bag(other, None, setup=setup)
    assert issubclass(ReplayError, Rv12lError)


def test_wrong_message_type_on_an_input_topic(tmp_path, setup):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Writer(tmp_path / 'typed', version=9) as w:
        c = w.add_connection('/joint_states', 'std_msgs/msg/String', typestore=ts)
        w.write(c, 1, ts.serialize_cdr(ts.types['std_msgs/msg/String'](data='hi'), 'std_msgs/msg/String'))
    with pytest.raises(ReplayError, match='std_msgs/msg/String'):
        replay_bag(tmp_path / 'typed', None, setup=setup)


def test_existing_output_is_kept_without_force(tmp_path, setup):
    bag = still_bag(tmp_path / 'still')
    out = tmp_path / 'out'
    replay_bag(bag, out, setup=setup)
    before = read_messages(out)
    with pytest.raises(OutputError, match='--force'):
        replay_bag(bag, out, ReplayOptions(with_inputs=True), setup=setup)
    assert read_messages(out) == before
    assert cli_main(['replay', str(bag), '-o', str(out)]) == 2
    replay_bag(bag, out, ReplayOptions(with_inputs=True, force=True), setup=setup)
    assert len(read_messages(out)) > len(before)
    with pytest.raises(OutputError, match='is the input .* itself'):
        replay_bag(bag, bag, ReplayOptions(force=True), setup=setup)


def test_namespace_and_remapping(tmp_path, setup):
    bag = still_bag(tmp_path / 'cell', seconds=1.5, topics={'joint_states': '/cell1/joint_states'})
    with pytest.raises(ReplayError, match='--namespace'):
        replay_bag(bag, None, setup=setup)
    summary = replay_bag(bag, tmp_path / 'ns', ReplayOptions(namespace='/cell1'), setup=setup)
    assert summary.commands > 100
    topics = {t for t, _, _ in read_messages(tmp_path / 'ns')}
    assert topics == {'/cell1/effort_controller/commands', '/cell1/torque_node/feedforward',
                      '/cell1/torque_node/torque_terms', '/diagnostics'}
    summary = replay_bag(bag, tmp_path / 'remap', ReplayOptions(remaps=['joint_states:=/cell1/joint_states']),
                         setup=setup)
    assert summary.commands > 100
    assert '/effort_controller/commands' in {t for t, _, _ in read_messages(tmp_path / 'remap')}
    assert TopicMap('/a', ['~/feedforward:=ff'])['~/feedforward'] == '/a/ff'
    with pytest.raises(ReplayError, match='match none'):
        TopicMap('', ['chatter:=/x'])


def test_params_file_forms_and_validation(tmp_path):
    (tmp_path / 'star.yaml').write_text('/**:\n  ros__parameters:\n    control_rate_hz: 250.0\n'
                                        '    effort_limits_nm:\n      joint_6: 20.0\n')
    values = load_params_file(tmp_path / 'star.yaml', '/cell1')
    assert values == {'control_rate_hz': 250.0, 'effort_limits_nm.joint_6': 20.0}
    setup = NodeSetup.from_values(values)
    assert setup.pipeline().config.effort_limits_nm[5] == 20.0
    (tmp_path / 'bad.yaml').write_text('torque_node:\n  ros__parameters:\n    control_rate_hz: -5.0\n')
    with pytest.raises(ReplayError, match='control_rate_hz'):
        replay_bag(BAGS / 'gravity_only', None, ReplayOptions(params_file=tmp_path / 'bad.yaml'))
    (tmp_path / 'other.yaml').write_text('some_node:\n  ros__parameters:\n    x: 1\n')
    with pytest.raises(ReplayError, match='no section'):
        load_params_file(tmp_path / 'other.yaml')
    with pytest.raises(ReplayError, match='not found'):
        load_params_file(tmp_path / 'missing.yaml')


def test_control_rate_sets_the_cycles(tmp_path):
    bag = still_bag(tmp_path / 'still', seconds=1.0)
    setup = NodeSetup.from_values({'control_rate_hz': 100.0})
    summary = replay_bag(bag, None, setup=setup)
    assert summary.cycles == 101  # 0 .. 1.0 s at 100 Hz, the last at or after the last input


def test_folder_replay_in_parallel_writes_one_table(tmp_path, capsys):
    for name in ('gravity_only', 'seam_with_wrench'):
        shutil.copytree(BAGS / name, tmp_path / name)
    summaries, errors, table = replay_folder(tmp_path, ReplayOptions(params_file=PARAMS), workers=2)
    assert errors == []
    assert sorted(s.bag.name for s in summaries) == ['gravity_only', 'seam_with_wrench']
    assert (tmp_path / 'gravity_only_replay' / 'metadata.yaml').is_file()
    lines = table.read_text().splitlines()
    assert lines[0].startswith('bag,output,cycles,duration_s,jumps') and 'peak_nm.joint_2' in lines[0]
    assert len(lines) == 3
    assert 'seam_with_wrench' in format_table(summaries)
    # The replays are not bags to replay again.
    assert [b.name for b in find_bags(tmp_path)] == ['gravity_only', 'seam_with_wrench']
    assert cli_main(['replay', str(tmp_path), '--force', '--jobs', '1']) == 0
    assert 'gravity_only' in capsys.readouterr().out


def test_cli_replay_prints_the_summary(tmp_path, capsys):
    out = tmp_path / 'out'
    assert cli_main(['replay', str(BAGS / 'gravity_only'), '-o', str(out), '--params-file', str(PARAMS),
                     '-p', 'diagnostics.period_s:=0.5']) == 0
    text = capsys.readouterr().out
    assert 'samples: 2249 cycles' in text and 'peak |torque|' in text and 'x real time' in text
    assert cli_main(['replay', str(BAGS / 'gravity_only'), '-o', str(tmp_path / 'x'), '-p', 'nonsense']) == 2


def test_cycles_triggered_by_joint_states(tmp_path):
    """cycle_trigger joint_states: a cycle right after each joint_states message (at its log
    time), the timer only as a watchdog when they stop (here: a 0.2 s gap)."""
    rec = Recording(NAMES, states=lambda t: (Q_HOME, np.zeros(6)), states_duration_s=1.0, state_rate_hz=250.0,
                    gaps_s=[(0.4, 0.6)])
    bag = write_recording(rec, tmp_path / 'gap', 'sqlite3')
    setup = NodeSetup.from_values({'cycle_trigger': 'joint_states'})
    summary = replay_bag(bag, tmp_path / 'out', ReplayOptions(with_inputs=True), setup=setup)
    msgs = read_messages(tmp_path / 'out')
    states = [t for topic, t, _ in msgs if topic == '/joint_states']
    commands = [t for topic, t, _ in msgs if topic == '/effort_controller/commands']
    assert set(states) <= set(commands)
    watchdog = [t for t in commands if t not in set(states)]
    # As torque_node: in the 0.2 s gap the 500 Hz hold timer takes over once the state is
    # joint_state_timeout_s (0.1 s) old, until joint_states come back: about 50 cycles.
    assert 45 <= len(watchdog) <= 52, len(watchdog)
    last_before = max(t for t in states if t < watchdog[0])
    assert 0.1 <= (watchdog[0] - last_before) * 1e-9 <= 0.1 + 2 / 500
    assert summary.cycles == len(commands)


def test_replay_never_imports_rclpy(tmp_path):
    import subprocess

    code = ('import sys; from rv12l_dynamics.bags.replay import replay_bag; import rv12l_dynamics.report, '
            'rv12l_dynamics.cli.replay; replay_bag(sys.argv[1], None); '
            'assert "rclpy" not in sys.modules, "rclpy imported"')
    subprocess.run([sys.executable, '-c', code, str(BAGS / 'gravity_only')], check=True, timeout=60)


def test_corrupt_message_is_skipped_and_reported(tmp_path, setup):
    import sqlite3

    bag = tmp_path / 'bad'
    shutil.copytree(BAGS / 'gravity_only', bag)
    db = sqlite3.connect(next(bag.glob('*.db3')))
    db.execute("UPDATE messages SET data = X'00010000' WHERE id = 100")
    db.commit()
    db.close()
    summary = replay_bag(bag, None, setup=setup)
    assert summary.exit_status == 1 and any('skipped' in w for w in summary.warnings)
    assert summary.inputs['joint_states'] == 1061


def test_params_file_under_a_namespace_in_replay(tmp_path):
    """As the node: `/**/torque_node:` applies in /cell_1; `torque_node:` (root only) and a
    misspelled section are refused with the sections found and the node's full name."""
    body = '  ros__parameters:\n    payload:\n      mass_kg: 8.0\n'
    (tmp_path / 'any.yaml').write_text(f'/**/torque_node:\n{body}')
    assert load_params_file(tmp_path / 'any.yaml', '/cell_1') == {'payload.mass_kg': 8.0}
    (tmp_path / 'root.yaml').write_text(f'torque_node:\n{body}')
    assert load_params_file(tmp_path / 'root.yaml') == {'payload.mass_kg': 8.0}
    with pytest.raises(ReplayError) as err:
        load_params_file(tmp_path / 'root.yaml', '/cell_1')
    assert ('no section for the node /cell_1/torque_node: its sections are "torque_node:" '
            '(applies to the node /torque_node only)') in str(err.value)
    assert '"/**/torque_node:"' in str(err.value)
    (tmp_path / 'typo.yaml').write_text(f'torque_nod:\n{body}')
    with pytest.raises(ReplayError, match='"torque_nod" looks like a misspelling of "torque_node"'):
        load_params_file(tmp_path / 'typo.yaml', '/cell_1')
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', 'replay', str(BAGS / 'gravity_only'),
                          '--namespace', '/cell_1', '--params-file', str(tmp_path / 'root.yaml')],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and 'no section for the node /cell_1/torque_node' in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr


def test_replay_names_the_jump_seam_as_the_node_does_with_its_remedy(setup):
    """One bag of the jump seam: its trajectory refused at receipt, the reason naming the
    branch flip at trajectory point 235 from the trajectory's points, with the remedy."""
    summary = replay_bag(BAGS / 'paper_seam_jump', None, ReplayOptions(), setup=setup)
    assert summary.rejected == {'joint_trajectory': 1}, summary.rejected
    refused = [w for w in summary.warnings if 'rejected joint_trajectory' in w]
    assert len(refused) == 1, summary.warnings
    assert 'between points 234 and 235: joint_1 moves at' in refused[0] and 'It is a branch_flip' in refused[0]
    assert 'joint_1 +3.130 rad (+179.4 deg)' in refused[0] and 'rv12l plan --advise' in refused[0]
    text = summary.format()
    assert 'ERROR trajectory continuity' in text and 'rv12l plan --advise' in text


def rv12l_cli(*args: str):
    """The installed `rv12l` console script, running this tree (PYTHONPATH)."""
    import os
    import subprocess

    exe = Path(sys.executable).with_name('rv12l')
    cmd = [str(exe)] if exe.is_file() else [sys.executable, '-m', 'rv12l_dynamics.cli']
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300, env=env)


@pytest.mark.parametrize('columnar', [True, False])
def test_a_damaged_mcap_chunk_loses_only_its_messages(tmp_path, columnar):
    """One chunk of 30 fails its CRC: the chunks after it are replayed, to the bag's end, and
    the summary names the gap (chunk, log time range, messages lost); exit status 1."""
    from mcap_chunks import chunks, corrupt_chunk, small_chunks, stamp_crcs

    def sway(t_s: float):
        return Q_HOME + 0.2 * np.sin(t_s), np.full(6, 0.2 * np.cos(t_s))

    with small_chunks(20_000):
        bag = write_recording(Recording(NAMES, states=sway, states_duration_s=6.0, state_rate_hz=500.0),
                              tmp_path / 'seam', 'mcap')
    stamp_crcs(bag)
    index = chunks(bag)
    assert len(index) >= 30
    k = len(index) // 2
    bad = corrupt_chunk(bag, k)
    lost = sum(bad.channel_count.values())
    out = tmp_path / 'out'
    got = rv12l_cli('replay', str(bag), '-o', str(out), *([] if columnar else ['--no-columnar']))
    assert got.returncode == 1, got.stderr
    gap = [line for line in got.stdout.splitlines() if line.strip().startswith('GAP:')]
    assert len(gap) == 1, got.stdout
    assert (f'seam_0.mcap chunk {k + 1} of {len(index)} skipped (ReaderError: Chunk checksum mismatch.)'
            in gap[0]), gap
    assert (f'log time {bad.message_start_time * 1e-9:.6f} to {bad.message_end_time * 1e-9:.6f} s' in gap[0]
            and f'{lost} messages lost (/joint_states {lost})' in gap[0]), gap
    assert f'inputs: joint_states {3000 - lost}' in got.stdout and 'the output holds everything else' in got.stdout
    commands = [t for topic, t, _ in read_messages(out) if topic == '/effort_controller/commands']
    last_state_ns = EPOCH_NS + 1_000_000 + 2999 * 2_000_000
    assert max(commands) >= last_state_ns - 2_000_000  # replayed to the end, not to the damage


def _with_a_second_type(src: Path, out: Path, storage: str) -> Path:
    """`src`'s messages, and std_msgs/String messages on /joint_states too (another publisher)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with AnyReader([src], default_typestore=ts) as reader, Writer(out, version=9, storage_plugin=plugin) as w:
        text = w.add_connection('/joint_states', 'std_msgs/msg/String', typestore=ts)
        conns = {}
        for k, (conn, t, raw) in enumerate(reader.messages()):
            if conn.topic not in conns:
                conns[conn.topic] = w.add_connection(conn.topic, conn.msgtype, typestore=ts)
            w.write(conns[conn.topic], t, raw)
            if k % 10 == 0:
                w.write(text, t, ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=f'hello {k}'),
                                                  'std_msgs/msg/String'))
    return out


@pytest.mark.parametrize('storage, cut', [('sqlite3', False), ('mcap', False), ('mcap', True)])
def test_an_input_topic_carrying_a_second_type(tmp_path, storage, cut):
    """/joint_states carries sensor_msgs/JointState and std_msgs/String: the JointState
    connection is replayed and one line says the other is not read (also when salvaged)."""
    src = still_bag(tmp_path / 'still', seconds=1.0, storage=storage)
    bag = _with_a_second_type(src, tmp_path / 'two', storage)
    if cut:
        f = next(bag.glob('*.mcap'))
        f.write_bytes(f.read_bytes()[:-300])  # no footer: rosbags cannot open it
    ref = rv12l_cli('replay', str(src), '-o', str(tmp_path / 'ref'))
    got = rv12l_cli('replay', str(bag), '-o', str(tmp_path / 'out'))
    assert got.returncode == (1 if cut else 0), got.stdout + got.stderr
    note = [line for line in got.stdout.splitlines() if 'std_msgs/msg/String' in line]
    assert note == ['  warning: topic /joint_states also carries std_msgs/msg/String: not read, only its '
                    'sensor_msgs/msg/JointState messages are'], got.stdout
    assert 'inputs: joint_states 250' in got.stdout and 'inputs: joint_states 250' in ref.stdout
    assert read_messages(tmp_path / 'out') == read_messages(tmp_path / 'ref')


def test_a_salvaged_mcap_bag_goes_on_after_a_damaged_chunk(tmp_path):
    """A file cut short (no index: rosbags cannot open it) whose 10th chunk is damaged (a
    record length inside it broken, the CRC then fails): the salvage skips that chunk, reads
    the chunks after it up to the cut, and names the gap with the messages lost (from the
    message index records that follow the chunk)."""
    from mcap_chunks import chunks, corrupt_chunk, small_chunks, stamp_crcs

    with small_chunks(20_000):
        bag = still_bag(tmp_path / 'cut', seconds=4.0, rate_hz=500.0, storage='mcap')
    stamp_crcs(bag)
    index = chunks(bag)
    bad = corrupt_chunk(bag, 9, at=8)
    f = next(bag.glob('*.mcap'))
    last = index[-3]
    f.write_bytes(f.read_bytes()[:last.chunk_start_offset + 50])
    summary = replay_bag(bag, None)
    assert summary.damaged and 'salvaged' in summary.damaged and summary.exit_status == 1
    [gap] = summary.gaps
    assert (gap.chunk, gap.start_ns, gap.end_ns) == (10, bad.message_start_time, bad.message_end_time)
    assert gap.lost == {'/joint_states': sum(bad.channel_count.values())}
    read = sum(sum(c.channel_count.values()) for c in index[:-3]) - gap.lost_total
    assert summary.inputs['joint_states'] == read
    assert 'GAP: cut_0.mcap chunk 10 skipped (ReaderError: Chunk checksum mismatch.)' in summary.format()


def test_a_damaged_sqlite_page_loses_only_its_rows(tmp_path):
    """A leaf page of the messages table overwritten in the middle of the bag: rosbags cannot
    open it; the salvage skips that page's rows (found again through the table's interior
    pages) and reads the rest to the end, and the summary names the message ids and times lost."""
    import sqlite3

    bag = still_bag(tmp_path / 'page', seconds=2.0, rate_hz=500.0)
    f = next(bag.glob('*.db3'))
    db = sqlite3.connect(f)
    size = db.execute('PRAGMA page_size').fetchone()[0]
    leaves = [p for p, kind in db.execute("SELECT pageno, pagetype FROM dbstat WHERE name = 'messages' "
                                          'ORDER BY pageno') if kind == 'leaf']
    total = db.execute('SELECT count(*) FROM messages').fetchone()[0]
    db.close()
    assert len(leaves) > 20
    page = leaves[len(leaves) // 2]
    data = bytearray(f.read_bytes())
    data[(page - 1) * size:page * size] = b'\xa5' * size
    f.write_bytes(bytes(data))
    got = rv12l_cli('replay', str(bag), '-o', str(tmp_path / 'out'))
    assert got.returncode == 1, got.stdout + got.stderr
    [gap] = [line for line in got.stdout.splitlines() if 'GAP:' in line]
    first, last = (int(x) for x in re.search(r'message ids (\d+) to (\d+) skipped', gap).groups())
    lost = last - first + 1
    assert 0 < lost < 100 and f'{lost} messages of unknown topics lost' in gap, gap
    assert f'inputs: joint_states {total - lost}' in got.stdout
    commands = [t for topic, t, _ in read_messages(tmp_path / 'out') if topic == '/effort_controller/commands']
    assert max(commands) >= EPOCH_NS + 1_000_000 + (total - 1) * 2_000_000 - 2_000_000


def test_a_trajectory_stamped_far_ahead_is_previewed_without_its_wait(tmp_path, setup):
    """The smooth seam's trajectory restamped 600 s ahead: its preview evaluates the seam and a
    short lead-in, not the 300 000 rows of the wait (a bag restamped to 2038 never finished:
    the wait was evaluated row by row at the control rate)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from rv12l_dynamics.engine.preview import LEAD_ROWS

    ts = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'ahead'
    with AnyReader([BAGS / 'paper_seam_smooth'], default_typestore=ts) as reader, Writer(bag, version=9) as w:
        conns = {}
        for conn, t, raw in reader.messages():
            if conn.topic not in conns:
                conns[conn.topic] = w.add_connection(conn.topic, conn.msgtype, typestore=ts)
            if conn.topic == '/joint_trajectory':
                msg = ts.deserialize_cdr(raw, conn.msgtype)
                msg.header.stamp.sec = t // 1_000_000_000 + 600
                points = len(msg.points)
                seam_s = msg.points[-1].time_from_start.sec + msg.points[-1].time_from_start.nanosec * 1e-9
                raw = ts.serialize_cdr(msg, conn.msgtype)
            w.write(conns[conn.topic], t, raw)
    assert points > 1
    replay_bag(bag, tmp_path / 'out', ReplayOptions(), setup=setup)
    with AnyReader([tmp_path / 'out'], default_typestore=ts) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        previews = [s for c, _, raw in reader.messages(connections=conns)
                    for s in ts.deserialize_cdr(raw, c.msgtype).status if s.name.endswith('trajectory preview')]
    assert previews
    v = {kv.key: kv.value for kv in previews[-1].values}
    rate_hz = float(v['rate_hz'])
    assert int(v['samples']) <= seam_s * rate_hz + LEAD_ROWS + 3, v
    assert float(v['wait_s']) > 590 and 'queued: starts in' in previews[-1].message, previews[-1].message


def test_the_preview_status_says_queued_only_until_the_trajectory_starts(tmp_path, setup):
    """The periodic sets repeat the `trajectory preview` status: once the trajectory has started
    it says how far it is, no longer 'queued: starts in 0.2 s' (the receipt's wait: a user saw
    it 9 s after a planned seam's start)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    replay_bag(BAGS / 'paper_seam_smooth', tmp_path / 'out', ReplayOptions(), setup=setup)
    with AnyReader([tmp_path / 'out'], default_typestore=ts) as reader:
        conns = [c for c in reader.connections if c.topic == '/diagnostics']
        previews = [s.message for c, _, raw in reader.messages(connections=conns)
                    for s in ts.deserialize_cdr(raw, c.msgtype).status if s.name.endswith('trajectory preview')]
    # (The bag's first set after the receipt is 0.8 s into the seam.)
    assert previews and not [m for m in previews if 'queued' in m], previews
    assert 'running: 0.800 s of 5.000 s' in previews[0] and 'running: 4.800 s of 5.000 s' in previews[-1], previews
