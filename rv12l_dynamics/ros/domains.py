"""ROS domain ids for the processes tests and benchmarks start on one machine.

Two runs in one domain see each other's nodes: a test's peer took the /diagnostics of a
benchmark's torque_node (which had accepted 2 trajectories) for those of the node it had just
restarted (test_faults.py::test_sigkill_and_restart_keeps_no_state, under the load of benchmarks).
So every run holds a lock on its domain for as long as it uses it (a file lock: released
however the process ends, kill -9 included), and takes only a domain no other run holds.
No rclpy here: the lock is taken before any node starts.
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


def _lock(domain: int) -> IO | None:
    import fcntl

    lock = open(LOCK_DIR / f'rv12l_dynamics_test_domain_{domain}.lock', 'w')  # noqa: SIM115 - held open
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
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
            raise DomainTaken(f'ROS domain {domain} is in use by another test or benchmark on this machine: '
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
