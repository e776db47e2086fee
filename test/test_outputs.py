"""The output guard (rv12l_dynamics.bags.outputs) as the commands show it: nothing a user has is
lost to --force, a disk that refuses a write is one line and exit 3, killed runs' leftovers
are cleaned by the next run, finished bags are named as `ros2 bag record` names them."""

from __future__ import annotations

import errno
import hashlib
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

from rv12l_dynamics.cli import main as cli_main
from rv12l_dynamics.bags.outputs import BAG, REPORT_MARKER, OutputError, claim, clean_leftovers

REPO = Path(__file__).resolve().parents[1]
BAGS = REPO / 'bags'
RV12L = [sys.executable, '-m', 'rv12l_dynamics.cli']
PLAN = ['plan', '--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '0.5', '0.3', '1.7', '30', '50', '60',
        '--duration', '0.5', '--dt', '0.05']


def rv12l(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    return subprocess.run([*RV12L, *args], capture_output=True, text=True, timeout=300, cwd=cwd, env=env)


def tree(path: Path) -> dict[str, str]:
    """Every file and folder under path (path itself included), with its bytes' hash."""
    out = {}
    for p in sorted([path, *path.rglob('*')]):
        rel = str(p.relative_to(path.parent))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else 'dir'
    return out


def refused(res: subprocess.CompletedProcess, reason: str) -> None:
    """Exit 2, one line on stderr naming the reason, no traceback."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and reason in lines[0], res.stderr


@pytest.fixture
def user(tmp_path) -> Path:
    """A place as a user has it: a bag, notes with a sub-folder, a plain file."""
    shutil.copytree(BAGS / 'gravity_only', tmp_path / 'seam')
    (tmp_path / 'notes').mkdir()
    (tmp_path / 'notes' / 'todo.txt').write_text('weld cell 3 on Monday\n')
    (tmp_path / 'notes' / 'sub').mkdir()
    (tmp_path / 'notes' / 'sub' / 'photo.bin').write_bytes(os.urandom(1000))
    (tmp_path / 'afile.txt').write_text('precious\n')
    return tmp_path


@pytest.mark.parametrize('command', ['replay', 'report', 'plan'])
@pytest.mark.parametrize('target, reason', [('notes', 'not replaced, force or not'),
                                            ('afile.txt', 'is an existing file, not a folder')])
def test_force_replaces_nothing_of_the_users(user, command, target, reason):
    before = tree(user)
    args = PLAN if command == 'plan' else [command, str(user / 'seam')]
    refused(rv12l(*args, '-o', str(user / target), '--force'), reason)
    assert tree(user) == before


@pytest.mark.parametrize('command', ['replay', 'report'])
@pytest.mark.parametrize('out, reason', [('seam', 'is the input'), ('.', 'holds the input'),
                                         ('..', 'holds the input'), ('seam/x', 'inside the input')])
def test_the_input_and_what_holds_it_are_never_written(user, command, out, reason):
    before = tree(user)
    refused(rv12l(command, 'seam', '-o', out, '--force', cwd=user), reason)
    assert tree(user) == before


def test_two_outputs_of_one_command_do_not_overlap(user):
    before = tree(user)
    (user / 'out').mkdir()
    refused(rv12l('replay', 'seam', '-o', 'out/same', '--report', 'out/same', cwd=user), 'is the --report output out/same itself')
    # The report folder around the bag just written.
    refused(rv12l('replay', 'seam', '-o', 'out/bag', '--report', 'out', '--force', cwd=user), 'inside the --report')
    assert {k: v for k, v in tree(user).items() if not k.endswith('out')} == before


def test_root_is_refused_in_one_line(user):
    refused(rv12l('replay', 'seam', '-o', '/', '--force', cwd=user), 'filesystem root')


def test_force_replaces_our_bag_and_our_report(user):
    assert rv12l('replay', 'seam', '-o', 'out', '--report', 'rep', cwd=user).returncode == 0
    assert (user / 'rep' / REPORT_MARKER).is_file()
    refused(rv12l('replay', 'seam', '-o', 'out', cwd=user), '--force')
    res = rv12l('replay', 'seam', '-o', 'out', '--report', 'rep', '--force', '--with-inputs', cwd=user)
    assert res.returncode == 0, res.stderr
    assert rv12l('report', 'seam', '-o', 'rep', '--force', cwd=user).returncode == 0
    # A file of the user's put into our report or bag makes it the user's: refused.
    (user / 'rep' / 'mine.txt').write_text('mine')
    (user / 'out' / 'mine.txt').write_text('mine')
    refused(rv12l('report', 'seam', '-o', 'rep', '--force', cwd=user), 'also holds mine.txt')
    refused(rv12l('replay', 'seam', '-o', 'out', '--force', cwd=user), 'also holds mine.txt')
    assert (user / 'rep' / 'mine.txt').read_text() == 'mine' == (user / 'out' / 'mine.txt').read_text()
    assert not [p for p in user.iterdir() if p.name.startswith('.')]


def test_finished_bags_are_named_as_ros2_bag_record_names_them(tmp_path):
    """NAME/NAME_0.db3 or .mcap, the metadata listing it; no hidden or temporary names."""
    from rosbags.rosbag2 import Reader
    from ruamel.yaml import YAML

    for storage in ('sqlite3', 'mcap'):
        bag = tmp_path / f'plan_{storage}'
        assert rv12l(*PLAN, '-o', str(bag), '--storage', storage).returncode == 0
        ext = 'db3' if storage == 'sqlite3' else 'mcap'
        assert sorted(p.name for p in bag.iterdir()) == ['metadata.yaml', f'{bag.name}_0.{ext}']
        with Reader(bag) as r:
            # one trajectory and its ideal tracking at 500 Hz (issue 14.2; was the trajectory alone)
            assert {c.topic: c.msgcount for c in r.connections}['/joint_trajectory'] == 1 and r.message_count > 1
        meta = YAML(typ='safe').load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        assert meta['relative_file_paths'] == [f'{bag.name}_0.{ext}'] == [f['path'] for f in meta['files']]
    out = tmp_path / 'replayed'
    assert cli_main(['replay', str(BAGS / 'gravity_only'), '-o', str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ['metadata.yaml', 'replayed_0.mcap']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['plan_mcap', 'plan_sqlite3', 'replayed']


def _dead_pid() -> int:
    p = subprocess.Popen(['true'])
    p.wait()
    return p.pid


def test_leftovers_of_ended_processes_are_removed_and_said(user):
    dead = _dead_pid()
    part = user / f'.out.partial-{dead}'
    (part / 'out_0').mkdir(parents=True)
    (part / 'out_0' / 'out_0.mcap').write_bytes(b'\0' * 300_000)
    report_part = user / f'.rep.partial-{dead}'
    report_part.mkdir()
    # A live process's (this test's) is left alone and named.
    live = user / f'.out.partial-{os.getpid()}'
    live.mkdir()
    res = rv12l('replay', 'seam', '-o', 'out', '--report', 'rep', cwd=user)
    assert res.returncode == 0, res.stderr
    assert not part.exists() and not report_part.exists() and live.is_dir()
    assert f'removed {part} (0.3 MB), left by process {dead}, which ended' in res.stdout
    assert f'removed {report_part}' in res.stderr
    assert f'{live} belongs to process {os.getpid()}, which is running: left alone' in res.stdout
    # plan says it too.
    (user / f'.p.partial-{dead}.db3').write_bytes(b'x')  # not a leftover of p: another name
    (user / f'.p.partial-{dead}').mkdir()
    res = rv12l(*PLAN, '-o', str(user / 'p'))
    assert res.returncode == 0 and f'removed {user / f".p.partial-{dead}"}' in res.stderr
    assert (user / f'.p.partial-{dead}.db3').is_file()


def test_kill_9_leaves_a_leftover_the_next_run_removes(tmp_path):
    """A replay killed with SIGKILL while writing; the next run into the same place cleans up."""
    import signal
    import time

    import numpy as np

    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    rec = Recording(('joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5', 'joint_6'),
                    states=lambda t: (np.zeros(6), np.zeros(6)), states_duration_s=120.0, state_rate_hz=250.0)
    bag = write_recording(rec, tmp_path / 'long')
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    proc = subprocess.Popen([*RV12L, 'replay', str(bag), '-o', str(tmp_path / 'out'), '--no-columnar'],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    partial = tmp_path / f'.out.partial-{proc.pid}'
    try:
        while proc.poll() is None and not any(partial.glob('out_0/*')):
            time.sleep(0.01)
        assert proc.poll() is None, 'the replay ended before it could be killed'
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert partial.is_dir() and not (tmp_path / 'out').exists()
    res = rv12l('replay', str(bag), '-o', str(tmp_path / 'out'))
    assert res.returncode == 0, res.stderr
    assert f'removed {partial}' in res.stdout and f'left by process {proc.pid}, which ended' in res.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ['long', 'out']


def test_an_interrupted_replacement_is_put_back(tmp_path):
    """Killed between moving the old bag aside and moving the new one in: the old comes back."""
    before = tree(BAGS / 'gravity_only')
    shutil.copytree(BAGS / 'gravity_only', tmp_path / f'.gravity_only.old-{_dead_pid()}')
    notes = clean_leftovers(tmp_path / 'gravity_only')
    assert len(notes) == 1 and notes[0].startswith(f'put {tmp_path / "gravity_only"} back from')
    assert tree(tmp_path / 'gravity_only') == before
    with pytest.raises(OutputError, match='--force'):
        claim(tmp_path / 'gravity_only', BAG)
    assert clean_leftovers(tmp_path / 'gravity_only') == []


# -- a disk that refuses writes -------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """mount(size, ro) -> a tmpfs of that size (root ignores permission bits, so a read-only or
    full disk needs a real one); skipped where mounting is not allowed."""
    mounts = []

    def mount(size: str, ro: bool = False) -> Path:
        where = tmp_path / f'disk{len(mounts)}'
        where.mkdir()
        opts = f'size={size}' + (',ro' if ro else '')
        if subprocess.run(['mount', '-t', 'tmpfs', '-o', opts, 'tmpfs', str(where)],
                          capture_output=True).returncode != 0:
            pytest.skip('cannot mount a tmpfs here (needs root)')
        mounts.append(where)
        return where

    yield mount
    for m in mounts:
        subprocess.run(['umount', str(m)], check=False)


def failed(res: subprocess.CompletedProcess, reason: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 3, res.stderr
    assert len(lines) == 1 and reason in lines[0], res.stderr


@pytest.mark.parametrize('ro, reason', [(False, 'No space left on device'), (True, 'Read-only file system')])
def test_full_or_read_only_disk_is_one_line_and_exit_3(user, small_disk, ro, reason):
    disk = small_disk('256k', ro)
    failed(rv12l('replay', str(user / 'seam'), '-o', str(disk / 'out')), reason)
    failed(rv12l('report', str(user / 'seam'), '-o', str(disk / 'rep')), reason)
    if ro:
        failed(rv12l(*PLAN, '-o', str(disk / 'p')), reason)
    assert list(disk.iterdir()) == []


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_a_bag_the_disk_fills_at_its_close_is_one_line_and_exit_3(small_disk, storage):
    """excite, plan and program -o on a disk with room for the messages but not for the bag's
    close (sqlite's commit, MCAP's summary): a traceback and exit 1 before (rosbags' error out
    of BagWriter's commit), and the .NAME.partial-PID folder left on the full disk."""
    disk = small_disk('64k')
    for name, args in (('ex', ['excite', '--periods', '1', '--iterations', '0']),
                       ('p', [*PLAN[:-1], '0.01']),
                       ('prog', ['program', str(REPO / 'test' / 'data' / 'program_three_seams.yaml')])):
        res = rv12l(*args, '--storage', storage, '-o', str(disk / name))
        assert 'Traceback' not in res.stderr, res.stderr[-2000:]
        lines = res.stderr.strip().splitlines()
        assert res.returncode == 3 and len(lines) == 1, (name, res.stderr)
        assert lines[0].startswith(f'rv12l {args[0]}: error: cannot write output bag {disk / name}: '), lines
        assert list(disk.iterdir()) == [], (name, list(disk.iterdir()))


def test_folder_replay_on_a_full_disk_records_the_failure_and_goes_on(small_disk):
    disk = small_disk('3m')
    for name in ('a', 'b'):
        shutil.copytree(BAGS / 'gravity_only', disk / name)
    res = rv12l('replay', str(disk), '--jobs', '1')
    assert res.returncode == 3 and 'Traceback' not in res.stderr
    assert res.stderr.strip().splitlines() == [
        f'rv12l replay: error: b: cannot write output bag {disk / "b_replay"}: No space left on device']
    lines = (disk / 'replay_summary.csv').read_text().splitlines()
    assert lines[0].startswith('bag,output,cycles') and lines[0].endswith(',error')
    assert lines[1].startswith('a,') and lines[2].startswith('b,') and 'No space left' in lines[2]
    assert sorted(p.name for p in disk.iterdir()) == ['a', 'a_replay', 'b', 'replay_summary.csv']


def test_write_failure_injected_is_exit_3(tmp_path, monkeypatch, capsys):
    """Where no tmpfs can be mounted: the storage write raising ENOSPC, in process."""
    import rosbags.rosbag2

    def full(*_a, **_k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    # Each message's write and the bag's close (where the pending MCAP chunk goes to disk): the
    # writer's fast path packs a replay's messages itself, past Writer.write (bags/writer.py).
    monkeypatch.setattr(rosbags.rosbag2.Writer, 'write', full)
    monkeypatch.setattr(rosbags.rosbag2.Writer, 'close', full)
    assert cli_main(['replay', str(BAGS / 'gravity_only'), '-o', str(tmp_path / 'out'), '--no-columnar']) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f'rv12l replay: error: cannot write output bag {tmp_path / "out"}: No space left on device']
    for name in ('a', 'b'):
        shutil.copytree(BAGS / 'gravity_only', tmp_path / 'f' / name)
    assert cli_main(['replay', str(tmp_path / 'f'), '--jobs', '1', '--no-columnar']) == 3
    assert (tmp_path / 'f' / 'replay_summary.csv').read_text().count('No space left on device') == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ['f']


def test_summary_table_never_replaces_a_users_file(user):
    folder = user / 'bags'
    shutil.copytree(BAGS / 'gravity_only', folder / 'a')
    before = tree(user)
    refused(rv12l('replay', str(folder), '--table', str(user / 'afile.txt'), '--force'), 'not a table of rv12l')
    assert tree(user) == before


def test_folder_replay_keeps_an_earlier_summary_table_without_force(user):
    """Review: a second folder replay replaced replay_summary.csv without --force (the table
    was the one output rewritten by every run): it is kept, as a bag output is, until --force."""
    folder = user / 'bags'
    shutil.copytree(BAGS / 'gravity_only', folder / 'a')
    table = folder / 'replay_summary.csv'
    table.write_text('bag,output,cycles,duration_s,jumps\nold,run,1,1.0,0\n')
    before = tree(user)
    refused(rv12l('replay', str(folder)), 'already exists; pass --force to replace it')
    assert tree(user) == before
    res = rv12l('replay', str(folder), '--force')
    assert res.returncode == 0, res.stderr
    assert table.read_text().splitlines()[1].startswith('a,')


def test_help_documents_the_exit_statuses():
    for command in ('replay', 'report', 'plan'):
        text = ' '.join(rv12l(command, '--help').stdout.split())
        assert 'exit status: 0 done' in text and '3 an output could not be written' in text, command


@pytest.mark.parametrize('command', [['replay', 'seam'], PLAN, ['program', str(REPO / 'test' / 'data' / 'program_three_seams.yaml')]])
def test_force_never_replaces_a_bag_another_tool_recorded(user, command):
    """A bag `ros2 bag record` (here rosbags' Writer) made is the user's: --force replaces only
    bags this package wrote (review: `rv12l program -o userbag --force` deleted a recording)."""
    from rosbags.rosbag2 import Writer

    recorded = user / 'recorded'
    with Writer(recorded, version=9):
        pass  # an empty recording: metadata.yaml and its storage file
    before = tree(recorded)
    refused(rv12l(*command, '-o', str(recorded), '--force', cwd=user), 'a bag this package did not write')
    assert tree(recorded) == before


def test_folder_replay_writes_into_its_output_folder_and_leaves_the_input_alone(user):
    """Review: `rv12l replay week -o week_out` was refused ("--output is for one bag") and a
    folder replay could only write into its input folder. -o DIR receives every <bag>_replay
    and the table, made if missing; the input folder is not touched; each output is guarded as
    one bag's is (kept without --force, never a user's file, never inside a bag)."""
    folder = user / 'week'
    shutil.copytree(BAGS / 'gravity_only', folder / 'a')
    shutil.copytree(BAGS / 'gravity_only', folder / 'b')
    before = tree(folder)
    out = user / 'week_out'
    res = rv12l('replay', str(folder), '-o', str(out), '--jobs', '1')
    assert res.returncode == 0, res.stderr
    assert tree(folder) == before
    assert sorted(p.name for p in out.iterdir()) == ['a_replay', 'b_replay', 'replay_summary.csv']
    assert f'summary table: {out / "replay_summary.csv"}' in res.stdout
    (out / 'mine.txt').write_text('keep\n')
    kept = tree(out)
    refused(rv12l('replay', str(folder), '-o', str(out)), 'already exists; pass --force to replace it')
    assert tree(out) == kept
    res = rv12l('replay', str(folder), '-o', str(out), '--force', '--jobs', '1')
    assert res.returncode == 0, res.stderr
    assert (out / 'mine.txt').read_text() == 'keep\n' and tree(folder) == before
    refused(rv12l('replay', str(folder), '-o', str(folder / 'a' / 'x')), 'inside the input')
    refused(rv12l('replay', str(folder), '-o', str(folder / 'a')), 'is the input')
    assert tree(folder) == before
