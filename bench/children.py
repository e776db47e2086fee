"""The benchmarks' child processes (nodes, publishers, recorders): they end with the benchmark."""

from __future__ import annotations

import shutil
import subprocess

SETPRIV = shutil.which('setpriv')
"""util-linux's setpriv, which sets a parent-death signal and then runs the command (None: not here)."""


def spawn(cmd: list[str], **kwargs) -> subprocess.Popen:
    """subprocess.Popen(cmd, **kwargs), the child getting SIGTERM when this process ends
    (setpriv --pdeathsig: the kernel's PR_SET_PDEATHSIG, kept across exec): a benchmark ended by
    a signal (Ctrl-C, a timeout's kill) left its nodes running in their domain, with their 1 kHz
    loops, for the rest of the session. Call it from the main thread: the signal comes when the
    thread that started the child ends. Where there is no setpriv, a plain Popen."""
    if SETPRIV is not None:
        cmd = [SETPRIV, '--pdeathsig', 'TERM', '--', *cmd]
    return subprocess.Popen(cmd, **kwargs)
