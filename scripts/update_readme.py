#!/usr/bin/env python3
"""Rerun every `$ rv12l ...` example of README.md and write what it prints into the README.

A block whose output was elided with a line `...` keeps as many opening and closing lines
as before. test/test_readme.py checks that the README matches.
"""

from __future__ import annotations

from pathlib import Path
import re
import shlex
import subprocess
import sys

README = Path(__file__).resolve().parent.parent / 'README.md'


def rerun(match: re.Match) -> str:
    command, *shown = match.group(1).split('\n')
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', *shlex.split(command[2:])[1:]],
                         capture_output=True, text=True, check=True).stdout.rstrip('\n').split('\n')
    if '...' in shown:
        cut = shown.index('...')
        tail = len(shown) - cut - 1
        out = out[:cut] + ['...'] + out[len(out) - tail:]
    return '```\n' + '\n'.join([command, *out]) + '\n```'


def main() -> int:
    text = README.read_text()
    README.write_text(re.sub(r'```\n(\$ rv12l .*?)\n```', rerun, text, flags=re.S))
    return 0


if __name__ == '__main__':
    sys.exit(main())
