"""Test-wide set-up: DDS stays on this machine, and each test gets its own ROS domain."""

from __future__ import annotations

import os

import pytest

# Set before any rclpy process starts, so that Fast DDS discovery never leaves loopback.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

# ROS domain ids 0..101 are the ones whose ports are safe on Linux. Start at a point that
# depends on the pid, so that two test sessions on one machine rarely share a domain.
_FIRST_DOMAIN, _LAST_DOMAIN = 1, 101
_next_domain = [_FIRST_DOMAIN + os.getpid() % (_LAST_DOMAIN - _FIRST_DOMAIN + 1)]


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for a process that starts rclpy: loopback only, a domain of its own."""
    domain = _next_domain[0]
    _next_domain[0] = _FIRST_DOMAIN + (domain - _FIRST_DOMAIN + 1) % (_LAST_DOMAIN - _FIRST_DOMAIN + 1)
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(domain)
    return env
