"""A user's mistake on the command line: one line on stderr naming the problem, exit status 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

RV12L = [sys.executable, '-m', 'rv12l_dynamics.cli']


def rv12l(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*RV12L, *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize('args, message', [
    (['point', '--q', '1', '2'], '--q must have 6 values'),
    (['point', '--q', '0', '0', 'nan', '0', '0', '0'], '--q is not finite for joint_3'),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--urdf', '/no/such.urdf'], 'URDF file not found: /no/such.urdf'),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--tool', 'flange'], "tool link 'flange' is not in the URDF"),
    (['point', '--q', '0', '0', '0', '0', '0', '0', '--payload-mass', '-3'], 'payload mass must be'),
    (['point'], '--q is required'),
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
