"""Seam reports: figures, HTML page and CSV files from a replayed bag; the command line."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from rv12l_dynamics.cli import main as cli_main
from rv12l_dynamics.replay import ReplayOptions, replay_bag
from rv12l_dynamics.outputs import REPORT_MARKER, OutputError
from rv12l_dynamics.report import FILES, ReportError, event_groups, write_report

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
