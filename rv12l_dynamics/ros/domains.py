"""ROS domain ids for the processes tests and benchmarks start on one machine.

Two runs in one domain see each other's nodes: a test's peer took the /diagnostics of a
benchmark's torque_node (which had accepted 2 trajectories) for those of the node it had just
restarted (test_faults.py::test_sigkill_and_restart_keeps_no_state, under the load of benchmarks).
So every run holds a lock on its domain for as long as it uses it (a file lock: released
however the process ends, kill -9 included), and takes only a domain no other run holds.
No rclpy here: the lock is taken before any node starts.

The lock ends with its holder, not with the processes the holder started in that domain: a
benchmark ended by a signal left its torque_node running (orphaned, fed by the next test's
joint_states, on a bench trajectory), and a test that later took the free domain read that
node's ~/feedforward for its own node's (test_invalid_trajectories_are_rejected_and_the_old_one_stays:
"2 nodes named /torque_node in this domain" in its node's log, a position of bench_loop.py's
trajectory). So a domain is also taken while any live process on this machine has it as its
ROS_DOMAIN_ID (every node a test, benchmark or the demo starts gets it so, and so do the
trajectory receivers those nodes start).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

FIRST_DOMAIN, LAST_DOMAIN = 1, 101
"""The domain ids whose ports are safe on Linux."""

LOCK_DIR = Path(os.environ.get('TMPDIR', '/tmp'))


class DomainTaken(RuntimeError):
    """The domain asked for (or every domain) is held by another run on this machine."""


def processes_in(domain: int) -> list[int]:
    """Pids of the live processes (this one aside) whose environment sets ROS_DOMAIN_ID to
    `domain` (those this user may read: /proc/PID/environ, as it was at the process's start)."""
    key = f'ROS_DOMAIN_ID={domain}'.encode()
    me = os.getpid()
    found = []
    for entry in Path('/proc').iterdir() if Path('/proc').is_dir() else ():
        if not entry.name.isdigit() or int(entry.name) == me:
            continue
        try:
            env = (entry / 'environ').read_bytes()  # (empty for a zombie: not counted)
        except OSError:  # ended meanwhile, or another user's
            continue
        if key in env.split(b'\0'):
            found.append(int(entry.name))
    return found


def _lock(domain: int) -> IO | None:
    import fcntl

    lock = open(LOCK_DIR / f'rv12l_dynamics_test_domain_{domain}.lock', 'w')  # noqa: SIM115 - held open
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        return None
    # Held now, so no run that takes domains here starts a process in it from here on; one
    # still alive from a run that ended (its holder killed, a node that did not stop) keeps it.
    if processes_in(domain):
        lock.close()
        return None
    return lock


def claim_domain(domain: int | None = None, start: int | None = None) -> tuple[int, IO]:
    """(domain id, its lock, an open file: close it to release) of `domain`, or of the first
    domain from `start` (default: from the pid) that no other run holds.

    Raises:
        DomainTaken: `domain` is held, or all of FIRST_DOMAIN..LAST_DOMAIN are.
    """
    if domain is not None:
        lock = _lock(domain)
        if lock is None:
            pids = processes_in(domain)
            raise DomainTaken(f'ROS domain {domain} is in use by another test or benchmark on this machine'
                              f'{" (processes " + ", ".join(map(str, pids)) + ")" if pids else ""}: '
                              'give another one (or none: a free one is taken)')
        return domain, lock
    span = LAST_DOMAIN - FIRST_DOMAIN + 1
    first = (os.getpid() if start is None else start - FIRST_DOMAIN) % span
    for k in range(span):
        candidate = FIRST_DOMAIN + (first + k) % span
        lock = _lock(candidate)
        if lock is not None:
            return candidate, lock
    raise DomainTaken(f'every ROS domain {FIRST_DOMAIN}..{LAST_DOMAIN} is held by another test or benchmark')
