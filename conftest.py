"""Test-wide set-up: DDS stays on this machine, and each test gets its own ROS domain."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parent


@pytest.fixture(scope='session')
def robot():
    """The bundled RV12L with its 12 kg torch (immutable: safe to share)."""
    from rv12l_dynamics.robot.model import RobotModel

    return RobotModel.default()


@pytest.fixture(scope='module')
def dyn(robot):
    """InverseDynamics of the default robot (holds its own scratch data: one per module)."""
    from rv12l_dynamics.robot.dynamics import InverseDynamics

    return InverseDynamics(robot)


@pytest.fixture
def mutated_urdf(tmp_path):
    """mutated_urdf(old, new): the bundled URDF with its first `old` replaced by `new`, as a file."""
    from rv12l_dynamics.robot.model import default_urdf_path

    def write(old: str, new: str) -> Path:
        text = default_urdf_path().read_text()
        assert old in text, old
        path = tmp_path / 'mistake.urdf'
        path.write_text(text.replace(old, new, 1))
        return path
    return write


# Set before any rclpy process starts, so that Fast DDS discovery never leaves loopback.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# Each test holds a lock on a domain of its own while it runs, benchmarks too (ros/domains.py):
# two test sessions on one machine (a developer's beside CI's, parallel work trees, a benchmark)
# never share a domain, so one's node never answers the other's peer. The next domain is
# looked for from a point that depends on the pid.
_next_domain = [None]


def _claim_domain():
    """(domain id, its open lock file) of the next domain no other process holds."""
    from rv12l_dynamics.ros.domains import FIRST_DOMAIN, LAST_DOMAIN, claim_domain

    domain, lock = claim_domain(start=_next_domain[0])
    _next_domain[0] = domain + 1 if domain < LAST_DOMAIN else FIRST_DOMAIN
    return domain, lock


@pytest.fixture
def ros_env():
    """Environment for a process that starts rclpy: loopback only, a domain of its own."""
    domain, lock = _claim_domain()
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    try:
        yield env
    finally:
        _stop_leftovers(str(domain))
        lock.close()


def _stop_leftovers(domain: str) -> None:
    """Stop the nodes a test started in `domain` and left running (a failed assertion before
    their stop): alive, they would keep the domain from every later run (domains.processes_in)
    and load the machine for the rest of the session."""
    ros_peer = sys.modules.get('ros_peer')
    if ros_peer is None:
        return
    mine = [n for n in ros_peer.STARTED if n.domain == domain]
    for node in mine:
        if node.alive():
            node.stop()
    ros_peer.STARTED[:] = [n for n in ros_peer.STARTED if n.domain != domain]


@pytest.fixture(scope='session')
def colcon_install(tmp_path_factory) -> Path:
    """`colcon build` of a copy of this package; returns the install/ folder."""
    colcon = Path(sys.prefix) / 'bin' / 'colcon'
    if not colcon.is_file():
        colcon = Path(shutil.which('colcon') or 'colcon')
    ws = tmp_path_factory.mktemp('ws')
    (ws / 'src').mkdir()
    # A copy, not the live tree: colcon must build from what the package declares.
    shutil.copytree(REPO, ws / 'src' / 'rv12l_dynamics',
                    ignore=shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log',
                                                  '*.egg-info', '__pycache__', 'demo_output'))
    subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws, check=True,
                   capture_output=True, text=True)
    return ws / 'install'
