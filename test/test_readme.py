"""The README reports what the commands print: every `$ rv12l ...` example is rerun here."""

from __future__ import annotations

from pathlib import Path
import re
import shlex
import subprocess
import sys

import pytest

README = Path(__file__).resolve().parent.parent / 'README.md'


def examples() -> list[tuple[str, list[str]]]:
    """(command, shown output lines) of each fenced block that starts with `$ rv12l`."""
    found = []
    for block in re.findall(r'```\n(\$ rv12l .*?)\n```', README.read_text(), flags=re.S):
        command, *shown = block.split('\n')
        found.append((command[2:], shown))
    return found


@pytest.mark.parametrize('command, shown', examples(), ids=[c[:60] for c, _ in examples()])
def test_readme_example_output_is_what_the_command_prints(command, shown):
    args = shlex.split(command)[1:]
    out = subprocess.run([sys.executable, '-m', 'rv12l_dynamics.cli', *args], capture_output=True, text=True,
                         timeout=120, check=True).stdout.rstrip('\n').split('\n')
    if '...' not in shown:
        assert out == shown
        return
    # An elided block: the lines shown before '...' open the output, those after close it.
    cut = shown.index('...')
    assert out[:cut] == shown[:cut]
    assert out[len(out) - (len(shown) - cut - 1):] == shown[cut + 1:]


def test_readme_has_the_papers_examples():
    commands = [c for c, _ in examples()]
    assert any('--pose 0.3 -0.6 1.8 20 40 60' in c for c in commands)
    assert any('--advise' in c for c in commands)
