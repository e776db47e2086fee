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
    # CPython marks a KeyboardInterrupt that leaves code run by exec() of a string as unhandled
    # (pythonrun.c run_eval_code_obj sets _Py_UnhandledKeyboardInterrupt), even one caught later,
    # and then ends the interpreter with SIGINT (bpo-1054041, Modules/main.c): a Ctrl-C that landed
    # in dataclasses' generated code as the package imported made a `python -m` run exit -2 after
    # this line (2 of 7 runs). The next exec() of a string clears the mark.
    exec('')  # noqa: S102
    return INTERRUPTED_EXIT


def interrupt_once(signum: int = signal.SIGINT, frame=None) -> None:
    """SIGINT handler: KeyboardInterrupt the first time, the later ones ignored. A second Ctrl-C
    (users press it twice) could come while the first one's cleanup ran (removing a partial
    output: cut short, left behind) or as the interpreter ended: an 'Exception ignored in
    threading._shutdown' KeyboardInterrupt traceback (1 of 3 runs, 2 SIGINTs 10 ms apart)."""
    global _interrupted
    _interrupted = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


_interrupted = False
"""Whether interrupt_once was called: a KeyboardInterrupt raised inside a C extension's import
can come out as another exception (numpy's: 'ImportError: PyCapsule_Import could not import
module "datetime"', seen once in 18 Ctrl-Cs as torque_node started); after a Ctrl-C, that one
is the interruption too."""


def _take_sigint() -> None:
    # Not where SIGINT is ignored (a background job, nohup): it stays so.
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, interrupt_once)


def _done(status: int) -> int:
    """The command's status, SIGINT ignored from now on: the work is done and its outputs are
    whole, and a Ctrl-C while the interpreter ends made the exit -2 with no line (a replay that
    had printed its summary, in 1 of 6 runs of test_ctrl_c_ends_rv12l_with_one_line_and_no_output)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return status


def rv12l() -> int:
    _take_sigint()
    try:
        from rv12l_dynamics.cli import main

        return _done(main())  # (main names the subcommand that was interrupted)
    except KeyboardInterrupt:
        return interrupted('rv12l')
    except Exception:
        if _interrupted:
            return interrupted('rv12l')
        raise


def torque_node() -> int:
    _take_sigint()
    try:
        from rv12l_dynamics.ros.torque_node import main

        return _done(main())  # (from main's first line on, SIGINT stops the node cleanly: StopOnSignal)
    except KeyboardInterrupt:
        return interrupted('torque_node', ' while starting')
    except Exception:
        if _interrupted:
            return interrupted('torque_node', ' while starting')
        raise
