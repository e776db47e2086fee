"""ROS domains on one machine (rv12l_dynamics.ros.domains): a run never gets a domain another
run holds. Review: test_faults.py::test_sigkill_and_restart_keeps_no_state read
trajectories_accepted 2 from a node it had just restarted; a benchmark's torque_node (fixed
domains 60-65, no lock) in the test's domain answered for it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rv12l_dynamics.ros.domains import DomainTaken, claim_domain

HOLD = ('import sys, time; from rv12l_dynamics.ros.domains import claim_domain; '
        'd, lock = claim_domain(int(sys.argv[1])); print(d, flush=True); time.sleep(60)')


def test_a_domain_another_process_holds_is_never_given(tmp_path):
    domain, lock = claim_domain()
    lock.close()  # free again: another process takes it, as a benchmark would
    other = subprocess.Popen([sys.executable, '-c', HOLD, str(domain)], stdout=subprocess.PIPE, text=True)
    try:
        assert other.stdout.readline().strip() == str(domain)
        with pytest.raises(DomainTaken, match=f'ROS domain {domain} is in use'):
            claim_domain(domain)
        mine, lock = claim_domain(start=domain)  # looked for from there: the next free one
        assert mine != domain
        lock.close()
    finally:
        other.kill()
        other.wait()
    again, lock = claim_domain(domain)  # released when its holder ended, even killed
    assert again == domain
    lock.close()


def test_benchmarks_take_their_domain_through_the_lock():
    """A benchmark asked for a domain a test holds stops with one line instead of joining it."""
    from pathlib import Path

    domain, lock = claim_domain()
    try:
        bench = Path(__file__).resolve().parents[1] / 'bench'
        res = subprocess.run([sys.executable, '-c', f'import bench_loop; bench_loop.ros_env({domain})'],
                             cwd=bench, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and res.stderr.strip().endswith(
            f'ROS domain {domain} is in use by another test or benchmark on this machine: give another one '
            '(or none: a free one is taken)'), res.stderr
    finally:
        lock.close()


def test_a_domain_a_live_process_uses_is_never_given():
    """A process started in a domain outlives the run that held it (a benchmark ended by a
    signal left its torque_node running, unlocked; a test then took that domain and read the
    benchmark node's ~/feedforward for its own node's): while it lives, no run gets the domain."""
    import os

    domain, lock = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    orphan = subprocess.Popen([sys.executable, '-c', 'import time; print(1, flush=True); time.sleep(60)'],
                              env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert orphan.stdout.readline().strip() == '1'
        lock.close()  # its holder ends; the process it started lives on
        with pytest.raises(DomainTaken, match=rf'ROS domain {domain} is in use .*processes {orphan.pid}\b'):
            claim_domain(domain)
        mine, lock = claim_domain(start=domain)
        assert mine != domain
        lock.close()
    finally:
        orphan.kill()
        orphan.wait()
    again, lock = claim_domain(domain)
    assert again == domain
    lock.close()
