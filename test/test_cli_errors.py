"""A user's mistake on the command line: one line on stderr naming the problem, exit status 2."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

RV12L = [sys.executable, '-m', 'rv12l_dynamics.cli']
BAG = Path(__file__).resolve().parent.parent / 'bags' / 'gravity_only'
PLAN = ['plan', '--start', '0.5', '0.4', '1.7', '30', '50', '60', '--end', '0.3', '-0.7', '1.9', '20', '-30', '50']


def rv12l(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RV12L, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('args, message', [
    (['point', '--q', '1', '2'], '--q must have 6 values'),
    (['point', '--q', '0', '0', 'nan', '0', '0', '0'], '--q is not finite for joint_3'),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--urdf', '/no/such.urdf'], 'URDF file not found: /no/such.urdf'),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--tool', 'flange'], "tool link 'flange' is not in the URDF"),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--payload-mass', '-3'], 'payload mass must be'),
    (['point'], '--q is required'),
    (['point', '--pose', '3', '0', '1', '0', '0', '0'], 'is out of reach'),
    (['point', '--pose', '0', '0', '2.2', '0', '0', '0'], 'singularity: smallest singular value'),
    (['point', '--pose', '0.3', '-0.6', '1.8', '20', '40', '60', '--branch', 'left'], '--branch must be one of'),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--twist', '0', '0', '0', '0', '0', '0'], '--twist needs a hand pose'),
    (['ik', '3', '0', '1', '0', '0', '0'], 'is out of reach'),
    (['ik', '1.2', '0', '1'], 'a hand pose is 6 numbers, X Y Z (m) A O T (deg), got 3'),
    (['ik'], 'a hand pose is 6 numbers'),
    (['ik', '1', '0', '1', '0', '90', '0', '--pose', '1', '0', '1', '0', '90', '0'], 'give the hand pose once'),
    (['ik', '--pose', '3', '0', '1', '0', '0', '0'], 'is out of reach'),
    ([*PLAN[:-6], '3', '0', '1', '0', '0', '0', '--duration', '5'], '--end pose at (3, 0, 1) m is out of reach'),
    (['plan', '--start', '0', '0', '2.5', '0', '0', '0', *PLAN[8:], '--duration', '5'], '--start pose at (0, 0, 2.5) m is out of reach'),
    ([*PLAN, '--duration', '5', '--initial', '0', '0', '0', '0', '0', '0'], 'not a solution of the start pose'),
    ([*PLAN, '--duration', '0'], 'duration must be a positive number'),
    ([*PLAN, '--duration', '-5'], 'duration must be a positive number'),
    ([*PLAN, '--duration', '5', '--dt', '0'], 'dt must be a positive number'),
    ([*PLAN, '--duration', '5', '--dt', 'nan'], 'dt must be a positive number'),
    ([*PLAN, '--duration', '1e9', '--dt', '1e-6'], 'take a larger dt'),
    ([*PLAN, '--duration', '600', '--dt', '0.0001'], 'take a larger dt'),
    ([*PLAN, '--duration', '1', '--dt', '1e-320'], 'take a larger dt'),
    ([*PLAN, '--duration', '5', '--branch', 'front/sideways/flip'], "branch 'front/sideways/flip' has no solution"),
    ([*PLAN, '--duration', '5', '-o', '/no/such/dir/bag'], 'directory /no/such/dir does not exist'),
    # a typo's rate wrote a million joint_states per second of motion (2.6 GB in a minute, unfinished)
    ([*PLAN, '--duration', '2', '--state-rate', '1e6', '-o', 'x'], '--state-rate must be a number of Hz above 0 '
                                                                     'and at most 10000, got 1000000.0'),
    (['excite', '--state-rate', '1e6', '-o', 'x'], '--state-rate must be a number of Hz above 0 and at most 10000'),
    # 5 for 0.5: peak speeds past the URDF limits of joints 1-3, said only in the table
    # 50 for 5: ~8 GB of constraints and hours of SLSQP (20 took 1.3 GB and more than 5 minutes)
    (['excite', '--harmonics', '50'], '--harmonics must be from 1 to 10'),
    (['excite', '--dt', '1e-6', '-o', 'x'], '30 s at a step of 1e-06 s is 3e+07 steps'),
    (['excite', '--speed-scale', '5'], '--speed-scale is the share of the URDF speed limits the motion may use: '
                                       'at most 1, got 5'),
    # a /clock period under 1 ns: play published one clock tick for ever (hung, nothing else sent)
    (['play', str(BAG), '--clock', 'inf'], '--clock must be 0 (no /clock) or a rate of Hz above 0 and at most 10000'),
    (['play', str(BAG), '--clock', '2e9'], '--clock must be 0 (no /clock) or a rate of Hz above 0 and at most 10000'),
    # played without any /clock, silently (a use_sim_time node then waits for ever)
    (['play', str(BAG), '--clock', '-100'], '--clock must be 0 (no /clock) or a rate of Hz above 0'),
    (['play', str(BAG), '--clock', 'nan'], '--clock must be 0 (no /clock) or a rate of Hz above 0'),
    (['play', str(BAG), '--rate', 'inf'], '--rate must be a finite speed factor > 0'),
    # NaN torques printed with exit 0 (and NaN in the JSON, which is not JSON)
    (['point', '--q', '0', '90', '0', '0', '0', '0', '--qd', '1e200', '0', '0', '0', '0', '0'],
     'the torques are not finite'),
    (['point', '--q', '0', '90', '0', '0', '0', '0', '--qd', '1e200', '0', '0', '0', '0', '0', '--json'],
     'the torques are not finite'),
])
def test_user_mistakes_exit_2_with_one_line(args, message, tmp_path):
    out = rv12l(*args)
    assert out.returncode == 2
    assert 'Traceback' not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], out.stderr


def test_unparsable_urdf_file(tmp_path):
    bad = tmp_path / 'bad.urdf'
    bad.write_text('<robot name="x"><link name="a">')
    out = rv12l('point', '--q', '0', '0', '0', '0', '0', '0', '--urdf', str(bad))
    assert out.returncode == 2 and 'does not parse as XML' in out.stderr and 'Traceback' not in out.stderr


def test_every_subcommand_has_help():
    from rv12l_dynamics.cli import COMMANDS

    assert rv12l('--help').returncode == 0
    for name in COMMANDS:
        out = rv12l(name, '--help')
        assert out.returncode == 0 and 'usage: rv12l ' + name in out.stdout


@pytest.mark.parametrize('args', [
    [*PLAN, '--duration', '5', '--initial', '1', '2', '3'],
    ['plan', '--start', '0.5', '0.4', '1.7', '30', '50', '--end', '0.3', '-0.7', '1.9', '20', '-30', '50',
     '--duration', '5'],
    ['point', '--pose', '0.3', '-0.6', '1.8', '20', '40'],
    ['point', '--pose', '0.3', '-0.6', '1.8', '20', '40', '60', '--twist', '1', '2'],
])
def test_wrong_count_of_numbers_exits_2(args):
    out = rv12l(*args)
    assert out.returncode == 2 and 'expected 6 arguments' in out.stderr and 'Traceback' not in out.stderr


@pytest.mark.parametrize('args', [[*PLAN, '--duraton', '5'], ['replay', str(BAG), '--froce']])
def test_a_misspelt_option_is_named_with_its_subcommand(args):
    """The subcommand's usage and name (the top level's 'rv12l: error: unrecognized arguments'
    did not say which command's options to read)."""
    out = rv12l(*args)
    assert out.returncode == 2 and 'Traceback' not in out.stderr, out.stderr
    last = out.stderr.strip().splitlines()[-1]
    assert last == f'rv12l {args[0]}: error: unrecognized arguments: {" ".join(args[-2:]) if args[-1] == "5" else args[-1]}', last
    assert f'usage: rv12l {args[0]}' in out.stderr


def test_failed_plan_leaves_no_bag(tmp_path):
    bag = tmp_path / 'bag'
    out = rv12l(*PLAN, '--duration', '5', '--initial', '0', '0', '0', '0', '0', '0', '-o', str(bag))
    assert out.returncode == 2 and 'Traceback' not in out.stderr
    assert list(tmp_path.iterdir()) == []


def test_replay_no_columnar_gives_the_same_bag(tmp_path):
    from rv12l_dynamics.bags.replay import read_messages

    bag = Path(__file__).resolve().parent.parent / 'bags' / 'gravity_only'
    assert rv12l('replay', str(bag), '-o', str(tmp_path / 'fast')).returncode == 0
    assert rv12l('replay', str(bag), '-o', str(tmp_path / 'slow'), '--no-columnar').returncode == 0
    assert read_messages(tmp_path / 'fast') == read_messages(tmp_path / 'slow')


@pytest.mark.parametrize('old, new, message', [
    # Ran with link_2's mass gone (urdfdom said so on stderr only), exit 0.
    ('<mass value="45"/>', '<mass value="45kg"/>',
     "link 'link_2': <mass value=\"45kg\"> is not a number"),
    # Was blamed on a jump threshold: "torque_step_nm.joint_2 must be positive".
    ('velocity="2.4" effort="1200"', 'velocity="2.4" effort="0"',
     "joint 'joint_2': <limit effort=\"0\"> must be > 0"),
])
def test_urdf_mistake_is_one_line_naming_the_urdf(mutated_urdf, tmp_path, old, new, message):
    bad = mutated_urdf(old, new)
    runs = {'point': rv12l('point', '--q', '0', '90', '0', '0', '0', '0', '--urdf', str(bad)),
            'replay': rv12l('replay', str(Path(__file__).parent.parent / 'bags' / 'gravity_only'),
                            '-o', str(tmp_path / 'out'), '-p', f'urdf_path:={bad}')}
    for name, out in runs.items():
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1, (name, out.returncode, out.stderr)
        assert f'URDF {bad}: {message}' in lines[0], (name, out.stderr)
    assert not (tmp_path / 'out').exists()


def _binary(tmp_path) -> Path:
    path = tmp_path / 'bag_0.db3'
    path.write_bytes(b'SQLite format 3\x00\xd0\xff' * 64)
    return path


@pytest.mark.parametrize('option, message', [
    ('--urdf', 'URDF file cannot be read: {path}: not UTF-8 text'),
    ('--model', 'model file {path}: not UTF-8 text'),
])
def test_a_binary_file_named_as_text_is_one_line(tmp_path, option, message):
    """`--urdf /bin/ls` or `--model BAG/bag_0.db3` ended in a UnicodeDecodeError traceback."""
    path = _binary(tmp_path)
    out = rv12l('point', '--q', '0', '0', '0', '0', '0', '0', option, str(path))
    assert out.returncode == 2 and 'Traceback' not in out.stderr, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message.format(path=path) in lines[0], out.stderr


def test_an_endless_file_is_refused_not_read_whole():
    """`-p model_file:=/dev/zero` read until the kernel killed the node at 24 GB: every text file
    a user names is read up to textfile.MAX_TEXT_BYTES, then refused."""
    from rv12l_dynamics.bags.replay import NodeSetup
    from rv12l_dynamics.errors import Rv12lError
    from rv12l_dynamics.planning.program import ProgramError, load_program
    from rv12l_dynamics.robot.model import RobotModel
    from rv12l_dynamics.engine.params_file import ParamsFileError, read

    for name in ('model_file', 'urdf_path'):
        with pytest.raises(Rv12lError, match='/dev/zero: larger than 16000000 bytes'):
            NodeSetup.from_values({name: '/dev/zero'})
    with pytest.raises(ProgramError, match='larger than 16000000 bytes'):
        load_program('/dev/zero', RobotModel.default())
    with pytest.raises(ParamsFileError, match='larger than 16000000 bytes'):
        read('/dev/zero')


def _started(cmd: list[str], env: dict | None = None) -> subprocess.Popen:
    """cmd started, once it has loaded numpy (which the package's imports load, after the console
    script's own first line: what follows comes inside the command, whatever the machine's load).
    SIGINT is the default action in the child even where this process ignores it (a background job)."""
    import signal
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60.0
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            if '_multiarray_umath' in Path(f'/proc/{proc.pid}/maps').read_text():
                break
        except OSError:
            pass
        time.sleep(0.005)
    return proc


def _interrupt(cmd: list[str], after_s: float, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run cmd (_started), send it SIGINT (Ctrl-C) after_s later, and wait for its end."""
    import signal
    import time

    proc = _started(cmd, env)
    time.sleep(after_s)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


@pytest.fixture(scope='module')
def minute_bag(tmp_path_factory):
    """A 60 s, 1 kHz joint_states bag: a replay of it lasts a second or more."""
    import numpy as np

    from rv12l_dynamics.reference.synthbags import Recording, write_recording

    def states(t_s: float):
        w = np.arange(1, 7) * 0.3
        return 0.5 * np.sin(w * t_s), 0.5 * w * np.cos(w * t_s)

    rec = Recording(tuple(f'joint_{i}' for i in range(1, 7)), states=states, states_duration_s=60.0,
                    state_rate_hz=1000.0)
    return write_recording(rec, tmp_path_factory.mktemp('minute') / 'minute', 'mcap')


@pytest.mark.parametrize('after_s', [0.0, 1.0])
def test_ctrl_c_ends_rv12l_with_one_line_and_no_output(after_s, minute_bag, tmp_path):
    """Ctrl-C while `rv12l replay` imports (as numpy is loaded) or replays: one line, exit 130, and
    no half-written output (it is written whole, then renamed). Before, a KeyboardInterrupt
    traceback. Where the replay was done first: exit 0 and a whole output."""
    out = tmp_path / 'out'
    done = _interrupt([*RV12L, 'replay', str(minute_bag), '-o', str(out)], after_s)
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode in (0, 130), (done.returncode, done.stderr)
    # Never a half-written output nor a partial folder left: the output is absent or whole (a
    # Ctrl-C that lands as the finished replay prints its summary is still 'interrupted').
    assert [p.name for p in tmp_path.iterdir()] in ([], ['out']), list(tmp_path.iterdir())
    if out.exists():
        assert (out / 'metadata.yaml').is_file() and len(list(out.glob('*.mcap'))) == 1, list(out.iterdir())
    if done.returncode == 130:
        assert done.stderr.strip() in ('rv12l: interrupted', 'rv12l replay: interrupted'), done.stderr
    else:
        assert (out / 'metadata.yaml').is_file()


def test_ctrl_c_while_torque_node_starts_ends_it_with_one_line(ros_env):
    """Ctrl-C while `torque_node` starts (as it loads numpy, among rclpy and Pinocchio): one line
    and exit 130, not a KeyboardInterrupt traceback; later, the node's own clean stop (0)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from ros_peer import node_command

    done = _interrupt(node_command(), 0.0, env=ros_env)
    assert 'Traceback' not in done.stderr, done.stderr
    assert done.returncode in (0, 130), (done.returncode, done.stderr)
    if done.returncode == 130:
        assert done.stderr.strip() == 'torque_node: interrupted while starting', done.stderr


def _interrupt_repeatedly(cmd: list[str], after_s: float, every_s: float) -> tuple[subprocess.CompletedProcess, float]:
    """_interrupt, then SIGINT again every every_s until the command ends (a user pressing Ctrl-C
    again and again); also the time.time() of the first SIGINT."""
    import signal
    import time

    proc = _started(cmd)
    deadline = time.monotonic() + 60.0
    time.sleep(after_s)
    first = time.time()
    while proc.poll() is None and time.monotonic() < deadline + 60.0:
        proc.send_signal(signal.SIGINT)
        time.sleep(every_s)
    out, err = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err), first


def test_ctrl_c_pressed_again_and_again_still_ends_with_one_line(minute_bag, tmp_path):
    """SIGINT every 20 ms from 0.5 s into a replay on: one line, exit 130, nothing left. Before, a
    later one landed in the interpreter's end: 'Exception ignored in threading._shutdown' with a
    KeyboardInterrupt traceback (once in 3 by hand), or exit -2 after the one line (3 in 6 runs
    of this test before entry_points.interrupted cleared CPython's mark: see there)."""
    out = tmp_path / 'out'
    done, _ = _interrupt_repeatedly([*RV12L, 'replay', str(minute_bag), '-o', str(out)], 0.5, 0.02)
    assert 'Traceback' not in done.stderr and 'Exception ignored' not in done.stderr, done.stderr
    assert done.returncode in (0, 130), (done.returncode, done.stderr)
    if done.returncode == 130:
        assert done.stderr.strip() in ('rv12l: interrupted', 'rv12l replay: interrupted'), done.stderr
        assert list(tmp_path.iterdir()) == [], list(tmp_path.iterdir())


def test_ctrl_c_of_a_folder_replay_begins_no_bag_after_it(minute_bag, tmp_path):
    """SIGINT to `rv12l replay FOLDER` alone (kill -INT, a script's timeout): the bags being replayed
    stop, their partial outputs removed, and no other is begun. Before, the workers (which the
    signal did not reach) replayed theirs to the end and the one queued after them too, and the
    command said 'interrupted' only then: outputs written (with --force, replaced) after the
    interrupt. (A terminal's Ctrl-C reaches the workers too: the same must hold.)"""
    import shutil

    folder = tmp_path / 'bags'
    folder.mkdir()
    for i in range(6):
        shutil.copytree(minute_bag, folder / f'b{i}')
    into = tmp_path / 'out'
    done, first = _interrupt_repeatedly([*RV12L, 'replay', str(folder), '-o', str(into), '--jobs', '2'],
                                        1.0, 10.0)
    assert 'Traceback' not in done.stderr, done.stderr
    # (6 bags of 60 s are not done 1 s in here; a machine that did them all first says 0)
    assert done.returncode in (0, 130), (done.returncode, done.stderr)
    left = sorted(p.name for p in into.iterdir()) if into.exists() else []
    assert not [n for n in left if n.startswith('.')], left
    late = {p.name: p.stat().st_mtime - first for p in into.glob('*/metadata.yaml')} if into.exists() else {}
    assert all(dt < 0.0 for dt in late.values()), late  # (s after the interrupt)


def test_a_bag_writer_interrupted_while_it_opens_leaves_nothing(tmp_path, monkeypatch):
    """A KeyboardInterrupt while rosbags opens the output (its storage plugin's imports, the file's
    header) removes the partial folder: no caller holds the writer yet to abort it."""
    from rosbags.rosbag2 import Writer

    from rv12l_dynamics.bags.outputs import BAG, claim
    from rv12l_dynamics.bags.writer import BagWriter

    def interrupted(self):
        raise KeyboardInterrupt

    monkeypatch.setattr(Writer, 'open', interrupted)
    with pytest.raises(KeyboardInterrupt):
        BagWriter(claim(tmp_path / 'out', BAG))
    assert list(tmp_path.iterdir()) == []

