"""The console scripts `rv12l` and `torque_node` (also what `ros2 run rv12l_dynamics ...` runs).

They import the package here, inside a function, not in the script's own first line: the imports
(rclpy, Pinocchio, numpy, rosbags) take a second or more, and a Ctrl-C during them (a user who
changed their mind, `ros2 launch` stopping a node that is still starting) ended the command with
a KeyboardInterrupt traceback. Now it ends with one line and exit status 130 (128 + SIGINT, the
shell's convention). A command that was interrupted has written nothing it had not finished:
outputs are written atomically (bags/writer.py, bags/outputs.py).
"""

from __future__ import annotations

import signal
import sys

INTERRUPTED_EXIT = 130
"""Exit status of a command ended by Ctrl-C (SIGINT) before it was done."""


def interrupted(what: str, when: str = '') -> int:
    """Say that `what` was interrupted (`when`: ' while starting', say), on stderr; the exit
    status to return."""
    print(f'{what}: interrupted{when}', file=sys.stderr)
    # A `python -m` run ended by SIGINT (exit -2) after this line, whatever we return, in 2 of
    # 7 single Ctrl-Cs 0.5 s into `python -m rv12l_dynamics.cli replay` (0 of 13 with this
    # line). The interrupts traced then had landed inside an exec() of a string (dataclasses'
    # generated __init__ as the package imports): CPython 3.11 marks a KeyboardInterrupt that
    # leaves such code as unhandled (pythonrun.c run_eval_code_obj), and an exec() of a string
    # clears the mark. (A plain exec('raise KeyboardInterrupt') does not reproduce it: cause
    # not pinned down further.)
    exec('')  # noqa: S102
    return INTERRUPTED_EXIT


def interrupt_once(signum: int = signal.SIGINT, frame=None) -> None:
    """SIGINT handler: KeyboardInterrupt the first time, the later ones ignored. A second Ctrl-C
    (users press it twice) could come while the first one's cleanup ran (removing a partial
    output: cut short, left behind) or as the interpreter ended: an 'Exception ignored in
    threading._shutdown' KeyboardInterrupt traceback (1 of 3 runs, 2 SIGINTs 10 ms apart)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def _take_sigint() -> None:
    # Not where SIGINT is ignored (a background job, nohup): it stays so.
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, interrupt_once)


def rv12l() -> int:
    _take_sigint()
    try:
        from rv12l_dynamics.cli import main

        return main()  # (which names the subcommand that was interrupted)
    except KeyboardInterrupt:
        return interrupted('rv12l')


def torque_node() -> int:
    _take_sigint()
    try:
        from rv12l_dynamics.ros.torque_node import main

        return main()  # (from its first line on, SIGINT stops the node cleanly: StopOnSignal)
    except KeyboardInterrupt:
        return interrupted('torque_node', ' while starting')
