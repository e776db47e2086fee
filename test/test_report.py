"""Seam reports: figures, HTML page and CSV files from a replayed bag; the command line."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from rv12l_dynamics.cli import main as cli_main
from rv12l_dynamics.bags.replay import ReplayOptions, replay_bag
from rv12l_dynamics.bags.outputs import REPORT_MARKER, OutputError
from rv12l_dynamics.report import FILES, ReportError, event_groups, write_report
from test_replay import rv12l_cli

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / 'bags'
PNG = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def jump_summary():
    return replay_bag(BAGS / 'paper_seam_jump', None, ReplayOptions(record=True))


def test_report_of_the_jumping_seam(jump_summary, tmp_path):
    files = write_report(jump_summary, tmp_path / 'rep')
    assert sorted(p.name for p in (tmp_path / 'rep').iterdir()) == sorted([*FILES, REPORT_MARKER])
    for name in ('positions.png', 'torques.png', 'torque_terms.png'):
        assert files[name].read_bytes().startswith(PNG)
        assert files[name].stat().st_size > 20_000
    page = files['html'].read_text()
    assert page.count('data:image/png;base64,') == 3 and 'src="positions.png"' not in page
    assert 'position_jump' in page and 'torque_step' in page and 'joint_1' in page
    with files['events.csv'].open() as f:
        events = list(csv.DictReader(f))
    assert len(events) == len(jump_summary.events)
    assert {'t_s', 'kind', 'joint', 'severity', 'magnitude', 'threshold', 'unit', 'cause'} == set(events[0])
    with files['series.csv'].open() as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ['t_s', 'source', 'q_rad.joint_1'] and 'gravity_nm.joint_6' in rows[0]
    assert len(rows) == jump_summary.commands + 1
    # No half-written report left beside it.
    assert [p.name for p in tmp_path.iterdir()] == ['rep']


def test_events_are_grouped_for_marking(jump_summary):
    groups = event_groups(jump_summary.events, jump_summary.t0_s)
    assert 2 <= len(groups) <= 4
    jump = [g for g in groups if 'position_jump' in g['label']][0]
    assert 2.53 < jump['t_s'] < 2.56 and jump['level'] == 2
    assert sum(len(g['events']) for g in groups) == len(jump_summary.events)


def test_report_refuses_a_used_folder_and_needs_a_series(jump_summary, tmp_path):
    (tmp_path / 'rep').mkdir()
    (tmp_path / 'rep' / 'mine.txt').write_text('keep me')
    # Not a report of this package's: refused, and --force does not change that.
    for force in (False, True):
        with pytest.raises(OutputError, match='not a report folder'):
            write_report(jump_summary, tmp_path / 'rep', force=force)
    assert (tmp_path / 'rep' / 'mine.txt').read_text() == 'keep me'
    bare = replay_bag(BAGS / 'gravity_only', None)
    with pytest.raises(ReportError, match='record=True'):
        write_report(bare, tmp_path / 'other')


def test_cli_report_and_replay_report(tmp_path, capsys):
    assert cli_main(['report', str(BAGS / 'paper_seam_smooth'), '-o', str(tmp_path / 'smooth')]) == 0
    out = capsys.readouterr().out
    assert 'jumps: none' in out and 'report.html' in out
    assert 'No jumps' in (tmp_path / 'smooth' / 'report.html').read_text()
    assert cli_main(['report', str(BAGS / 'paper_seam_smooth'), '-o', str(tmp_path / 'smooth')]) == 2
    assert cli_main(['replay', str(BAGS / 'gravity_only'), '-o', str(tmp_path / 'g'),
                     '--report', str(tmp_path / 'g_report')]) == 0
    assert (tmp_path / 'g_report' / 'torques.png').is_file() and (tmp_path / 'g' / 'metadata.yaml').is_file()


def recording(tmp_path: Path, name: str, change=None, other_type: bool = False) -> Path:
    """A recording of the node: a replay's output bag of gravity_only (~/feedforward,
    ~/torque_terms, /diagnostics), rewritten with rosbags' Writer; change(k, msg) may alter
    the k-th feedforward message (a sensor_msgs/JointState) and return it; other_type: a
    std_msgs/String message on ~/feedforward too after every 10th."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    src = tmp_path / f'{name}_src'
    replay_bag(BAGS / 'gravity_only', src)
    ts = get_typestore(Stores.ROS2_JAZZY)
    out = tmp_path / name
    with AnyReader([src], default_typestore=ts) as reader, \
            Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns, k = {}, 0
        for conn, t, raw in reader.messages():
            if conn.topic not in conns:
                conns[conn.topic] = writer.add_connection(conn.topic, conn.msgtype, typestore=ts)
            if conn.topic.endswith('/feedforward'):
                if change is not None:
                    raw = ts.serialize_cdr(change(k, reader.deserialize(raw, conn.msgtype)), conn.msgtype)
                k += 1
                if other_type and k % 10 == 0:
                    if 'text' not in conns:
                        conns['text'] = writer.add_connection(conn.topic, 'std_msgs/msg/String', typestore=ts)
                    writer.write(conns['text'], t, ts.serialize_cdr(
                        ts.types['std_msgs/msg/String'](data='hello'), 'std_msgs/msg/String'))
            writer.write(conns[conn.topic], t, raw)
    return out


def _series(report: Path) -> list[dict]:
    with (report / 'series.csv').open() as f:
        return list(csv.DictReader(f))


def test_report_of_a_recording_with_an_inf_torque(tmp_path):
    """An inf effort in ~/feedforward: a warning line naming it, NON-FINITE in the summary and
    the page, a red mark in torques.png, a finite peak, and exit status 1 (a CI check fails)."""
    import numpy as np

    def inf(k, msg):
        if k == 300:
            msg.effort = msg.effort.copy()
            msg.effort[1] = np.inf
        return msg

    bag = recording(tmp_path, 'inf', inf)
    got = rv12l_cli('report', str(bag), '-o', str(tmp_path / 'rep'))
    assert got.returncode == 1, got.stdout + got.stderr
    warn = [line for line in got.stdout.splitlines() if 'warning:' in line and 'NON-FINITE' in line]
    assert len(warn) == 1 and 'joint_2 x1' in warn[0], got.stdout
    peaks = next(line for line in got.stdout.splitlines() if 'peak |torque|' in line)
    assert 'inf' not in peaks and 'joint_2 465.9 (t0+4.000 s) NON-FINITE x1' in peaks, peaks
    page = (tmp_path / 'rep' / 'report.html').read_text()
    assert 'NON-FINITE x1' in page and 'Warning: NON-FINITE' in page
    assert sum(row['tau_nm.joint_2'] == 'inf' for row in _series(tmp_path / 'rep')) == 1
    clean = recording(tmp_path, 'clean')
    assert rv12l_cli('report', str(clean), '-o', str(tmp_path / 'clean_rep')).returncode == 0


def test_report_skips_a_feedforward_message_with_a_wrong_length(tmp_path):
    def short(k, msg):
        if k in (300, 301):
            msg.position = msg.position[:5]
        return msg

    bag = recording(tmp_path, 'short', short)
    got = rv12l_cli('report', str(bag), '-o', str(tmp_path / 'rep'))
    assert got.returncode == 1 and 'Traceback' not in got.stderr, got.stderr
    warn = [line for line in got.stdout.splitlines() if 'warning:' in line]
    assert len(warn) == 1 and '2 ~/feedforward messages without one value per joint (6): skipped' in warn[0]
    assert 'position has 5' in warn[0]
    full = rv12l_cli('report', str(recording(tmp_path, 'full')), '-o', str(tmp_path / 'full_rep'))
    assert full.returncode == 0
    rows, ref = _series(tmp_path / 'rep'), _series(tmp_path / 'full_rep')
    assert len(rows) == len(ref) - 2
    # the torque terms of the skipped cycles go with them: the rest stay paired
    assert rows[300:] == ref[302:]


def test_report_matches_joints_by_name(tmp_path):
    """Feedforward messages with their joints in reverse order (every other one, and all of
    them): the series are the same joint by joint as the recording in order, terms too."""
    def reverse(msg):
        msg.name = list(msg.name)[::-1]
        for field in ('position', 'velocity', 'effort'):
            setattr(msg, field, getattr(msg, field)[::-1].copy())
        return msg

    rv12l_cli('report', str(recording(tmp_path, 'plain')), '-o', str(tmp_path / 'plain_rep'))
    ref = _series(tmp_path / 'plain_rep')
    for name, change in (('some', lambda k, m: reverse(m) if k % 2 else m), ('all', lambda k, m: reverse(m))):
        got = rv12l_cli('report', str(recording(tmp_path, name, change)), '-o', str(tmp_path / f'{name}_rep'))
        assert got.returncode == 0, got.stdout + got.stderr
        rows = _series(tmp_path / f'{name}_rep')
        assert len(rows) == len(ref)
        for key in ref[0]:
            assert [r[key] for r in rows] == [r[key] for r in ref], key


def test_report_of_a_recording_whose_feedforward_topic_carries_a_second_type(tmp_path):
    bag = recording(tmp_path, 'two', other_type=True)
    got = rv12l_cli('report', str(bag), '-o', str(tmp_path / 'rep'))
    assert got.returncode == 0, got.stdout + got.stderr
    warn = [line for line in got.stdout.splitlines() if 'warning:' in line]
    assert warn == ['  warning: topic /torque_node/feedforward also carries std_msgs/msg/String: not read, only '
                    'its sensor_msgs/msg/JointState messages are'], got.stdout
    rv12l_cli('report', str(recording(tmp_path, 'one')), '-o', str(tmp_path / 'ref'))
    assert _series(tmp_path / 'rep') == _series(tmp_path / 'ref')


def test_event_labels_never_overprint_and_axes_survive_a_spike():
    """Issue 14.10: labels of close events go to separate rows; one spike of 1e6 N m does
    not set the scale of a seam of +-200 N m (bounded by 1.1 x the effort limit)."""
    import numpy as np

    from rv12l_dynamics.report import label_rows, robust_range

    assert label_rows([0.0, 5.0, 8.0, 40.0], [20.0] * 4) == [0, 1, 2, 0]
    v = np.concatenate([np.linspace(-200.0, 200.0, 2000), [2e6, -4e6]])
    lo, hi = robust_range(v, 600.0)
    assert -260.0 < lo < -200.0 and 200.0 < hi < 260.0
    assert robust_range(np.full(100, 5e6), 600.0) == (-660.0, 660.0)


def test_report_of_a_recording_says_it_read_the_bag_not_a_speed(tmp_path, capsys):
    """A recording is read, not replayed: its summary says how many messages it read in how
    long, never a speed against real time (review: "x real time" for a bag only read)."""
    from rosbags.highlevel import AnyReader

    bag = tmp_path / 'rec'
    replay_bag(BAGS / 'gravity_only', bag)
    assert cli_main(['report', str(bag), '-o', str(tmp_path / 'rep')]) == 0
    out = capsys.readouterr().out
    line = next(line for line in out.splitlines() if 'duration:' in line)
    assert 'real time' not in line and 'cycles/s' not in line, line
    with AnyReader([bag]) as reader:
        wanted = {'/torque_node/feedforward', '/torque_node/torque_terms', '/diagnostics',
                  '/joint_states', '/joint_trajectory', '/tool_wrench'}
        total = sum(c.msgcount for c in reader.connections if c.topic in wanted)
    assert f'read {total} messages in ' in line, (line, total)


def test_the_effort_limits_are_drawn_or_said_as_the_caption_says(jump_summary, tmp_path):
    """Review: the caption said "dash-dot: the effort limits" where no limit line showed (a
    smooth seam's terms far inside them). A panel draws the lines its axes reach and says the
    limit's value when they are off; the caption says so."""
    from rv12l_dynamics.report import effort_limit_marks

    assert effort_limit_marks(600.0, -30.0, 30.0) == ([], 'effort limit \u00b1600 N m, off scale')
    assert effort_limit_marks(600.0, -660.0, 660.0) == ([-600.0, 600.0], None)
    assert effort_limit_marks(600.0, -30.0, 660.0)[1] is not None
    write_report(jump_summary, tmp_path / 'rep')
    page = (tmp_path / 'rep' / 'report.html').read_text()
    assert 'dash-dot: the effort limits, where the axes reach them (a panel they are off says their value)' in page
